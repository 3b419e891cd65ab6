"""The fence guard: a velocity command is stopped (hold) just before it would leave the geofence."""

from __future__ import annotations

import asyncio
import math
from typing import Any

from .types import Vec3

LEAD_S = 0.2  # hold this long before a velocity command would cross the fence


class FenceGuard:
    __slots__ = ("_v", "_timer")

    def __init__(self, vehicle: Any):  # a hail.vehicle.Vehicle, which owns this
        self._v = vehicle
        self._timer: asyncio.TimerHandle | None = None

    def watch(self, velocity: Vec3) -> None:
        """Arm the guard for an accepted velocity command."""
        v = self._v
        fence = v.bounds.geofence
        if fence is None or velocity.norm() == 0:
            return
        # Dead-reckon from the last sample: periodic telemetry can be up to a period old.
        s = v.state
        here = s.position + s.velocity.scale(s.age_s) if s.age_s > 0 else s.position
        inside_s = fence.exit_time_s(here, velocity)
        if math.isfinite(inside_s):
            lead_s = LEAD_S + 0.5 * v.driver.stopping_time_s(velocity.norm())  # room to brake
            self._timer = asyncio.get_running_loop().call_later(max(0.0, inside_s - lead_s), self._fire)

    def cancel(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _fire(self) -> None:
        self._timer = None
        self._v.safety_hold("fence_guard_hold", "velocity command would leave the geofence")
