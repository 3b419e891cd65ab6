"""The error of an autopilot's position estimate: a slowly wandering bias plus small white noise.

A GNSS-aided estimator reports ``truth + error``. The error is modelled per axis as a
second-order Gauss-Markov bias (a wandering rate, integrated with a leak: the bias moves
smoothly and stays bounded) plus white noise on every sample. In motion, a *lead* is
added: between corrections the estimate runs ahead of the truth along the track (by a
fraction of the speed), and corrections, at random instants, pull it back within a
fraction of a second. A controller on the estimate therefore lags its setpoint for
seconds and catches up in bursts: the true speed is skewed, mostly a little below the
commanded one with short excursions well above. The velocity estimate carries its own
small white noise (GNSS Doppler velocity is much better than its position). Seeded
through the ``random.Random`` it is given, so a run is reproducible and each vehicle
can have its own stream.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from hail.types import Vec3


@dataclass(frozen=True)
class Wander:
    """One axis' bias (stationary standard deviation ``sigma_m``) and noise."""

    sigma_m: float  # standard deviation of the bias, once settled
    tau_s: float  # leak of the bias: how long it stays on one side
    rate_tau_s: float  # correlation time of the bias' rate: how smoothly it moves
    noise_m: float = 0.0  # white noise on each sample

    @property
    def rate_sigma_m_s(self) -> float:
        """The standard deviation of the rate that gives the bias ``sigma_m`` (first order into first order:
        var(bias) = var(rate) * tau^2 * rate_tau / (tau + rate_tau))."""
        return self.sigma_m / math.sqrt(self.tau_s ** 2 * self.rate_tau_s / (self.tau_s + self.rate_tau_s))


@dataclass(frozen=True)
class Lead:
    """The horizontal estimate running ahead along the track between corrections."""

    fraction: float  # the lead grows at this fraction of the horizontal speed (m per m flown)
    correct_at_m: tuple[float, float]  # a correction comes when the lead reaches U(lo, hi) metres
    correction_tau_s: float  # a correction pulls the lead back with this time constant
    done_within_m: float = 0.02  # a correction ends when the lead is this small


@dataclass(frozen=True)
class EstimateSpec:
    horizontal: Wander  # each of east and north
    vertical: Wander
    velocity_noise_m_s: float = 0.0  # white noise on each velocity component
    lead: Lead | None = None


class _Axis:
    __slots__ = ("w", "bias", "rate", "rate_sigma")

    def __init__(self, w: Wander, rng: random.Random):
        self.w = w
        self.rate_sigma = w.rate_sigma_m_s if w.sigma_m > 0 else 0.0
        self.bias = rng.gauss(0.0, w.sigma_m) if w.sigma_m > 0 else 0.0  # settled from the start
        self.rate = rng.gauss(0.0, self.rate_sigma) if self.rate_sigma > 0 else 0.0

    def step(self, dt: float, rng: random.Random) -> None:
        if self.rate_sigma <= 0 or dt <= 0:
            return
        w = self.w
        e = math.exp(-dt / w.rate_tau_s)
        self.rate = self.rate * e + self.rate_sigma * math.sqrt(1.0 - e * e) * rng.gauss(0.0, 1.0)
        self.bias = self.bias * math.exp(-dt / w.tau_s) + self.rate * dt


class EstimateError:
    """``step(dt)`` moves the biases; ``position_error`` / ``velocity_error`` draw this sample's error."""

    def __init__(self, spec: EstimateSpec, rng: random.Random):
        self.spec = spec
        self.rng = rng
        self._axes = (_Axis(spec.horizontal, rng), _Axis(spec.horizontal, rng), _Axis(spec.vertical, rng))
        self._noise = (spec.horizontal.noise_m, spec.horizontal.noise_m, spec.vertical.noise_m)
        self.lead_e = self.lead_n = 0.0
        self.correcting = False
        self._correct_at_m = self._next_correction()
        self.position_error = self._draw_position()
        self.velocity_error = self._draw_velocity()

    @property
    def bias(self) -> Vec3:
        return Vec3(*(a.bias for a in self._axes))

    def step(self, dt_s: float, velocity: Vec3 | None = None) -> None:
        """Advance ``dt_s`` with the vehicle moving at ``velocity`` (ENU m/s; for the lead)."""
        for axis in self._axes:
            axis.step(dt_s, self.rng)
        lead = self.spec.lead
        if lead is not None and dt_s > 0:
            if self.correcting:
                k = math.exp(-dt_s / lead.correction_tau_s)
                self.lead_e, self.lead_n = self.lead_e * k, self.lead_n * k
                self.correcting = math.hypot(self.lead_e, self.lead_n) > lead.done_within_m
            else:
                if velocity is not None:
                    self.lead_e += lead.fraction * velocity.x * dt_s
                    self.lead_n += lead.fraction * velocity.y * dt_s
                if math.hypot(self.lead_e, self.lead_n) >= self._correct_at_m:
                    self.correcting, self._correct_at_m = True, self._next_correction()
        self.position_error = self._draw_position()
        self.velocity_error = self._draw_velocity()

    def _next_correction(self) -> float:
        lead = self.spec.lead
        return self.rng.uniform(*lead.correct_at_m) if lead is not None else math.inf

    def _draw_position(self) -> Vec3:
        g = self.rng.gauss
        ex, ey, ez = (a.bias + (g(0.0, n) if n > 0 else 0.0) for a, n in zip(self._axes, self._noise))
        return Vec3(ex + self.lead_e, ey + self.lead_n, ez)

    def _draw_velocity(self) -> Vec3:
        s = self.spec.velocity_noise_m_s
        if s <= 0:
            return Vec3()
        g = self.rng.gauss
        return Vec3(g(0.0, s), g(0.0, s), g(0.0, s))
