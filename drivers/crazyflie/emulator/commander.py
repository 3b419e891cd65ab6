"""Decoding of the commander ports into ``Vehicle`` calls: generic setpoints, the legacy
RPYT setpoint and the high-level commander.

Generic commander (port 7) channel 0 is a setpoint: a type byte and its payload
(crtp_commander_generic.c; cflib ``Commander``): stop (0), velocity world (8; legacy 1
with the yaw rate negated), z-distance (9; legacy 2), hover (10; legacy 5), full state
(6, millimetre int16s), position (7), manual (11). Channel 1 is the meta channel:
notify-setpoint-stop (0) with ``remain_valid_ms`` (uint32).

High-level commander (port 8): the command byte and its packed struct (cflib
``HighLevelCommander``: set group mask 0, stop 3, go_to 4 and 12 (with ``linear``),
takeoff 7, land 8, takeoff/land with velocity 9 and 10; the deprecated takeoff 1 and land
2). Every command is answered, as crtpCommanderHighLevelTask does, by the first three
bytes of the packet with byte 3 the result (0, 1 when the planner refuses, ENOEXEC for an
unknown command). Commands for groups this vehicle is not in are answered 0 and ignored.
"""

from __future__ import annotations

import errno
import math
import struct

from hail.types import Vec3

from .vehicle import Vehicle

SETPOINT_CHANNEL, META_CHANNEL = 0, 1
STOP, VELOCITY_WORLD_LEGACY, ZDISTANCE_LEGACY, HOVER_LEGACY, FULL_STATE, POSITION = 0, 1, 2, 5, 6, 7
VELOCITY_WORLD, ZDISTANCE, HOVER, MANUAL = 8, 9, 10, 11
NOTIFY_SETPOINT_STOP = 0

HL_SET_GROUP_MASK, HL_TAKEOFF, HL_LAND, HL_STOP, HL_GO_TO = 0, 1, 2, 3, 4
HL_START_TRAJECTORY, HL_DEFINE_TRAJECTORY, HL_TAKEOFF_2, HL_LAND_2 = 5, 6, 7, 8
HL_TAKEOFF_WITH_VELOCITY, HL_LAND_WITH_VELOCITY, HL_SPIRAL, HL_GO_TO_2, HL_START_TRAJECTORY_2 = 9, 10, 11, 12, 13
ALL_GROUPS = 0


def generic(vehicle: Vehicle, t_s: float, channel: int, data: bytes) -> None:
    """One generic-commander packet; malformed ones are dropped, as the firmware does."""
    if not data:
        return
    kind, body = data[0], data[1:]
    try:
        if channel == META_CHANNEL:
            if kind == NOTIFY_SETPOINT_STOP:
                (remain_ms,) = struct.unpack_from("<I", body) if len(body) >= 4 else (0,)
                vehicle.notify_setpoint_stop(t_s, remain_ms)
            return
        if channel != SETPOINT_CHANNEL:
            return
        if kind == STOP:
            vehicle.setpoint_stop(t_s)
        elif kind in (VELOCITY_WORLD, VELOCITY_WORLD_LEGACY):
            vx, vy, vz, yaw_rate = struct.unpack_from("<ffff", body)
            if kind == VELOCITY_WORLD_LEGACY:
                yaw_rate = -yaw_rate
            if _finite(vx, vy, vz, yaw_rate):
                vehicle.setpoint_velocity(t_s, Vec3(vx, vy, vz), yaw_rate)
        elif kind in (HOVER, HOVER_LEGACY):
            vx, vy, yaw_rate, z = struct.unpack_from("<ffff", body)
            if kind == HOVER_LEGACY:
                yaw_rate = -yaw_rate
            if _finite(vx, vy, yaw_rate, z):
                vehicle.setpoint_hover(t_s, vx, vy, yaw_rate, z)
        elif kind in (ZDISTANCE, ZDISTANCE_LEGACY):
            _roll, _pitch, yaw_rate, z = struct.unpack_from("<ffff", body)
            if _finite(yaw_rate, z):  # attitude angles are not modelled: held level at the height
                vehicle.setpoint_hover(t_s, 0.0, 0.0, -yaw_rate if kind == ZDISTANCE_LEGACY else yaw_rate, z)
        elif kind == POSITION:
            x, y, z, yaw_deg = struct.unpack_from("<ffff", body)
            if _finite(x, y, z, yaw_deg):
                vehicle.setpoint_position(t_s, Vec3(x, y, z), yaw_deg)
        elif kind == FULL_STATE:
            x, y, z = struct.unpack_from("<hhh", body)
            vehicle.setpoint_position(t_s, Vec3(x / 1000.0, y / 1000.0, z / 1000.0), vehicle.yaw.at(t_s))
        elif kind == MANUAL:
            _r, _p, _yr, thrust, _rate = struct.unpack_from("<fffHB", body)
            vehicle.setpoint_attitude(t_s, thrust)
    except struct.error:
        return


