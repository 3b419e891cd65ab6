"""COMMAND_LONG and COMMAND_INT: what each MAV_CMD does, and the MAV_RESULT PX4 would acknowledge it with.

Commands the emulator does not know are UNSUPPORTED. A command named with
``--deny`` is always DENIED. MAV_CMD_DO_REPOSITION is taken only as COMMAND_INT in
MAV_FRAME_GLOBAL_INT (5), with the change-mode flag set, as current PX4 does.
Messages a command asks for (REQUEST_MESSAGE) go out before its acknowledgement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from pymavlink.dialects.v20 import common as mav

from hail.types import Geodetic, Vec3

from .modes import mode_from_set_mode
from .vehicle import ACCEPTED, CRITICAL, DENIED, FAILED, UNSUPPORTED, Vehicle

INT32_MAX = 2**31 - 1
FRAME_GLOBAL_INT = mav.MAV_FRAME_GLOBAL_INT  # 5
AMSL_FRAMES = (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT)
RELATIVE_FRAMES = (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
REPOSITION_CHANGE_MODE = 1  # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE


@dataclass(frozen=True)
class Command:
    """One COMMAND_LONG or COMMAND_INT, normalised."""

    command: int
    p1: float
    p2: float
    p3: float
    p4: float
    p5: float  # COMMAND_LONG param5; COMMAND_INT x (raw int)
    p6: float  # COMMAND_LONG param6; COMMAND_INT y (raw int)
    p7: float  # param7 / z
    frame: int | None = None  # None: it came as COMMAND_LONG

    @property
    def is_int(self) -> bool:
        return self.frame is not None

    @classmethod
    def from_long(cls, m) -> "Command":
        return cls(m.command, m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)

    @classmethod
    def from_int(cls, m) -> "Command":
        return cls(m.command, m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z, frame=m.frame)


class Endpoint(Protocol):
    """What commands need from the vehicle's MAVLink node."""

    vehicle: Vehicle
    deny: frozenset[int]

    def send_autopilot_version(self) -> None: ...
    def send_flight_information(self) -> None: ...
    def send_message(self, msg_id: int, param2: float = math.nan) -> bool: ...
    def set_message_interval(self, msg_id: int, interval_us: float) -> bool: ...


def _int(x: float) -> int | None:
    return int(round(x)) if math.isfinite(x) else None


def command_name(command_id: int) -> str:
    entry = mav.enums["MAV_CMD"].get(command_id)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"command {command_id}"


def handle(cmd: Command, node: Endpoint) -> int:
    """Run ``cmd`` on ``node``'s vehicle; returns the MAV_RESULT to acknowledge."""
    if cmd.command in node.deny:
        node.vehicle.text(CRITICAL, f"{command_name(cmd.command)} denied")
        return DENIED
    fn = _HANDLERS.get(cmd.command)
    return fn(cmd, node) if fn is not None else UNSUPPORTED


def _arm_disarm(cmd: Command, node: Endpoint) -> int:
    action, force = _int(cmd.p1), _int(cmd.p2) == 21196
    if action == 1:
        return node.vehicle.arm(force)
    if action == 0:
        return node.vehicle.disarm(force)
    node.vehicle.text(CRITICAL, f"Unsupported ARM_DISARM param: {cmd.p1:.3f}")
    return UNSUPPORTED


def _takeoff(cmd: Command, node: Endpoint) -> int:
    v = node.vehicle
    alt = cmd.p7
    if cmd.is_int and math.isfinite(alt):
        if cmd.frame in RELATIVE_FRAMES:
            home = v.home_amsl_m()
            alt = alt + (home if home is not None else v.frame.origin.alt_m)
        elif cmd.frame not in AMSL_FRAMES:
            return UNSUPPORTED
    return v.takeoff(alt)


def _land(cmd: Command, node: Endpoint) -> int:
    return node.vehicle.land()


def _rtl(cmd: Command, node: Endpoint) -> int:
    return node.vehicle.rtl()


def _set_mode(cmd: Command, node: Endpoint) -> int:
    base, main, sub = (_int(p) or 0 for p in (cmd.p1, cmd.p2, cmd.p3))
    mode = mode_from_set_mode(base, main, sub)
    if mode is None:
        node.vehicle.text(CRITICAL, "Unsupported mode")
        return mav.MAV_RESULT_TEMPORARILY_REJECTED
    return node.vehicle.set_mode(mode)


def _change_speed(cmd: Command, node: Endpoint) -> int:
    kind = _int(cmd.p1)
    return node.vehicle.change_speed(kind if kind is not None else 1, cmd.p2)


