"""The error of an autopilot's position estimate: a slowly wandering bias plus small white noise.

A GNSS-aided estimator reports ``truth + error``. The error is modelled per axis as a
second-order Gauss-Markov bias (a wandering rate, integrated with a leak: the bias moves
smoothly and stays bounded) plus white noise on every sample. The velocity estimate
carries its own small white noise (GNSS Doppler velocity is much better than its
position). Seeded through the ``random.Random`` it is given, so a run is reproducible
and each vehicle can have its own stream.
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
class EstimateSpec:
    horizontal: Wander  # each of east and north
    vertical: Wander
    velocity_noise_m_s: float = 0.0  # white noise on each velocity component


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
        self.position_error = self._draw_position()
        self.velocity_error = self._draw_velocity()

    @property
    def bias(self) -> Vec3:
        return Vec3(*(a.bias for a in self._axes))

    def step(self, dt_s: float) -> None:
        for axis in self._axes:
            axis.step(dt_s, self.rng)
        self.position_error = self._draw_position()
        self.velocity_error = self._draw_velocity()

    def _draw_position(self) -> Vec3:
        g = self.rng.gauss
        return Vec3(*(a.bias + (g(0.0, n) if n > 0 else 0.0) for a, n in zip(self._axes, self._noise)))

    def _draw_velocity(self) -> Vec3:
        s = self.spec.velocity_noise_m_s
        if s <= 0:
            return Vec3()
        g = self.rng.gauss
        return Vec3(g(0.0, s), g(0.0, s), g(0.0, s))
