"""One emulated vehicle's MAVLink endpoint: parse what arrives, answer it, and stream telemetry.

It ties a ``Vehicle`` to a ``UdpLink``: commands (with COMMAND_ACK addressed to the
sender), the parameter protocol, offboard setpoints, MANUAL_CONTROL, PING and
TIMESYNC replies, and the mission protocol's answers for a vehicle without a
mission (a ground station asks for one on connect). Messages addressed to another
system are ignored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

from pymavlink.dialects.v20 import common as mav

from hail.types import Geodetic, Vec3

from . import commands as cmds
from .link import Faults, UdpLink
from .modes import mode_from_set_mode
from .params import INT32, ParamTable, from_wire, to_wire
from .setpoints import SetpointError, decode_global_int, decode_local_ned
from .profile import Profile, ideal
from .telemetry import Telemetry
from .timers import Periodic
from .truthlog import TruthLog
from .vehicle import ERROR, Gust, Vehicle

COMPONENT_ID = 1
PX4_VERSION = (1 << 24) | (16 << 16) | (0 << 8) | 255  # v1.16.0, release
CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
STATUSTEXT_LEN = 50


@dataclass
class NodeConfig:
    sysid: int
    origin: Geodetic  # where the vehicle boots (its EKF origin), altitude AMSL
    remote_port: int
    local_port: int = 0
    position_hz: float = 20.0
    fix_delay_s: float = 3.0
    battery_drain_per_s: float = 1.0 / 1500
    params: dict = field(default_factory=dict)
    faults: Faults = field(default_factory=Faults)
    deny: frozenset = frozenset()
    no_ack: frozenset = frozenset()  # commands carried out but never acknowledged (an ack always lost)
    seed: int = 0
    rates_hz: dict = field(default_factory=dict)  # stream rates by message id, replacing the defaults
    profile: Profile = field(default_factory=ideal)
    gusts: tuple[Gust, ...] = ()
    layout_offset: Vec3 = field(default_factory=Vec3)  # where it boots, ENU m about --origin (for the truth log)

    @property
    def vehicle_seed(self) -> int:
        """The vehicle's own random stream (boot draws, estimate error): one per seed and system id."""
        return self.seed * 1_000_003 + self.sysid * 7_919 + 17


class _Writer:
    """The file pymavlink writes packed messages to: the link."""

    def __init__(self, link: UdpLink):
        self.link = link

    def write(self, buf: bytes) -> None:
        self.link.send(bytes(buf))


