"""SimWorld: what all simulated vehicles of one run share.

Each vehicle's state is its current analytic Motion, so anything that needs
positions (a radio-contact model, a benchmark) reads them here at any time, and
listeners hear about every plan change to reschedule their own events.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from hail.errors import DriverError
from hail.seeding import generator
from hail.types import Vec3

from hail.model import Motion

#: called with (vehicle_id, motion); motion is None when the vehicle leaves the world
MotionListener = Callable[[str, "Motion | None"], None]


class SimWorld:
    def __init__(self, seed: int = 0):
        self.rng: np.random.Generator = generator(seed)  # np.random.default_rng(seed)'s stream, cheaper
        self.events = 0  # vehicle events processed: motion plans and telemetry samples emitted
        self._motions: dict[str, Motion] = {}
        self._listeners: list[MotionListener] = []

    @property
    def vehicle_ids(self) -> tuple[str, ...]:
        return tuple(self._motions)

    def on_motion_change(self, callback: MotionListener) -> None:
        self._listeners.append(callback)

    def add_vehicle(self, vehicle_id: str, motion: Motion) -> None:
        if vehicle_id in self._motions:
            raise DriverError(f"vehicle id '{vehicle_id}' is already in this sim world")
        self.set_motion(vehicle_id, motion)

    def set_motion(self, vehicle_id: str, motion: Motion) -> None:
        self._motions[vehicle_id] = motion
        if self._listeners:  # none, usually: every plan change comes here
            self._notify(vehicle_id, motion)

    def remove_vehicle(self, vehicle_id: str) -> None:
        if self._motions.pop(vehicle_id, None) is not None:
            self._notify(vehicle_id, None)

    def motion_of(self, vehicle_id: str) -> Motion:
        return self._motions[vehicle_id]

    def position_of(self, vehicle_id: str, t_s: float) -> Vec3:
        return self._motions[vehicle_id].position_at(t_s)

    def _notify(self, vehicle_id: str, motion: Motion | None) -> None:
        for callback in list(self._listeners):
            callback(vehicle_id, motion)
