"""The fence guard: a velocity command is stopped (hold) before it would take the vehicle out of the geofence.

The guard predicts the motion the shared vehicle model flies for the command: the ramp from
the current velocity to the commanded one (at the acceleration implied by the driver's
``stopping_time_s``), then the commanded velocity. A hold at instant t brakes along the
velocity of that instant to a stop point; the guard holds at the latest instant (less a
lead) at which both the path so far and that braking path stay inside.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

from . import clock
from .bounds import Geofence
from .model.kinematics import Segment, plan_velocity
from .types import Vec3
from .vloop import running_loop

_hypot = math.hypot
_INF = math.inf

_STILL = Vec3()

LEAD_S = 0.2  # hold this long before the last safe instant (timer and telemetry latency)
RAMP_SAMPLES = 32  # braking paths checked along a speed ramp


def accel_m_s2(driver, speed_m_s: float) -> float | None:
    """The braking deceleration the driver's ``stopping_time_s`` implies at this speed (None: instant)."""
    if speed_m_s <= 0:
        speed_m_s = 1.0
    t_s = driver.stopping_time_s(speed_m_s)
    return speed_m_s / t_s if t_s > 0 else None


def stop_point(p: Vec3, v: Vec3, accel: float | None) -> Vec3:
    """Where a vehicle at ``p`` moving at ``v`` comes to rest braking at ``accel`` (straight along v)."""
    if accel is None:
        return p
    return p + v.scale(v.norm() / (2 * accel))


def _ramp_check(fence, motion, accel: float):
    """``safe(t)``: the path from where ``motion`` is at t to where a hold would stop stays inside.

    Sampled 32 times per velocity command: for a convex ``Geofence`` the same arithmetic inline (the
    segment's state, the stop point, ``contains`` of both ends, which is all ``contains_path`` does for
    a convex fence), without a Vec3 or a call per step."""
    def safe(t_s: float) -> bool:
        p, v = motion.state_at(t_s)
        return fence.contains_path(p, stop_point(p, v, accel))

    cls = type(fence)
    if not (cls.contains is Geofence.contains and cls.contains_path is Geofence.contains_path):
        return safe
    edges = fence._convex_edges
    if edges is None:
        return safe
    lo_m, hi_m = fence.altitude_min_m, fence.altitude_max_m
    two_a = 2 * accel
    hypot = math.hypot

    def inside(x: float, y: float, z: float) -> bool:
        if not lo_m <= z <= hi_m:
            return False
        for x1, y1, dx, dy, tol in edges:
            if dx * (y - y1) - dy * (x - x1) < -tol:
                return False
        return True

    def safe_convex(t_s: float) -> bool:
        seg = motion._segment(t_s, left=False)
        if t_s >= seg.t1_s:  # past a finite last segment (not in a velocity plan): the general way
            return safe(t_s)
        t0_s = seg.t0_s
        dt = min(max(t_s, t0_s), seg.t1_s) - t0_s
        (px, py, pz), (vx, vy, vz), (ax, ay, az) = seg.p0, seg.v0, seg.a
        h = 0.5 * dt * dt
        x, y, z = px + vx * dt + ax * h, py + vy * dt + ay * h, pz + vz * dt + az * h
        wx, wy, wz = vx + ax * dt, vy + ay * dt, vz + az * dt
        k = hypot(wx, wy, wz) / two_a
        return inside(x, y, z) and inside(x + wx * k, y + wy * k, z + wz * k)

    return safe_convex


def _instant_hold_s(fence: Geofence, p0, v1: Vec3) -> float:
    """``last_safe_hold_s`` of an instant velocity change in a ``Geofence``, with one containment test.

    The general path's state at 0 of the segment from ``p0`` at ``v1`` is ``p0`` (``x + v * 0.0 + 0.0``:
    the same value; only a zero's sign can differ, which no comparison or sum here sees), the path
    from it to itself is ``contains(p0)`` (no crossing without a length), and ``exit_time_s`` tests
    ``contains(p0)`` itself (0 outside)."""
    if v1.norm() == 0:
        return math.inf if fence.contains(p0) else 0.0
    return 0.0 + fence.exit_time_s(p0, v1)


