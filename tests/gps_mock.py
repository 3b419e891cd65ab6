"""Mock drivers flown like a GPS vehicle (PX4 SITL): a noisy, correlated position estimate,
overshoot, braking, a slow takeoff, arming refused for a while after boot."""

from __future__ import annotations

import math
import random
from dataclasses import replace

from hail import Vec3, clock
from hail.driver import VehicleSpec
from hail.model import Refused
from hail.testing import MockDriver


class GaussMarkov:
    """Seeded estimate noise per axis: a correlated part (first-order Gauss-Markov, ``tau_s``) plus a white part."""

    def __init__(self, seed: int, correlated_m: Vec3, white_m: Vec3, tau_s: float):
        self.rng = random.Random(seed)
        self.correlated_m, self.white_m, self.tau_s = correlated_m, white_m, tau_s
        self.state = [self.rng.gauss(0.0, s) for s in correlated_m]
        self.time_s: float | None = None
        self.last = Vec3()

    def at(self, t_s: float) -> Vec3:
        if t_s == self.time_s:
            return self.last
        if self.time_s is not None:
            rho = math.exp(-(t_s - self.time_s) / self.tau_s)
            self.state = [rho * x + math.sqrt(1 - rho * rho) * self.rng.gauss(0.0, s)
                          for x, s in zip(self.state, self.correlated_m)]
        self.time_s = t_s
        self.last = Vec3(*(x + self.rng.gauss(0.0, w) for x, w in zip(self.state, self.white_m)))
        return self.last


class NoisyGps(MockDriver):
    """The mock at 20 Hz with a GPS-like position estimate: per axis 0.15 m correlated (tau 3 s) plus
    0.12 m white horizontally (p95 about 0.5 m), 0.12 m plus 0.1 m vertically (p95 about 0.3 m), and
    0.05 m/s of velocity noise. ``seed`` picks the noise."""

    seed = 0

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._position_noise = GaussMarkov(self.seed, Vec3(0.15, 0.15, 0.12), Vec3(0.12, 0.12, 0.1), 3.0)
        self._velocity_noise = GaussMarkov(self.seed + 1, Vec3(), Vec3(0.05, 0.05, 0.05), 1.0)

    @classmethod
    def create(cls, vehicle_id="gps", start=(0.0, 0.0, 0.0), seed: int = 0, **options):
        options.setdefault("telemetry_period_s", 0.05)
        return type(cls.__name__, (cls,), {"seed": seed})(VehicleSpec(vehicle_id, "mock", start=Vec3(*start),
                                                                       options=options))

    def _snapshot(self):
        tel = super()._snapshot()
        return replace(tel, position=tel.position + self._position_noise.at(tel.time_s),
                       velocity=tel.velocity + self._velocity_noise.at(tel.time_s))


class Px4Like(NoisyGps):
    """``NoisyGps`` flown like PX4: arming refused for ARM_REFUSED_S after connecting, a slow takeoff,
    a goto that overshoots its target by OVERSHOOT_M and comes back, and a hold that brakes past the
    point where it was commanded and drifts back to it."""

    ARM_REFUSED_S, OVERSHOOT_M, BRAKE_M_S2, RETURN_M_S = 5.0, 1.0, 1.5, 0.4

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._connected_s: float | None = None
        self._back_to: Vec3 | None = None

    @classmethod
    def create(cls, vehicle_id="px4", start=(0.0, 0.0, 0.0), seed: int = 0, **options):
        options.setdefault("climb_rate_m_s", 0.4)  # 5 s to 2 m
        return super().create(vehicle_id, start, seed, **options)

    async def connect(self, timeout_s: float = 10.0):
        await super().connect(timeout_s)
        self._connected_s = clock.now()

    def _arm(self):
        if self._connected_s is None or clock.now() < self._connected_s + self.ARM_REFUSED_S:
            raise Refused("Preflight Fail: heading estimate not stable")
        super()._arm()

    def _goto(self, target, speed_m_s):
        here = self._flight.position_at(clock.now())
        d = target - here
        if d.norm() < 1e-6:
            return super()._goto(target, speed_m_s)
        self._flight.goto(clock.now(), target + d.scale(self.OVERSHOOT_M / d.norm()), speed_m_s)
        self._back_to = target
        self._new_plan("GOTO", target, then_mode="RETURN")

    def _hold(self):
        f, t = self._flight, clock.now()
        position, velocity = f.state_at(t)
        if not f.in_air or velocity.norm() < 0.05:
            return super()._hold()
        f.hold(t, max_accel_m_s2=self.BRAKE_M_S2)
        self._back_to = position
        self._new_plan("HOLD", then_mode="RETURN")

    def _arrived(self, mode):
        if mode != "RETURN":
            return super()._arrived(mode)
        self._motion_end = None
        self._flight.goto(clock.now(), self._back_to, self.RETURN_M_S)
        self._new_plan(self._mode, self._target, then_mode="HOLD")
