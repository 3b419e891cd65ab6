"""What each command checks and what it sends, shared by the algorithm and operator paths.

Building an order checks its arguments (``INVALID``), the driver's capability
(``UNSUPPORTED``) and the bounds (``SPEED_LIMIT``, ``OUT_OF_BOUNDS``), raising
``CommandRejected`` before anything reaches the driver. The order's ``call`` is the
driver call plus the bookkeeping that follows its acceptance.
"""

from __future__ import annotations

import math
from typing import Any, Awaitable, NamedTuple

from .commands import MAX_COORD_M, MAX_SPEED_M_S, as_positive, as_vec3
from .errors import CommandRejected, Reason
from .fence_guard import accel_m_s2
from .model.kinematics import plan_goto
from .types import Vec3


def _fmt(p) -> str:
    return "(" + ", ".join(f"{c:.2f}" for c in p) + ")"


class Order(NamedTuple):
    command: str
    call: Awaitable[None]
    args: dict
    motion: bool = True  # supersedes the motion command in flight (hail.slot)


class Orders:
    __slots__ = ("_v",)

    def __init__(self, vehicle: Any):  # a hail.vehicle.Vehicle, which owns this (no import: no circle)
        self._v = vehicle

    def _capable(self, command: str, capability: str) -> None:
        driver = self._v.driver
        if capability not in driver.capabilities:
            raise CommandRejected(Reason.UNSUPPORTED, f"driver '{driver.name}' cannot {capability}", command)

    def arm(self) -> Order:
        self._capable("arm", "arm")
        return Order("arm", self._v.driver.arm(), {}, motion=False)

    def goto(self, point, speed_m_s) -> Order:
        v = self._v
        target = as_vec3(point, "point", "goto")
        here = v.known_position()
        if speed_m_s is None:
            speed_m_s = self._fastest_allowed(here, target)
            if not math.isfinite(speed_m_s):
                raise CommandRejected(Reason.INVALID, "speed_m_s is required when no speed limit is set", "goto")
        speed = as_positive(speed_m_s, "speed_m_s", "goto", limit=self._speed_bound(), unit="m/s")
        self._capable("goto", "goto")
        target, speed = v.bounds.check_goto(here, target, speed)
        self._check_flown_path(here, target, speed)
        return Order("goto", self._goto(target, speed), {"target": list(target), "speed_m_s": speed})

    def _check_flown_path(self, here: Vec3 | None, target: Vec3, speed: float) -> None:
        """Reject a goto whose braking would carry the vehicle out of the fence.

        A vehicle too fast to stop within the straight line brakes past the target first (the
        shared model flies it so, as a real one would). We reject rather than bend the model's
        path: a path that stays on the line is what the bounds check approved, and a curve
        the model invented would be no more like what a real autopilot flies.
        """
        v = self._v
        fence = v.bounds.geofence
        if fence is None or here is None:
            return
        velocity = v._telemetry_now().velocity  # what ``v.state.velocity`` is (``here`` is known), no State built
        speed_now = velocity.norm()
        if speed_now == 0:  # at rest: nothing to brake from
            return
        accel = accel_m_s2(v.driver, max(speed_now, speed))
        if accel is None:
            return
        motion = plan_goto(0.0, here, velocity, target, speed, accel)
        points = [seg.p0 for seg in motion.segments] + [target]
        if not fence.contains(here):
            # A vehicle outside (the safety monitor bringing it back): these checks keep a vehicle
            # in, so only the part of the path from where it is inside again is held to them.
            points = points[next(i for i, p in enumerate(points) if fence.contains(p)):]
        for a, b in zip(points, points[1:]):
            if not fence.contains_path(a, b):
                far = max(points, key=lambda p: p.dist(target))
                raise CommandRejected(
                    Reason.OUT_OF_BOUNDS, f"path to {_fmt(target)} leaves the geofence: braking from "
                    f"{speed_now:.2f} m/s carries the vehicle to {_fmt(far)}", "goto")

    def _speed_bound(self) -> float:
        """What an argument may ask for: beyond a configured limit the bounds say SPEED_LIMIT (or clip);
        without one, beyond the physical bound is INVALID."""
        limit = self._v.bounds.limits.max_speed_m_s
        return math.inf if math.isfinite(limit) else MAX_SPEED_M_S

    def _fastest_allowed(self, here: Vec3 | None, target: Vec3) -> float:
        """The default goto speed: the speed limit, lowered so that the climb or descent along this
        path stays within the vertical limit."""
        limits = self._v.bounds.limits
        speed = limits.max_speed_m_s
        if here is not None and math.isfinite(limits.max_vertical_speed_m_s):
            dz_m, dist_m = abs(target.z - here.z), target.dist(here)
            if dz_m > 0:
                # a hair under: the bounds recompute the vertical part, and rounding must not exceed the limit
                speed = min(speed, limits.max_vertical_speed_m_s * dist_m / dz_m * (1 - 1e-12))
        return speed

    async def _goto(self, target: Vec3, speed: float) -> None:
        v = self._v
        v.fence_guard.cancel()
        await v.driver.goto(target, speed)
        v.target = target

    def set_velocity(self, velocity) -> Order:
        bound = self._speed_bound()
        vel = as_vec3(velocity, "velocity", "set_velocity", limit=bound, unit="m/s")
        speed_m_s = math.hypot(*vel)
        if speed_m_s > bound:
            raise CommandRejected(Reason.INVALID, f"velocity speed {speed_m_s:g} m/s is beyond the bound of "
                                  f"{bound:g} m/s", "set_velocity")
        self._capable("set_velocity", "velocity")
        vel = self._v.bounds.check_velocity(vel)
        return Order("set_velocity", self._velocity(vel), {"velocity": list(vel)})

    async def _velocity(self, vel: Vec3) -> None:
        v = self._v
        guard = v.fence_guard
        guard.disarm()  # its timer is this command's to re-use
        try:
            await v.driver.set_velocity(vel)
        except BaseException:
            guard.cancel()
            raise
        v.target = None
        guard.watch(vel)

    def hold(self) -> Order:
        self._capable("hold", "hold")
        return Order("hold", self._stop(self._v.driver.hold), {})

    def land(self) -> Order:
        self._capable("land", "land")
        return Order("land", self._stop(self._v.driver.land), {})

    async def _stop(self, send) -> None:
        v = self._v
        v.fence_guard.cancel()
        await send()
        v.target = None

    def takeoff(self, altitude_m) -> Order:
        alt = as_positive(altitude_m, "altitude_m", "takeoff", limit=MAX_COORD_M, unit="m")
        self._capable("takeoff", "takeoff")
        fence = self._v.bounds.geofence
        if fence is not None and not fence.altitude_min_m <= alt <= fence.altitude_max_m:
            raise CommandRejected(Reason.OUT_OF_BOUNDS, f"altitude {alt:g} m outside the geofence band "
                                  f"[{fence.altitude_min_m:g}, {fence.altitude_max_m:g}] m", "takeoff")
        return Order("takeoff", self._takeoff(alt), {"altitude_m": alt})

    async def _takeoff(self, alt: float) -> None:
        v = self._v
        v.fence_guard.cancel()  # a climb supersedes the velocity command the guard was for
        await v.driver.takeoff(alt)
