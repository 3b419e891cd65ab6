"""Watching a vehicle through noisy telemetry: windows of distinct samples, robust figures of them
(medians, a quantile of the speeds, a least-squares velocity), and waiting for the vehicle to settle.

A GPS vehicle's position estimate is noisy (PX4 SITL: horizontal p95 about 0.5 m, vertical
0.2-0.35 m) and a real autopilot overshoots, brakes and drifts back. One sample says little; the
median of a window, or a line fitted through it, says what the vehicle did.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from statistics import median
from typing import Callable

from .. import clock
from ..types import State, Vec3

POLL_S = 0.05  # the vehicle's state is polled: an event-driven simulator streams nothing while it moves
# Settled: this share of a window's speeds is below the threshold (a noisy spike or two is not motion).
SETTLED_QUANTILE = 0.8


@dataclass(frozen=True)
class Sample:
    time_s: float  # when the vehicle measured it (the state's time less its age)
    position: Vec3
    velocity: Vec3
    in_air: bool


@dataclass
class Window:
    """Distinct samples in time order (a state polled twice between two telemetry samples counts once)."""

    samples: list[Sample] = field(default_factory=list)

    def add(self, state: State) -> bool:
        if not (state.position.is_finite() and math.isfinite(state.age_s)):
            return False
        t_s = state.time_s - state.age_s
        if self.samples and t_s <= self.samples[-1].time_s + 1e-9:
            return False
        self.samples.append(Sample(t_s, state.position, state.velocity, state.in_air))
        return True

    def __len__(self) -> int:
        return len(self.samples)

    def drop_before(self, t_s: float) -> None:
        self.samples = [s for s in self.samples if s.time_s >= t_s]

    def since(self, t_s: float) -> "Window":
        return Window([s for s in self.samples if s.time_s >= t_s])

    def last(self, n: int) -> "Window":
        return Window(self.samples[-n:])

    def tail(self, duration_s: float) -> "Window":
        """The samples of the last ``duration_s`` of the window."""
        return self.since(self.samples[-1].time_s - duration_s) if self.samples else Window()

    @property
    def span_s(self) -> float:
        return self.samples[-1].time_s - self.samples[0].time_s if len(self.samples) > 1 else 0.0

    def median_position(self) -> Vec3:
        """The component-wise median position (NaN for an empty window)."""
        if not self.samples:
            return Vec3(math.nan, math.nan, math.nan)
        return Vec3(*(median(s.position[i] for s in self.samples) for i in range(3)))

    def median_velocity(self) -> Vec3:
        """The component-wise median velocity (NaN for an empty window)."""
        if not self.samples:
            return Vec3(math.nan, math.nan, math.nan)
        return Vec3(*(median(s.velocity[i] for s in self.samples) for i in range(3)))

    def speeds_m_s(self) -> list[float]:
        return [s.velocity.norm() for s in self.samples]

    def median_speed_m_s(self, horizontal: bool = False) -> float:
        if not self.samples:
            return math.nan
        return median(s.velocity.norm_xy() if horizontal else s.velocity.norm() for s in self.samples)

    def speed_quantile_m_s(self, q: float = SETTLED_QUANTILE) -> float:
        speeds = sorted(self.speeds_m_s())
        if not speeds:
            return math.nan
        return speeds[min(len(speeds) - 1, int(q * len(speeds)))]

    def fitted_velocity(self) -> Vec3:
        """The least-squares slope of position against time, per axis (NaN with fewer than two samples).
        Over a second or two a wandering GPS estimate adds its own rate to it (PX4 SITL: +-0.3 m/s);
        the reported velocity (Doppler) is the steadier figure."""
        if self.span_s <= 0.0:
            return Vec3(math.nan, math.nan, math.nan)
        ts = [s.time_s for s in self.samples]
        t_mean = sum(ts) / len(ts)
        var = sum((t - t_mean) ** 2 for t in ts)
        slopes = []
        for i in range(3):
            xs = [s.position[i] for s in self.samples]
            x_mean = sum(xs) / len(xs)
            slopes.append(sum((t - t_mean) * (x - x_mean) for t, x in zip(ts, xs)) / var)
        return Vec3(*slopes)

    def fitted_speed_along(self, unit: Vec3) -> float:
        """The least-squares rate of progress along ``unit`` (a unit vector)."""
        v = self.fitted_velocity()
        return v.x * unit.x + v.y * unit.y + v.z * unit.z


def describe(p: Vec3) -> str:
    return f"({p.x:.2f}, {p.y:.2f}, {p.z:.2f})"


async def watch(vehicle, duration_s: float, poll_s: float = POLL_S) -> Window:
    """The distinct samples of the next ``duration_s``."""
    w = Window()
    end_s = clock.now() + duration_s
    while True:
        w.add(vehicle.state)
        left_s = end_s - clock.now()
        if left_s <= 0:
            return w
        await clock.sleep(min(poll_s, left_s))


class NotSettled(Exception):
    """The vehicle did not settle in time; ``window`` holds its last ``window_s`` of samples."""

    def __init__(self, window: Window, waited_s: float, speed_m_s: float, window_s: float):
        self.window, self.waited_s = window, waited_s
        q_m_s = window.speed_quantile_m_s()
        super().__init__(
            f"not settled: timed out after {waited_s:.1f} s, still at {q_m_s:.2f} m/s "
            f"({SETTLED_QUANTILE:.0%} of the speeds over the last {window_s:g} s up to it; settled is below "
            f"{speed_m_s:g} m/s), at {describe(window.median_position())}")


async def settle(vehicle, speed_m_s: float, window_s: float, timeout_s: float,
                 until: Callable[[Window], bool] | None = None, poll_s: float = POLL_S) -> tuple[Window, float]:
    """Wait until the vehicle has been still for ``window_s`` (``SETTLED_QUANTILE`` of its speeds
    below ``speed_m_s``) and ``until(window)`` holds; returns that window and how long it took.
    ``NotSettled`` (with the figures) after ``timeout_s``."""
    t0_s = clock.now()
    w = Window()
    while True:
        now_s = clock.now()
        w.add(vehicle.state)
        w.drop_before(now_s - window_s)
        waited_s = now_s - t0_s
        if (waited_s >= window_s and len(w) >= 2 and w.speed_quantile_m_s() <= speed_m_s
                and (until is None or until(w))):
            return w, waited_s
        if waited_s >= timeout_s:
            raise NotSettled(w, waited_s, speed_m_s, window_s)
        await clock.sleep(poll_s)