def _global_target(v: Vehicle, lat: float, lon: float, alt_amsl: float) -> Vec3:
    """A WGS84 point as local ENU; NaN for what was not given."""
    horizontal = math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180 \
        and not (lat == 0 and lon == 0)
    o = v.frame.origin
    p = v.frame.to_enu(Geodetic(lat if horizontal else o.lat_deg, lon if horizontal else o.lon_deg,
                                alt_amsl if math.isfinite(alt_amsl) else o.alt_m))
    return Vec3(p.x if horizontal else math.nan, p.y if horizontal else math.nan,
                p.z if math.isfinite(alt_amsl) else math.nan)


def _reposition(cmd: Command, node: Endpoint) -> int:
    v = node.vehicle
    if not cmd.is_int:
        v.text(CRITICAL, "DO_REPOSITION is only accepted as COMMAND_INT")
        return UNSUPPORTED
    if cmd.frame != FRAME_GLOBAL_INT:
        v.text(CRITICAL, f"DO_REPOSITION frame {cmd.frame} unsupported (MAV_FRAME_GLOBAL_INT only)")
        return UNSUPPORTED
    flags = _int(cmd.p2) or 0
    if not flags & REPOSITION_CHANGE_MODE or flags & ~REPOSITION_CHANGE_MODE:
        return UNSUPPORTED
    x, y = int(cmd.p5), int(cmd.p6)
    lat = math.nan if x == INT32_MAX else x * 1e-7
    lon = math.nan if y == INT32_MAX else y * 1e-7
    return v.reposition(_global_target(v, lat, lon, cmd.p7), cmd.p1, cmd.p4)


def _set_home(cmd: Command, node: Endpoint) -> int:
    v = node.vehicle
    if _int(cmd.p1) == 1:
        return v.set_home(None)
    lat, lon = (cmd.p5 * 1e-7, cmd.p6 * 1e-7) if cmd.is_int else (cmd.p5, cmd.p6)
    if not all(math.isfinite(c) for c in (lat, lon, cmd.p7)):
        return DENIED
    return v.set_home(v.frame.to_enu(Geodetic(lat, lon, cmd.p7)))


def _set_message_interval(cmd: Command, node: Endpoint) -> int:
    msg_id = _int(cmd.p1)
    return ACCEPTED if msg_id is not None and node.set_message_interval(msg_id, cmd.p2) else FAILED


def _get_message_interval(cmd: Command, node: Endpoint) -> int:
    msg_id = _int(cmd.p1)
    return ACCEPTED if msg_id is not None and node.send_message(mav.MAVLINK_MSG_ID_MESSAGE_INTERVAL, msg_id) \
        else FAILED


def _request_message(cmd: Command, node: Endpoint) -> int:
    msg_id = _int(cmd.p1)
    return ACCEPTED if msg_id is not None and node.send_message(msg_id, cmd.p2) else DENIED


def _autopilot_capabilities(cmd: Command, node: Endpoint) -> int:
    node.send_autopilot_version()
    return ACCEPTED


def _get_home_position(cmd: Command, node: Endpoint) -> int:
    node.send_message(mav.MAVLINK_MSG_ID_HOME_POSITION)
    return ACCEPTED


def _flight_information(cmd: Command, node: Endpoint) -> int:
    node.send_flight_information()
    return ACCEPTED


def _mission_start(cmd: Command, node: Endpoint) -> int:
    node.vehicle.text(CRITICAL, "Mission start denied! No valid mission")
    return DENIED


def _termination(cmd: Command, node: Endpoint) -> int:
    return DENIED


def _reboot(cmd: Command, node: Endpoint) -> int:
    if _int(cmd.p1) in (0, None):
        return ACCEPTED
    node.vehicle.text(CRITICAL, "Reboot and shutdown are not emulated")
    return DENIED


_HANDLERS = {
    mav.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
    mav.MAV_CMD_NAV_TAKEOFF: _takeoff,
    mav.MAV_CMD_NAV_LAND: _land,
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: _rtl,
    mav.MAV_CMD_DO_SET_MODE: _set_mode,
    mav.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
    mav.MAV_CMD_DO_REPOSITION: _reposition,
    mav.MAV_CMD_DO_SET_HOME: _set_home,
    mav.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
    mav.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval,
    mav.MAV_CMD_REQUEST_MESSAGE: _request_message,
    mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _autopilot_capabilities,
    mav.MAV_CMD_GET_HOME_POSITION: _get_home_position,
    mav.MAV_CMD_REQUEST_FLIGHT_INFORMATION: _flight_information,
    mav.MAV_CMD_MISSION_START: _mission_start,
    mav.MAV_CMD_DO_FLIGHTTERMINATION: _termination,
    mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: _reboot,
}