class VehicleNode:
    def __init__(self, config: NodeConfig, clock: Callable[[], float],
                 log: Callable[[str], None] | None = None, truth_log: TruthLog | None = None):
        self.config = config
        self.sysid = config.sysid
        self.deny = frozenset(config.deny)
        self.no_ack = frozenset(config.no_ack)
        self.log = log
        self.link = UdpLink(config.remote_port, self._on_datagram, config.faults, seed=config.seed * 1000 + self.sysid,
                            clock=clock)
        self.mav = mav.MAVLink(_Writer(self.link), srcSystem=self.sysid, srcComponent=COMPONENT_ID)
        self.mav.robust_parsing = True
        self.params = ParamTable({**config.profile.params, "MAV_SYS_ID": self.sysid, **config.params})
        self.vehicle = Vehicle(config.origin, self.params, clock, text=self.statustext,
                               fix_delay_s=config.fix_delay_s, battery_drain_per_s=config.battery_drain_per_s,
                               on_home=self._home_changed, profile=config.profile, seed=config.vehicle_seed,
                               gusts=config.gusts)
        self.truth_log = truth_log
        phase = (self.sysid * 0.00731) % 0.05  # spread the vehicles' timers over the loop
        self.telemetry = Telemetry(self.vehicle, self.mav, self.mav.send, config.position_hz, phase_s=phase,
                                   rates_hz=config.rates_hz)
        self._control = Periodic(self._tick if truth_log is not None else self.vehicle.tick, phase_s=phase)
        self._text_id = 0
        self._dispatch = {
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_setpoint,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_setpoint,
            "MANUAL_CONTROL": self._on_manual_control,
            "PING": self._on_ping,
            "TIMESYNC": self._on_timesync,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "MISSION_COUNT": self._on_mission_count,
            "MISSION_CLEAR_ALL": self._on_mission_clear_all,
        }

    # -- lifecycle ---------------------------------------------------------
    async def start(self) -> tuple[str, int]:
        address = await self.link.open(self.config.local_port)
        self.telemetry.start()
        self._control.start(1.0 / self.vehicle.control_hz)
        return address

    def _tick(self) -> None:
        v = self.vehicle
        v.tick()
        t = v.clock()
        p, vel = v.true_state(t)
        off = self.config.layout_offset
        self.truth_log.write(t, self.sysid, p + off, vel, v.state(t)[0] + off, v.mode.label, v.armed, v.in_air,
                             v.wind(t))

    def close(self) -> None:
        self._control.cancel()
        self.telemetry.stop()
        self.link.close()

    # -- receiving ---------------------------------------------------------
    def _on_datagram(self, data: bytes) -> None:
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # a malformed datagram is dropped, as PX4 drops it
            return
        for msg in msgs:
            handler = self._dispatch.get(msg.get_type())
            if handler is None:
                continue
            if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == COMPONENT_ID:
                continue  # our own messages looped back
            handler(msg)

    def _for_us(self, msg, component: bool = True) -> bool:
        if getattr(msg, "target_system", 0) not in (0, self.sysid):
            return False
        return not component or getattr(msg, "target_component", 0) in (0, COMPONENT_ID)

    # -- commands ----------------------------------------------------------
    def _ack(self, msg, command: int, result: int) -> None:
        if command in self.no_ack:
            return
        self.mav.send(self.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_command_long(self, msg) -> None:
        if self._for_us(msg):
            self._ack(msg, msg.command, cmds.handle(cmds.Command.from_long(msg), self))

    def _on_command_int(self, msg) -> None:
        if self._for_us(msg):
            self._ack(msg, msg.command, cmds.handle(cmds.Command.from_int(msg), self))

    def _on_set_mode(self, msg) -> None:
        if not self._for_us(msg, component=False):
            return
        if mav.MAV_CMD_DO_SET_MODE in self.deny:
            self.vehicle.text(cmds.CRITICAL, f"{cmds.command_name(mav.MAV_CMD_DO_SET_MODE)} denied")
            result = cmds.DENIED
        else:
            main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
            mode = mode_from_set_mode(msg.base_mode, main, sub)
            result = self.vehicle.set_mode(mode) if mode is not None else mav.MAV_RESULT_TEMPORARILY_REJECTED
        self._ack(msg, mav.MAV_CMD_DO_SET_MODE, result)

    # what commands.handle needs of its endpoint
    def send_autopilot_version(self) -> None:
        uid = (0x4841494C << 16) | self.sysid  # "HAIL" + system id
        custom = list(b"hailemu\0")
        self.mav.send(self.mav.autopilot_version_encode(CAPABILITIES, PX4_VERSION, 0, 0, 0, custom, [0] * 8, [0] * 8,
                                                        0, 0, uid))

    def send_flight_information(self) -> None:
        self.mav.send(self.mav.flight_information_encode(int(self.vehicle.clock() * 1000), 0, 0, 0))

    def send_message(self, msg_id: int, param2: float = math.nan) -> bool:
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self.send_autopilot_version()
            return True
        if msg_id == mav.MAVLINK_MSG_ID_FLIGHT_INFORMATION:
            self.send_flight_information()
            return True
        if msg_id == mav.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            if not math.isfinite(param2):
                return False
            asked = int(round(param2))
            self.mav.send(self.mav.message_interval_encode(asked, self.telemetry.interval_us(asked)))
            return True
        return self.telemetry.send_once(msg_id)

    def set_message_interval(self, msg_id: int, interval_us: float) -> bool:
        return self.telemetry.set_interval(msg_id, interval_us)

    # -- parameters --------------------------------------------------------
    def _param_value(self, param) -> None:
        self.mav.send(self.mav.param_value_encode(param.name.encode(), to_wire(param), param.type, len(self.params),
                                                  self.params.index_of(param.name)))

    def _on_param_request_list(self, msg) -> None:
        if self._for_us(msg):
            for param in self.params:
                self._param_value(param)

    def _on_param_request_read(self, msg) -> None:
        if not self._for_us(msg):
            return
        param = self.params.by_index(msg.param_index) if msg.param_index >= 0 else self.params.lookup(msg.param_id)
        if param is not None:
            self._param_value(param)

    def _on_param_set(self, msg) -> None:
        if not self._for_us(msg):
            return
        param = self.params.lookup(msg.param_id)
        if param is None:
            self.statustext(ERROR, f"unknown param: {msg.param_id}")
            return
        if (param.type == INT32) != (msg.param_type in (mav.MAV_PARAM_TYPE_INT32, mav.MAV_PARAM_TYPE_UINT32,
                                                         mav.MAV_PARAM_TYPE_INT16, mav.MAV_PARAM_TYPE_UINT16,
                                                         mav.MAV_PARAM_TYPE_INT8, mav.MAV_PARAM_TYPE_UINT8)):
            self.statustext(ERROR, f"param types mismatch param: {param.name}")
            return
        value = from_wire(param.type, msg.param_value)
        if not math.isfinite(value):
            return
        self.params.set(param.name, value)
        self._param_value(param)

    # -- setpoints and sticks ------------------------------------------------
    def _on_setpoint(self, msg) -> None:
        if not self._for_us(msg):
            return
        v = self.vehicle
        now = v.clock()
        try:
            if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                sp = decode_local_ned(msg, now, v.state(now)[0], v.yaw)
            else:
                home = v.home_amsl_m()
                sp = decode_global_int(msg, now, v.frame, home if home is not None else v.frame.origin.alt_m,
                                       v.frame.origin.alt_m + v.ground_z)
        except SetpointError as exc:
            self.statustext(ERROR, str(exc))
            return
        v.on_setpoint(sp)

    def _on_manual_control(self, msg) -> None:
        if msg.target not in (0, self.sysid):
            return
        clip = lambda x: max(-1.0, min(1.0, x / 1000.0))  # noqa: E731
        self.vehicle.on_manual_control(clip(msg.x), clip(msg.y), max(0.0, clip(msg.z)), clip(msg.r))

    # -- small protocols ---------------------------------------------------
    def _on_ping(self, msg) -> None:
        if msg.target_system == 0 and msg.target_component == 0:  # a request
            self.mav.send(self.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_timesync(self, msg) -> None:
        if msg.tc1 == 0:  # a request
            self.mav.send(self.mav.timesync_encode(int(self.vehicle.clock() * 1e9), msg.ts1))

    def _on_mission_request_list(self, msg) -> None:
        if self._for_us(msg):
            self.mav.send(self.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                                        getattr(msg, "mission_type", 0)))

    def _on_mission_count(self, msg) -> None:
        if self._for_us(msg):
            result = mav.MAV_MISSION_ACCEPTED if msg.count == 0 else mav.MAV_MISSION_UNSUPPORTED
            self.mav.send(self.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                                      getattr(msg, "mission_type", 0)))

    def _on_mission_clear_all(self, msg) -> None:
        if self._for_us(msg):
            self.mav.send(self.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                      mav.MAV_MISSION_ACCEPTED, getattr(msg, "mission_type", 0)))

    # -- outgoing events ---------------------------------------------------
    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT, split into 50-character chunks (with an id) when longer, as MAVLink 2 allows."""
        if self.log is not None:
            self.log(f"sysid {self.sysid}: {text}")
        data = text.encode("utf-8", "replace")
        if len(data) <= STATUSTEXT_LEN:
            self.mav.send(self.mav.statustext_encode(severity, data))
            return
        self._text_id = self._text_id % 65535 + 1
        chunks = [data[i:i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)]
        for seq, chunk in enumerate(chunks):
            self.mav.send(self.mav.statustext_encode(severity, chunk, self._text_id, seq))

    def _home_changed(self) -> None:
        if self.link is not None and not self.link.closed:
            self.telemetry.send_once(mav.MAVLINK_MSG_ID_HOME_POSITION)