def legacy_rpyt(vehicle: Vehicle, t_s: float, data: bytes) -> None:
    """Port 3, ``<fffH`` roll, pitch, yaw rate, thrust (cflib ``send_setpoint``)."""
    if len(data) >= 14:
        _roll, _pitch, _yaw_rate, thrust = struct.unpack_from("<fffH", data)
        vehicle.setpoint_attitude(t_s, thrust)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class HighLevel:
    """The high-level commander port of one vehicle (its group mask lives here)."""

    def __init__(self, vehicle: Vehicle, group_mask: int = 0):
        self.vehicle = vehicle
        self.group_mask = group_mask
        # hlCommander.vtoff / vland: the speeds of takeoff and land "with velocity"
        self.takeoff_velocity_m_s = 0.5
        self.land_velocity_m_s = 0.5

    def in_group(self, g: int) -> bool:
        return g == ALL_GROUPS or (g & self.group_mask) != 0

    def answer(self, t_s: float, data: bytes) -> bytes | None:
        if not data:
            return None
        try:
            ret = self._handle(t_s, data[0], data[1:])
        except struct.error:
            ret = errno.EINVAL
        head = (data + b"\0\0\0")[:3]
        return head + bytes((ret & 0xFF,))

    def _handle(self, t_s: float, cmd: int, body: bytes) -> int:
        v = self.vehicle
        if cmd == HL_SET_GROUP_MASK:
            (self.group_mask,) = struct.unpack_from("<B", body)
            return 0
        if cmd == HL_STOP:
            (g,) = struct.unpack_from("<B", body)
            return v.hl_stop(t_s) if self.in_group(g) else 0
        if cmd in (HL_TAKEOFF_2, HL_LAND_2):
            g, height, yaw, use_current, duration = struct.unpack_from("<Bff?f", body)
            if not self.in_group(g) or not _finite(height, yaw, duration):
                return 0
            yaw_deg = None if use_current else math.degrees(yaw)
            fn = v.takeoff if cmd == HL_TAKEOFF_2 else v.land
            return fn(t_s, height, yaw_deg, duration)
        if cmd in (HL_TAKEOFF, HL_LAND):  # deprecated: no yaw, hover yaw 0
            g, height, duration = struct.unpack_from("<Bff", body)
            if not self.in_group(g) or not _finite(height, duration):
                return 0
            fn = v.takeoff if cmd == HL_TAKEOFF else v.land
            return fn(t_s, height, 0.0, duration)
        if cmd in (HL_TAKEOFF_WITH_VELOCITY, HL_LAND_WITH_VELOCITY):
            g, height, relative, yaw, use_current, velocity = struct.unpack_from("<Bf?f?f", body)
            if not self.in_group(g) or not _finite(height, yaw, velocity):
                return 0
            z = v.estimated(t_s)[0].z
            if cmd == HL_TAKEOFF_WITH_VELOCITY:
                target = height + z if relative else height
                speed = velocity if velocity > 0 else self.takeoff_velocity_m_s
            else:
                target = z - height if relative else height
                speed = velocity if velocity > 0 else self.land_velocity_m_s
            duration = max(abs(target - z) / speed, 1e-3)
            yaw_deg = None if use_current else math.degrees(yaw)
            fn = v.takeoff if cmd == HL_TAKEOFF_WITH_VELOCITY else v.land
            return fn(t_s, target, yaw_deg, duration)
        if cmd in (HL_GO_TO, HL_GO_TO_2):
            if cmd == HL_GO_TO:
                g, relative, x, y, z, yaw, duration = struct.unpack_from("<BBfffff", body)
                linear = False
            else:
                g, relative, linear, x, y, z, yaw, duration = struct.unpack_from("<BBBfffff", body)
            if not self.in_group(g) or not _finite(x, y, z, yaw, duration):
                return 0
            return v.go_to(t_s, Vec3(x, y, z), math.degrees(yaw), duration, bool(relative), bool(linear))
        if cmd in (HL_START_TRAJECTORY, HL_DEFINE_TRAJECTORY, HL_START_TRAJECTORY_2, HL_SPIRAL):
            return errno.ENOEXEC  # uploaded trajectories are not emulated
        return errno.ENOEXEC
