"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT decoded into the vehicle's local ENU frame.

PX4 reads the ``type_mask`` per axis: an ignored (or NaN) position or velocity
component is simply not set. A setpoint counts for offboard only when it sets a
position or a velocity; acceleration and force setpoints are not emulated.
Positions with velocities are a position target with velocity feed-forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hail.frames import Frame
from hail.types import Geodetic, Vec3

IGNORE_X, IGNORE_Y, IGNORE_Z = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_ACCEL = 64 | 128 | 256
FORCE_SET = 512
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048

FRAME_LOCAL_NED = 1
FRAME_BODY_NED = 8
FRAME_BODY_OFFSET_NED = 9
GLOBAL_AMSL = (0, 5)  # MAV_FRAME_GLOBAL(_INT): altitude above mean sea level
GLOBAL_RELATIVE = (3, 6)  # ..._RELATIVE_ALT(_INT): altitude above home
GLOBAL_TERRAIN = (10, 11)  # ..._TERRAIN_ALT(_INT): above the ground (flat here)

Axes = tuple  # three floats, NaN where not set


class SetpointError(ValueError):
    """A setpoint PX4 would ignore; the message says why (sent as STATUSTEXT)."""


@dataclass(frozen=True)
class Setpoint:
    """What an offboard setpoint asks for, in local ENU metres (NaN: that axis is not set)."""

    time_s: float
    position: Axes  # ENU
    velocity: Axes  # ENU, feed-forward when a position is set too
    yaw_ned_rad: float  # NaN: keep the heading

    @property
    def has_position(self) -> bool:
        return any(math.isfinite(c) for c in self.position)

    @property
    def has_velocity(self) -> bool:
        return any(math.isfinite(c) for c in self.velocity)

    @property
    def position_only(self) -> bool:
        """All three position axes and nothing else: a plain go-to target."""
        return all(math.isfinite(c) for c in self.position) and not self.has_velocity


def _pick(mask: int, bits: tuple[int, int, int], values) -> list[float]:
    out = []
    for bit, v in zip(bits, values):
        v = float(v)
        out.append(math.nan if (mask & bit) or not math.isfinite(v) else v)
    return out


def _ned_to_enu(n: float, e: float, d: float) -> Axes:
    return (e, n, -d)


def _check(mask: int, pos, vel) -> None:
    has_accel = (mask & IGNORE_ACCEL) != IGNORE_ACCEL
    if has_accel and mask & FORCE_SET:
        raise SetpointError("force setpoints are not supported")
    if not any(math.isfinite(c) for c in (*pos, *vel)):
        raise SetpointError("acceleration-only setpoints are not emulated" if has_accel else "setpoint sets nothing")


def decode_local_ned(msg, now_s: float, position: Vec3, yaw_ned_rad: float) -> Setpoint:
    """SET_POSITION_TARGET_LOCAL_NED; ``position`` (ENU) and yaw are the vehicle's, for body frames."""
    mask = msg.type_mask
    pos = _pick(mask, (IGNORE_X, IGNORE_Y, IGNORE_Z), (msg.x, msg.y, msg.z))
    vel = _pick(mask, (IGNORE_VX, IGNORE_VY, IGNORE_VZ), (msg.vx, msg.vy, msg.vz))
    _check(mask, pos, vel)
    frame = msg.coordinate_frame
    if frame == FRAME_LOCAL_NED:
        pos_enu, vel_enu = _ned_to_enu(*pos), _ned_to_enu(*vel)
    elif frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED):
        c, s = math.cos(yaw_ned_rad), math.sin(yaw_ned_rad)

        def rotate(v):  # forward-right-down about the current heading to NED
            return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])

        # NaN axes stay NaN through the rotation only where they do not mix: a partial
        # horizontal pair is read as 0 in the other axis.
        def rot_axes(v):
            if math.isnan(v[0]) and math.isnan(v[1]):
                return (math.nan, math.nan, v[2])
            return rotate((0.0 if math.isnan(v[0]) else v[0], 0.0 if math.isnan(v[1]) else v[1], v[2]))

        n, e, d = rot_axes(pos)
        offset = _ned_to_enu(n, e, d)  # an offset from where the vehicle is
        pos_enu = tuple(p + o if math.isfinite(o) else math.nan for p, o in zip(position, offset))
        vel_enu = _ned_to_enu(*rot_axes(vel))
    else:
        raise SetpointError(f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {frame} unsupported")
    yaw = math.nan if mask & IGNORE_YAW else float(msg.yaw)
    return Setpoint(now_s, pos_enu, vel_enu, yaw)


def decode_global_int(msg, now_s: float, frame: Frame, home_alt_m: float, ground_alt_m: float) -> Setpoint:
    """SET_POSITION_TARGET_GLOBAL_INT into the local ENU of ``frame`` (the vehicle's EKF origin)."""
    mask = msg.type_mask
    f = msg.coordinate_frame
    if f in GLOBAL_AMSL:
        alt_base = 0.0
    elif f in GLOBAL_RELATIVE:
        alt_base = home_alt_m
    elif f in GLOBAL_TERRAIN:
        alt_base = ground_alt_m
    else:
        raise SetpointError(f"SET_POSITION_TARGET_GLOBAL_INT coordinate frame {f} unsupported")
    lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
    horizontal = not (mask & IGNORE_X or mask & IGNORE_Y)
    vertical = not (mask & IGNORE_Z) and math.isfinite(msg.alt)
    vel = _pick(mask, (IGNORE_VX, IGNORE_VY, IGNORE_VZ), (msg.vx, msg.vy, msg.vz))
    o = frame.origin
    p = frame.to_enu(Geodetic(lat if horizontal else o.lat_deg, lon if horizontal else o.lon_deg,
                              alt_base + msg.alt if vertical else o.alt_m))
    pos_enu = (p.x if horizontal else math.nan, p.y if horizontal else math.nan, p.z if vertical else math.nan)
    _check(mask, pos_enu, vel)
    yaw = math.nan if mask & IGNORE_YAW else float(msg.yaw)
    return Setpoint(now_s, pos_enu, _ned_to_enu(*vel), yaw)
