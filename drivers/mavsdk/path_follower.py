"""A goto as velocity setpoints: the commanded speed is what a real multicopter flies.

PX4's position controller chases a moving position setpoint: whenever the vehicle lags
it (and with a GPS estimate it always does a little) it adds a correction on top of the
feed-forward velocity, so the true speed exceeds the commanded one a third of the time.
Velocity setpoints go to PX4's velocity loop instead. Each tick this follower looks at
where the vehicle is and asks for a velocity along the straight line to the target, with
a cross-track correction that is capped, and the sum never faster than the commanded
speed: speeding up at the ramp, braking so as to stop at the target. Close to the target
it hands over to a position setpoint there, which PX4 holds.
"""

from __future__ import annotations

import math

from hail.types import Vec3

CROSS_GAIN_PER_S = 1.0  # cross-track correction per metre off the line
CROSS_SHARE = 0.5  # of the commanded speed, at most, for the cross-track correction
CAPTURE_M = 0.3  # this close to the target, a position setpoint takes over
BRAKE_SHARE = 0.8  # brake at this share of the ramp's acceleration: the velocity loop lags


class PathFollower:
    """The velocity to fly now, from the vehicle's position, along the line ``start`` to ``target``."""

    def __init__(self, start: Vec3, start_velocity: Vec3, target: Vec3, speed_m_s: float,
                 accel_m_s2: float | None):
        self.start, self.target, self.speed_m_s = start, target, speed_m_s
        self.accel_m_s2 = accel_m_s2 if accel_m_s2 else math.inf
        line = target - start
        self.length_m = line.norm()
        self.unit = line.scale(1.0 / self.length_m) if self.length_m > 0 else Vec3()
        # the ramp starts from the speed the vehicle already has along the line
        self._along_m_s = max(0.0, _dot(start_velocity, self.unit))
        self._last_s: float | None = None
        self.captured = self.length_m <= CAPTURE_M

    def velocity(self, t_s: float, position: Vec3) -> Vec3 | None:
        """The velocity setpoint (ENU m/s), or None once the target is captured (hold it by position)."""
        if self.captured or (self.target - position).norm() <= CAPTURE_M:
            self.captured = True
            return None
        dt_s = 0.0 if self._last_s is None else max(0.0, t_s - self._last_s)
        self._last_s = t_s
        offset = position - self.start
        along_m = _dot(offset, self.unit)
        cross = offset - self.unit.scale(along_m)  # from the line to the vehicle
        correction = cross.scale(-CROSS_GAIN_PER_S)
        cap_m_s = CROSS_SHARE * self.speed_m_s
        if correction.norm() > cap_m_s:
            correction = correction.scale(cap_m_s / correction.norm())
        remaining_m = self.length_m - along_m  # negative: past the target, come back
        brake_m_s = math.sqrt(2.0 * BRAKE_SHARE * self.accel_m_s2 * abs(remaining_m)) \
            if math.isfinite(self.accel_m_s2) else math.inf
        room_m_s = math.sqrt(max(0.0, self.speed_m_s ** 2 - correction.norm() ** 2))
        ramp_m_s = self._along_m_s + self.accel_m_s2 * dt_s if math.isfinite(self.accel_m_s2) else math.inf
        along_m_s = min(room_m_s, brake_m_s, ramp_m_s)
        self._along_m_s = along_m_s
        return self.unit.scale(math.copysign(along_m_s, remaining_m)) + correction


def _dot(a: Vec3, b: Vec3) -> float:
    return a.x * b.x + a.y * b.y + a.z * b.z
