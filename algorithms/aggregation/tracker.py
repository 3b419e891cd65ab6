"""Which rendezvous is on, and in what phase, from the schedule, the clock and the positions alone.

Every vehicle keeps its own tracker and feeds it what it observes at each control tick (every vehicle's
position: the paper's motion capture). The transitions depend only on those observations, the schedule
and the clock, so every tracker goes through the same phases at the same ticks and no vehicle ever tells
another that a meeting begins or ends:

- ``settling``: before the first rendezvous, until every vehicle is back at its vertex;
- ``waiting``: the scheduled wait after the previous cycle ended;
- ``closing``: the pair heads for the meeting point (its user-node attraction is zero) until the two are
  within the exchange range (``met``);
- ``meeting`` / returning: the pair exchanges data, then heads back; the cycle ends when both are within
  the return tolerance of their vertices, or ``rendezvous_timeout_s`` after the start whatever happens.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .schedule import Rendezvous, Schedule

SETTLING, WAITING, CLOSING, MET = "settling", "waiting", "closing", "met"


@dataclass
class Cycle:
    """One rendezvous as a tracker saw it (times on the run's clock)."""

    rendezvous: Rendezvous
    pair: tuple[int, int]
    start_s: float
    met_s: float | None = None
    end_s: float | None = None
    timed_out: bool = False

    @property
    def index(self) -> int:
        return self.rendezvous.index


@dataclass
class Tracker:
    schedule: Schedule
    vertices: list[tuple[float, float, float]]
    exchange_range_m: float
    return_tolerance_m: float
    rendezvous_timeout_s: float
    cycles_wanted: int | None = None  # None: for ever
    phase: str = SETTLING
    index: int = 0
    ready_at_s: float | None = None  # when the current wait ends
    cycles: list[Cycle] = field(default_factory=list)

    def pair(self, rv: Rendezvous) -> tuple[int, int]:
        n = len(self.vertices)
        return rv.edge, (rv.edge + 1) % n

    @property
    def current(self) -> Cycle | None:
        """The cycle in progress (closing or met), None between cycles."""
        return self.cycles[-1] if self.phase in (CLOSING, MET) else None

    @property
    def done(self) -> bool:
        return self.cycles_wanted is not None and len(self.cycles) >= self.cycles_wanted and self.phase == WAITING

    def _back(self, positions, who) -> bool:
        return all(math.dist(positions[i], self.vertices[i]) <= self.return_tolerance_m for i in who)

    def observe(self, t_s: float, positions) -> None:
        """Advance on the positions observed at tick ``t_s``."""
        if self.phase == SETTLING:
            if self._back(positions, range(len(self.vertices))):
                self._wait_from(t_s)
            return
        if self.phase == WAITING:
            if self.done or t_s < self.ready_at_s - 1e-9:
                return
            rv = self.schedule[self.index]
            self.cycles.append(Cycle(rv, self.pair(rv), t_s))
            self.phase = CLOSING
        cycle = self.cycles[-1]
        i, j = cycle.pair
        if self.phase == CLOSING and math.dist(positions[i], positions[j]) <= self.exchange_range_m:
            cycle.met_s = t_s
            self.phase = MET
            return  # the pair exchanges data at this tick: not back yet
        back = self.phase == MET and self._back(positions, cycle.pair)
        if back or t_s - cycle.start_s >= self.rendezvous_timeout_s - 1e-9:
            cycle.end_s = t_s
            cycle.timed_out = not back
            self.index += 1
            self._wait_from(t_s)

    def _wait_from(self, t_s: float) -> None:
        self.phase = WAITING
        self.ready_at_s = t_s + self.schedule[self.index].wait_s
