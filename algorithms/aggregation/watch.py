"""Safety, measured: the closest any two vehicles came, and whether every vehicle stayed in the geofence.

Sampled on the control grid; between two ticks each pair's closest approach is taken on the straight
segments from the previous positions to the current ones (exact on the simulator, where a velocity
command holds until the next tick). An observation only: it commands nothing.
"""

from __future__ import annotations

import math

from hail import clock


def closest_approach_m(a0, a1, b0, b1) -> float:
    """Smallest distance between two points moving uniformly from a0 to a1 and from b0 to b1."""
    d0 = [a0[i] - b0[i] for i in range(3)]
    dv = [(a1[i] - a0[i]) - (b1[i] - b0[i]) for i in range(3)]
    vv = sum(c * c for c in dv)
    s = 0.0 if vv == 0 else max(0.0, min(1.0, -sum(d0[i] * dv[i] for i in range(3)) / vv))
    return math.hypot(*(d0[i] + s * dv[i] for i in range(3)))


class SafetyWatch:
    def __init__(self, agents, fence, period_s: float):
        self.agents = agents
        self.fence = fence
        self.period_s = period_s
        self.min_separation_m = math.inf
        self.closest: tuple[float, str, str] | None = None  # (t, vehicle, vehicle) of the minimum
        self.outside_fence = 0  # samples of a vehicle outside the geofence
        self.samples = 0
        self.tracks: list[tuple[float, list[tuple]]] = []  # (t, every vehicle's position) per tick
        self._last = None

    def sample(self, t_s: float) -> None:
        now = [tuple(a.state.position) for a in self.agents]
        last = self._last or now
        n = len(now)
        for i in range(n):
            for j in range(i + 1, n):
                d = closest_approach_m(last[i], now[i], last[j], now[j])
                if d < self.min_separation_m:
                    self.min_separation_m = d
                    self.closest = (t_s, self.agents[i].id, self.agents[j].id)
        if self.fence is not None:
            self.outside_fence += sum(not self.fence.contains(p) for p in now)
        self.samples += 1
        self.tracks.append((t_s, now))
        self._last = now

    async def run(self) -> None:
        k = math.ceil(clock.now() / self.period_s - 1e-9)
        while True:
            await clock.sleep_until(k * self.period_s)
            self.sample(k * self.period_s)
            k += 1
