"""The position estimate (and the localization port that feeds it).

Without motion capture (``mocap_only`` False) the estimate is the truth, as for a
Crazyflie with a positioning deck. A mocap-only Crazyflie knows its position only from
the external positions (or poses) it receives: the estimate is the truth shifted by
``offset`` (estimate minus truth), which each external position resets to what it says;
before the first one the estimate sits at the origin, where the Kalman filter starts.
More than ``valid_s`` (0.5 s) without one and the estimate is invalid: its variance grows
by 1 m^2/s (capped at 100), as ``kalman.varPX/Y/Z`` show. Commands given in the estimate's
frame are flown by the truth minus the offset, so a vehicle steered by a shifted mocap
flies shifted. An external pose's orientation sets the estimated yaw the same way.

Localization port packets (cflib ``Localization``): channel 0 external position
``<fff``; channel 1 generic: ``EXT_POSE`` (8) ``<Bfffffff`` (x, y, z, qx, qy, qz, qw),
``EMERGENCY_STOP`` (3), ``EMERGENCY_STOP_WATCHDOG`` (4).
"""

from __future__ import annotations

import math
import struct
from typing import NamedTuple

from hail.types import Vec3

POSITION_CHANNEL, GENERIC_CHANNEL = 0, 1
EMERGENCY_STOP, EMERGENCY_STOP_WATCHDOG, EXT_POSE = 3, 4, 8
VALID_S = 0.5
FED_VARIANCE_M2 = 1e-4
MAX_VARIANCE_M2 = 100.0


class Localization(NamedTuple):
    kind: str  # "extpos", "extpose", "emergency_stop", "emergency_stop_watchdog"
    position: Vec3 | None = None
    quaternion: tuple[float, float, float, float] | None = None


def decode(channel: int, data: bytes) -> Localization | None:
    if channel == POSITION_CHANNEL and len(data) >= 12:
        x, y, z = struct.unpack_from("<fff", data)
        return Localization("extpos", Vec3(x, y, z))
    if channel == GENERIC_CHANNEL and data:
        kind = data[0]
        if kind == EXT_POSE and len(data) >= 29:
            x, y, z, qx, qy, qz, qw = struct.unpack_from("<fffffff", data, 1)
            return Localization("extpose", Vec3(x, y, z), (qx, qy, qz, qw))
        if kind == EMERGENCY_STOP:
            return Localization("emergency_stop")
        if kind == EMERGENCY_STOP_WATCHDOG:
            return Localization("emergency_stop_watchdog")
    return None


def yaw_from_quaternion(q: tuple[float, float, float, float]) -> float:
    """Yaw (rad, about z, counter-clockwise) of an (x, y, z, w) quaternion."""
    qx, qy, qz, qw = q
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def quaternion_from_yaw(yaw_rad: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw_rad / 2.0), math.cos(yaw_rad / 2.0))


class Estimate:
    def __init__(self, mocap_only: bool, truth: Vec3):
        self.mocap_only = mocap_only
        # a mocap-only Kalman filter starts at the origin
        self.offset = Vec3(-truth.x, -truth.y, -truth.z) if mocap_only else Vec3()
        self.last_fed_s: float | None = None
        self.last_external: Vec3 | None = None
        self.yaw_offset_deg = 0.0  # estimate minus truth, from external poses
        self.received = 0

    def feed(self, t_s: float, external: Vec3, truth: Vec3) -> None:
        self.offset = Vec3(external.x - truth.x, external.y - truth.y, external.z - truth.z)
        self.last_fed_s = t_s
        self.last_external = external
        self.received += 1

    def reset(self, truth: Vec3) -> None:
        """``kalman.resetEstimation``: back to the start (the origin for mocap-only), unfed."""
        if self.mocap_only:
            self.offset = Vec3(-truth.x, -truth.y, -truth.z)
            self.last_fed_s = None
            self.yaw_offset_deg = 0.0

    def valid(self, t_s: float) -> bool:
        if not self.mocap_only:
            return True
        return self.last_fed_s is not None and t_s - self.last_fed_s <= VALID_S

    def variance_m2(self, t_s: float) -> float:
        if self.valid(t_s):
            return FED_VARIANCE_M2
        since = VALID_S if self.last_fed_s is None else t_s - self.last_fed_s - VALID_S
        if self.last_fed_s is None:
            return MAX_VARIANCE_M2
        return min(MAX_VARIANCE_M2, FED_VARIANCE_M2 + since)

    def to_estimate(self, truth: Vec3) -> Vec3:
        o = self.offset
        return Vec3(truth.x + o.x, truth.y + o.y, truth.z + o.z)

    def to_truth(self, estimate: Vec3) -> Vec3:
        o = self.offset
        return Vec3(estimate.x - o.x, estimate.y - o.y, estimate.z - o.z)
