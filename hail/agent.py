"""The mobility agent: the one small API an algorithm is written against.

Every command returns once the gate, the bounds and the vehicle accepted it, or
raises ``CommandRejected`` with a reason code. Accepted is not arrived: use
``await agent.arrived(...)`` or the returned ``Command``'s ``arrived()``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from . import clock
from .commands import as_vec3
from .types import State, Vec3, fast_constructor


@dataclass(frozen=True)
class Command:
    """Handle of an accepted goto: where to, and when it was accepted."""

    _agent: Any  # the MobilityAgent that sent it
    kind: str
    target: Vec3 | None
    accepted_at_s: float

    async def arrived(self, tolerance_m: float | None = None, timeout_s: float | None = None, *,
                      horizontal_m: float | None = None, vertical_m: float | None = None) -> State:
        v = self._agent._v  # MobilityAgent.arrived, two coroutines less (this sits on every leg)
        return await v.gate.pending("arrived", v.arrival(self.target, tolerance_m, timeout_s, horizontal_m, vertical_m))


_new_command = fast_constructor(Command)


class MobilityAgent:
    """Algorithm-facing view of one vehicle. Its commands pass the autonomy gate.

    It wraps a ``hail.vehicle.Vehicle`` (which creates it; no import either way round)."""

    __slots__ = ("_v",)

    def __init__(self, vehicle: Any):
        self._v = vehicle

    @property
    def id(self) -> str:
        return self._v.id

    @property
    def state(self) -> State:
        """The latest state, synchronously."""
        return self._v.state

    def states(self):
        """``async for s in agent.states()``: every state from now on, in a stream of its own."""
        return self._v.states()

    @property
    def layer_m(self) -> float | None:
        """The altitude (local z, m) the run's launch gave this vehicle, None if the run did not launch
        it. Fly it rather than the altitude found at the start: the launch accepts a tolerance."""
        return self._v.layer_m

    @property
    def autonomous(self) -> bool:
        return self._v.gate.on

    async def wait_autonomous(self, timeout_s: float | None = None) -> None:
        """Return once the operator (or the runner) has switched Autonomy Mode on;
        ``hail.AutonomyTimeout`` after ``timeout_s``."""
        await self._v.gate.wait(True, timeout_s)

    async def goto(self, point, speed_m_s: float | None = None) -> Command:
        """Fly straight to ``point`` (local ENU metres) at ``speed_m_s``."""
        v = self._v
        await v.run_algorithm("goto", v.orders.goto, point, speed_m_s)
        return _new_command(self, "goto", v.target, clock.now())  # == v.state.time_s, without building a State

    async def set_velocity(self, velocity) -> None:
        v = self._v
        await v.run_algorithm("set_velocity", v.orders.set_velocity, velocity)

    async def hold(self) -> None:
        await self._v.run_algorithm("hold", self._v.orders.hold)

    async def takeoff(self, altitude_m: float) -> None:
        v = self._v
        await v.run_algorithm("takeoff", v.orders.takeoff, altitude_m)

    async def land(self) -> None:
        await self._v.run_algorithm("land", self._v.orders.land)

    async def arrived(self, target=None, tolerance_m: float | None = None, timeout_s: float | None = None, *,
                      horizontal_m: float | None = None, vertical_m: float | None = None) -> State:
        """Wait until ``target`` (default: the current goto target) is within ``horizontal_m`` in the
        horizontal plane and ``vertical_m`` in altitude (both 0.5 m by default; ``tolerance_m`` sets
        both at once).

        Cancelled with ``CommandCancelled`` if the gate closes meanwhile.
        """
        v = self._v
        goal = as_vec3(target, "target", "arrived") if target is not None else v.target
        return await v.gate.pending("arrived", v.arrival(goal, tolerance_m, timeout_s, horizontal_m, vertical_m))
