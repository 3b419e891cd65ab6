"""Emulator profiles: ``ideal`` (exact analytic flight, for fast tests) and ``realistic`` (calibrated on PX4 SITL).

Every number of ``realistic()`` is calibrated on measurements of a real PX4 SITL
(PX4 main, SIH quadcopter, MAVSDK 4.1); the comment beside it names the measurement.
docs/px4-emulator.md lists them with the figures the emulator reaches.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hail.model.estimate import EstimateSpec, Lead, Wander
from hail.model.response import CascadeGains


@dataclass(frozen=True)
class Profile:
    name: str
    control_hz: float = 20.0  # the vehicle's control step (tick) rate
    position_hz: float = 20.0  # GLOBAL_POSITION_INT / LOCAL_POSITION_NED / ATTITUDE, unless --rate-hz
    # None: the vehicle flies its plans exactly and reports its true state
    estimate: EstimateSpec | None = None
    dynamics: CascadeGains | None = None
    arming_delay_s: tuple[float, float] = (0.0, 0.0)  # arming refused for U(lo, hi) s after boot
    home_offset_m: tuple[float, float] = (0.0, 0.0)  # EKF origin altitude above --origin: U(lo, hi) per boot
    px4_failsafe_fallbacks: bool = False  # offboard loss follows PX4's mode-fallback chain (else the simple map)
    px4_takeoff_words: bool = False  # "Using default takeoff altitude: X m", as PX4's navigator says it
    params: dict = field(default_factory=dict)  # parameter defaults this profile changes

    @property
    def realistic(self) -> bool:
        return self.dynamics is not None


def ideal() -> Profile:
    """The vehicle as it always was: exact position, instant arming, analytic motion."""
    return Profile("ideal")


def realistic() -> Profile:
    return Profile(
        "realistic",
        # PX4 runs its position controller at 50 Hz or more; SITL streams positions at 50 Hz on the API link.
        control_hz=50.0,
        position_hz=50.0,
        estimate=EstimateSpec(
            # horizontal: SITL estimate-minus-truth p95 about 0.5 m (per axis sigma 0.2 m: Rayleigh p95 =
            # 2.45 sigma), wandering slowly (20 s; its rate on 5 s), plus 3 cm of noise per sample
            horizontal=Wander(sigma_m=0.21, tau_s=15.0, rate_tau_s=4.0, noise_m=0.03),
            # vertical: SITL error p95 0.2 to 0.35 m, and the altitude (AMSL) wandering about 0.7 m peak to
            # peak, slowly, over a flight of a few minutes: sigma 0.13 m on a 30 s time scale
            vertical=Wander(sigma_m=0.14, tau_s=20.0, rate_tau_s=5.0, noise_m=0.03),
            # velocity-only offboard setpoints are tracked within a few percent (SITL: true speed p95 well
            # within 1.1x of the command): the velocity estimate is close to the truth
            velocity_noise_m_s=0.02,
            # in motion the estimate runs ahead along the track (15 % of the distance flown) until a correction
            # (at 0.35 to 0.6 m) pulls it back in 0.3 s: position+velocity setpoints moving at 0.5 m/s make the
            # true speed exceed 0.5 m/s about 30 % of the time, p95 0.75 m/s, peaks near 0.9 m/s (SITL: 25 to
            # 38 %, p95 about 0.75, peaks about 1.0: the position controller chases the setpoint)
            lead=Lead(fraction=0.15, correct_at_m=(0.35, 0.6), correction_tau_s=0.3),
        ),
        dynamics=CascadeGains(
            pos_xy_1_s=0.95,  # MPC_XY_P default
            pos_z_1_s=1.0,  # MPC_Z_P default
            vel_xy_1_s=1.8,  # MPC_XY_VEL_P_ACC default
            vel_z_1_s=4.0,  # MPC_Z_VEL_P_ACC default
            accel_xy_m_s2=3.0,  # MPC_ACC_HOR default (replaced by the MPC_ACC_HOR parameter at run time)
            accel_up_m_s2=4.0,  # MPC_ACC_UP_MAX default
            accel_down_m_s2=3.0,  # MPC_ACC_DOWN_MAX default
            # the airframe's answer to an acceleration command: with the loops above, a stop from 2 m/s
            # brakes about 1 m past the point where the stop was commanded, then drifts back (SITL: about 1 m)
            lag_s=0.2,
        ),
        # SITL refuses to arm for the first several seconds after boot ("Preflight Fail: heading estimate
        # not stable"): 5 to 10 s, different at every boot.
        arming_delay_s=(5.0, 10.0),
        # SITL's home and EKF origin were 1.0 to 1.6 m above the configured origin altitude, different at
        # every boot.
        home_offset_m=(1.0, 1.6),
        # without RC, SITL went to Return on offboard loss (COM_OBL_RC_ACT=0: Position, which needs manual
        # control, falls back through Altitude and Stabilized to Return), then landed.
        px4_failsafe_fallbacks=True,
        px4_takeoff_words=True,
    )


PROFILES = {"ideal": ideal, "realistic": realistic}


def by_name(name: str) -> Profile:
    return PROFILES[name]()
