"""Mock drivers flown like a GPS vehicle (PX4 SITL): a noisy, correlated position estimate,
overshoot, braking, a slow takeoff, arming refused for a while after boot."""

from __future__ import annotations

import random
from dataclasses import replace

from hail import Vec3, clock
from hail.driver import VehicleSpec
from hail.model import Refused
from hail.model.estimate import EstimateError, EstimateSpec, Wander
from hail.testing import MockDriver


# PX4 SITL's estimate error as the emulator's realistic profile models it (hail.model.estimate): a
# horizontal bias wandering on a 2 s time scale (p95 about 0.5 m), a slow vertical one (p95 0.2-0.35 m).
SITL_ESTIMATE = EstimateSpec(horizontal=Wander(sigma_m=0.2, tau_s=2.0, rate_tau_s=0.5, noise_m=0.03),
                             vertical=Wander(sigma_m=0.13, tau_s=30.0, rate_tau_s=5.0, noise_m=0.03),
                             velocity_noise_m_s=0.02)
# In the air a position controller chasing the wandering estimate makes the true velocity wander too
# (SITL hovering: median speed about 0.14 m/s, p95 about 0.25 m/s).
CHASE_NOISE_M_S = 0.1


class NoisyGps(MockDriver):
    """The mock at 20 Hz reporting ``SITL_ESTIMATE``'s position error and a velocity that wanders by
    ``CHASE_NOISE_M_S`` in the air. ``seed`` picks the draws."""

    seed = 0

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._rng = random.Random(self.seed)
        self._error = EstimateError(SITL_ESTIMATE, self._rng)
        self._error_time_s: float | None = None

    @classmethod
    def create(cls, vehicle_id="gps", start=(0.0, 0.0, 0.0), seed: int = 0, **options):
        options.setdefault("telemetry_period_s", 0.05)
        return type(cls.__name__, (cls,), {"seed": seed})(VehicleSpec(vehicle_id, "mock", start=Vec3(*start),
                                                                       options=options))

    def _snapshot(self):
        tel = super()._snapshot()
        if self._error_time_s is not None and tel.time_s > self._error_time_s:
            self._error.step(tel.time_s - self._error_time_s)
        self._error_time_s = tel.time_s
        chase = Vec3(*(self._rng.gauss(0.0, CHASE_NOISE_M_S) for _ in range(3))) if tel.in_air else Vec3()
        return replace(tel, position=tel.position + self._error.position_error,
                       velocity=tel.velocity + self._error.velocity_error + chase)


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