def last_safe_hold_s(fence, p0: Vec3, v0: Vec3, v1: Vec3, accel: float | None) -> float:
    """Seconds from now until the latest instant a hold still stops inside ``fence`` (inf: never
    needed; 0: hold now), for a vehicle at ``p0`` moving at ``v0`` commanded to ``v1``."""
    if accel is None:
        # An instant change of velocity: no ramp, so the whole answer is how long the straight line at
        # v1 stays inside (exactly what the general path below computes for this motion, without it).
        if type(fence) is Geofence:
            return _instant_hold_s(fence, p0, v1)
        p, v = Segment(0.0, Vec3(*p0), Vec3(*v1), _STILL).state_at(0.0)
        if not fence.contains_path(p, p):
            return 0.0
        if v1.norm() == 0:
            return math.inf
        return 0.0 + fence.exit_time_s(p, v1)
    motion = plan_velocity(0.0, p0, v0, v1, accel)
    ramp_s = motion.end_time_s

    safe = _ramp_check(fence, motion, accel)

    if not safe(0.0):
        return 0.0
    last = 0.0
    for k in range(1, RAMP_SAMPLES + 1 if ramp_s > 0 else 1):
        t_s = ramp_s * k / RAMP_SAMPLES
        if not safe(t_s):
            return last
        last = t_s
    if v1.norm() == 0:
        return math.inf
    # At steady velocity the stop point moves at v1 along one line from the path checked at the
    # ramp's end: the first boundary it meets ends the safe time.
    p, v = motion.state_at(ramp_s)
    return ramp_s + fence.exit_time_s(stop_point(p, v, accel), v1)


class FenceGuard:
    """The hold deadline of the velocity command in flight, on one timer.

    A 10 Hz velocity loop moves the deadline at every command. The timer is re-armed only when the
    deadline comes earlier: one due later lets the armed timer fire and look again (it re-arms for
    the deadline of that instant), so the hold still falls exactly at the latest command's deadline."""

    __slots__ = ("_v", "_timer", "_due_s")

    def __init__(self, vehicle: Any):  # a hail.vehicle.Vehicle, which owns this
        self._v = vehicle
        self._timer: asyncio.TimerHandle | None = None
        self._due_s: float | None = None  # the loop time of the hold (None: no velocity command to guard)

    @property
    def due_s(self) -> float | None:
        """The loop time at which the guard holds the vehicle (None: disarmed)."""
        return self._due_s

    def watch(self, velocity: Vec3) -> None:
        """Arm the guard for an accepted velocity command."""
        v = self._v
        fence = v.bounds.geofence
        if fence is None:
            return self.cancel()
        speed_m_s = _hypot(*velocity)  # velocity.norm()
        if speed_m_s == 0:
            return self.cancel()
        # Dead-reckon from the last sample: periodic telemetry can be up to a period old. (The sample's
        # own fields, as ``v.state`` would report them, without building a State per command.)
        tel = v._telemetry_now()
        if tel is None:
            s = v.state
            position, vel, age_s = s.position, s.velocity, s.age_s
        else:
            position, vel, age_s = tel.position, tel.velocity, clock.now() - tel.time_s
        here = position + vel.scale(age_s) if age_s > 0 else position
        vel_m_s = _hypot(*vel)  # vel.norm()
        accel = accel_m_s2(v.driver, speed_m_s if speed_m_s > vel_m_s else vel_m_s)  # max(vel_m_s, speed_m_s)
        if accel is None and type(fence) is Geofence and (exit_time_s := fence._exit_time_fn) is not None:
            # last_safe_hold_s of an instant change in a convex Geofence: _instant_hold_s (whose zero-speed
            # case was returned above) is 0.0 + exit_time_s, which is this fence's generated function
            safe_s = 0.0 + exit_time_s(here, velocity)
        else:
            safe_s = last_safe_hold_s(fence, here, vel, velocity, accel)
        if not -_INF < safe_s < _INF:  # not math.isfinite(safe_s): never needed
            return self.cancel()
        loop = running_loop()  # call_later(delay) is call_at(time() + delay): one call less
        delay_s = safe_s - LEAD_S
        self._due_s = due_s = loop.time() + (delay_s if delay_s > 0.0 else 0.0)
        timer = self._timer
        if timer is not None:
            if timer._when <= due_s:
                return  # it fires first, and looks again
            timer.cancel()
        self._timer = loop.call_at(due_s, self._fire)

    def disarm(self) -> None:
        """No deadline until the next ``watch`` (a velocity command on its way): the timer, left armed
        for that command to take over, finds nothing to do if it fires first. ``cancel`` if none comes."""
        self._due_s = None

    def cancel(self) -> None:
        self._due_s = None
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _fire(self) -> None:
        timer, self._timer = self._timer, None
        due_s = self._due_s
        if due_s is None:
            return
        if timer._when < due_s:  # a later command moved the deadline along
            self._timer = running_loop().call_at(due_s, self._fire)
            return
        self._due_s = None
        self._v.safety_hold("fence_guard_hold", "velocity command would leave the geofence")
