"""The emulated PX4 multicopter: arming, modes and their requirements, failsafes, and motion.

The vehicle is the shared virtual-vehicle model (``hail.model``): a ``Flight`` holds
armed, in-air, the ground and the analytic ``Motion``, so the emulator agrees with the
simulator and the mock on arming and ground contact. Every manoeuvre replaces the
Motion and the state between commands is evaluated from it. A control step
(``tick``, 20 Hz; 50 Hz in the realistic profile) does what PX4's own loops do: it notices ground contact and a finished
manoeuvre (takeoff reached), follows offboard and stick setpoints, runs the failsafes
(offboard loss, manual control loss) and the auto-disarm timers.

Coordinates are local ENU metres about the vehicle's EKF origin (where it booted,
on the ground: z = 0); ``frame`` converts to WGS84. Altitudes given to commands are
AMSL; the origin's altitude is taken as AMSL (no geoid model). Headings are NED
radians (0 = north, clockwise), as MAVLink carries them.

Every command returns a MAV_RESULT and, when PX4 would say something, the text of
a STATUSTEXT goes out through ``text(severity, message)``.

The ``profile`` (``profile.py``) chooses how real the vehicle is. ``ideal``: the plans are
flown exactly and telemetry reports the truth. ``realistic``: the plans are the reference
of a PX4-like cascade (``hail.model.response``) that flies a second-order point mass (the
truth, ``true_state``) on the position *estimate* (``hail.model.estimate``: truth plus a
wandering bias and noise), which is what ``state`` and telemetry report; the EKF origin
sits a seeded 1.0 to 1.6 m above the configured origin, arming is refused for the first
seconds after boot, and offboard loss follows PX4's mode fallbacks. ``gusts`` push the
true vehicle in both profiles.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Callable, Sequence

from hail.frames import Frame
from hail.model import Flight, Refused
from hail.model import kinematics as kin
from hail.model.estimate import EstimateError
from hail.model.response import PointMass, ramped_climb
from hail.types import Geodetic, Vec3

from .modes import Mode
from .params import ParamTable
from .profile import Profile, ideal
from .setpoints import Setpoint

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_LANDED_STATE
ON_GROUND, IN_AIR, TAKEOFF, LANDING = 1, 2, 3, 4
# MAV_SEVERITY
CRITICAL, ERROR, WARNING, NOTICE, INFO = 2, 3, 4, 5, 6

CONTROL_HZ = 20.0
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: skip the checks
OFFBOARD_MIN_RATE_HZ = 2.0  # PX4 wants setpoints at more than 2 Hz before it enters offboard
_STILL = Vec3()
_FREE = (math.nan, math.nan, math.nan)
HEADING_NOT_STABLE = "Preflight Fail: heading estimate not stable"


@dataclass(frozen=True)
class Gust:
    """From ``at_s`` (clock time) for ``duration_s``, the air moves at ``velocity`` (ENU m/s) and pushes the vehicle."""

    at_s: float
    velocity: Vec3
    duration_s: float

    def active(self, t_s: float) -> bool:
        return self.at_s <= t_s < self.at_s + self.duration_s


@dataclass(frozen=True)
class Snapshot:
    """The vehicle at one instant, as telemetry reports it."""

    time_s: float
    position: Vec3  # local ENU (m) about the EKF origin
    velocity: Vec3  # local ENU (m/s)
    to_geodetic: Callable[[Vec3], Geodetic]
    yaw_ned_rad: float
    armed: bool
    in_air: bool
    landed_state: int
    mode: Mode
    has_fix: bool
    home: Vec3 | None
    battery: float  # 0..1

    @cached_property
    def geodetic(self) -> Geodetic:
        """WGS84, altitude AMSL (computed when first asked: not every message needs it)."""
        return self.to_geodetic(self.position)


class Vehicle:
    def __init__(self, origin: Geodetic, params: ParamTable, clock: Callable[[], float],
                 text: Callable[[int, str], None] = lambda severity, message: None,
                 fix_delay_s: float = 3.0, battery_drain_per_s: float = 1.0 / 1500,
                 on_home: Callable[[], None] = lambda: None, profile: Profile | None = None, seed: int = 0,
                 gusts: Sequence[Gust] = ()):
        self.profile = profile = profile if profile is not None else ideal()
        rng = random.Random(seed)  # this vehicle's own stream: boot draws, then the estimate's
        origin = Geodetic(*origin)
        self.true_frame = Frame(origin)  # the configured origin: where the truth is measured
        lo, hi = profile.home_offset_m
        offset_m = rng.uniform(lo, hi) if hi > 0 else 0.0
        # the EKF origin (and so home, and every AMSL altitude reported or commanded) sits above the truth
        self.frame = Frame(Geodetic(origin.lat_deg, origin.lon_deg, origin.alt_m + offset_m)) if offset_m \
            else self.true_frame
        lo, hi = profile.arming_delay_s
        self.arming_ready_s = rng.uniform(lo, hi) if hi > 0 else 0.0
        self.control_hz = profile.control_hz
        self.gusts = tuple(gusts)
        self._gust_shift = _STILL  # ideal profile: how far the current gust has pushed the plan
        self.estimator = EstimateError(profile.estimate, random.Random(rng.getrandbits(64))) \
            if profile.estimate is not None else None
        self.body = PointMass() if profile.dynamics is not None else None
        self._est: tuple[Vec3, Vec3] | None = None  # realistic: the estimate at the last tick
        self.params = params
        self.clock = clock
        self.text = text
        self.on_home = on_home
        self.fix_delay_s = fix_delay_s
        self.battery_drain_per_s = battery_drain_per_s
        now = clock()
        self.flight = Flight(Vec3(), now)  # on the ground at the EKF origin, disarmed
        self.phase: str | None = None  # takeoff, land, goto, hold, rtl_climb, rtl_return, offboard, manual
        self._on_end: Callable[[float], None] | None = None
        self._goto: tuple[Vec3, float] | None = None  # current goto target and ground speed, for speed changes
        self._velocity: Vec3 | None = None  # the velocity the current plan flies (offboard, sticks)
        self.mode = Mode.AUTO_LOITER
        self.has_fix = False
        self.home: Vec3 | None = None
        self.home_geodetic: Geodetic | None = None
        self.yaw = 0.0
        self.battery = 1.0
        self.cruise_speed: float | None = None  # DO_CHANGE_SPEED; None: MPC_XY_CRUISE
        self.setpoint: Setpoint | None = None
        self.manual: tuple[float, float, float, float, float] | None = None  # time, x, y, z, r (-1..1, z 0..1)
        self._armed_at = self._disarm_at = None
        self._took_off = False  # since arming
        self._takeoff_z: float | None = None
        self._last_tick = now
        self._cached: Snapshot | None = None
        self._geo: tuple[Vec3, Geodetic] | None = None
        self._gains_key: tuple | None = None
        self._gains = profile.dynamics
        if self.body is not None:
            self._update_estimate()

    # -- state -------------------------------------------------------------
    @property
    def armed(self) -> bool:
        return self.flight.armed

    @property
    def in_air(self) -> bool:
        return self.flight.in_air

    @property
    def ground_z(self) -> float:
        return self.flight.ground_z

    @property
    def motion(self) -> kin.Motion:
        return self.flight.motion

    def _p(self, name: str) -> float:
        return float(self.params.get(name))

    @property
    def max_accel(self) -> float | None:
        a = self._p("MPC_ACC_HOR")
        return a if a > 0 else None

    def state(self, t: float | None = None) -> tuple[Vec3, Vec3]:
        """(position, velocity) now or at ``t`` as the vehicle knows it (what telemetry reports).

        Ideal: the plan, exactly (never below the ground: the flight stops plans there).
        Realistic: the estimate at the last control step.
        """
        if self._est is not None:
            return self._est
        return self.flight.state_at(self.clock() if t is None else t)

    def true_state(self, t: float | None = None) -> tuple[Vec3, Vec3]:
        """(position, velocity) of the true vehicle, local ENU about its boot point (z = 0 on the ground)."""
        if self.body is not None:
            return self.body.position, self.body.velocity
        return self.flight.state_at(self.clock() if t is None else t)

    def tilt(self) -> tuple[float, float]:
        """(roll, pitch) in radians: a multicopter tilts to accelerate (realistic profile; level otherwise)."""
        if self.body is None:
            return 0.0, 0.0
        b = self.body
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        forward, right = c * b.ay + s * b.ax, -s * b.ay + c * b.ax  # NED heading: north (y) is 0
        g = 9.81
        return math.atan2(right, g), -math.atan2(forward, g)

    def wind(self, t: float) -> Vec3:
        """The sum of the gusts blowing at ``t``."""
        w = _STILL
        for g in self.gusts:
            if g.active(t):
                w = w + g.velocity
        return w

    def arming_blocked(self) -> bool:
        """The estimator is still settling after boot (realistic profile): PX4 refuses to arm."""
        return self.clock() < self.arming_ready_s

    @property
    def landed_state(self) -> int:
        if not self.in_air:
            return ON_GROUND
        if self.phase == "takeoff":
            return TAKEOFF
        if self.phase in ("land", "land_brake"):
            return LANDING
        return IN_AIR

    def snapshot(self) -> Snapshot:
        t = self.clock()
        if self._cached is not None and self._cached.time_s == t:
            return self._cached
        p, v = self.state(t)
        snap = Snapshot(t, p, v, self.geodetic, self.yaw, self.armed, self.in_air,
                        self.landed_state, self.mode, self.has_fix, self.home, self.battery)
        self._cached = snap
        return snap

    def _changed(self) -> None:
        self._cached = None

    def geodetic(self, p: Vec3) -> Geodetic:
        """``frame.to_geodetic(p)``, remembered for the last point (a vehicle standing still asks often)."""
        if self._geo is None or self._geo[0] != p:
            self._geo = (p, self.frame.to_geodetic(p))
        return self._geo[1]

    # -- motion plumbing ---------------------------------------------------
    def _adopt(self, motion: kin.Motion, phase: str | None, on_end: Callable[[float], None] | None = None,
               velocity: Vec3 | None = None) -> None:
        self.flight.fly(motion)  # in the air it stops at the ground: tick() sees flight.touchdown_s
        self.phase, self._on_end, self._velocity = phase, on_end, velocity
        if phase != "goto":
            self._goto = None
        self._changed()

    def _still_here(self, phase: str | None = None) -> None:
        """At the end of a manoeuvre: stay where the plan ended (in the ideal profile, where the vehicle is)."""
        t = self.clock()
        p, _ = self.flight.state_at(t)
        self._adopt(kin.plan_hold(t, p, _STILL), phase)

    def _brake(self, phase: str = "hold", on_end=None) -> None:
        t = self.clock()
        p, v = self.state(t)
        if self.body is not None:  # PX4 holds where it was when told: the cascade brakes past it and comes back
            self._adopt(kin.plan_hold(t, p, _STILL), phase, on_end)
            return
        self._adopt(kin.plan_hold(t, p, v, self.max_accel), phase, on_end)

    def _vertical(self, target_z: float, rate_m_s: float, phase: str, on_end) -> None:
        t = self.clock()
        p, _ = self.state(t)
        if self.body is not None and phase == "takeoff":  # PX4 ramps the climb, and slows near the target
            start = t if self._armed_at is None else max(t, self._armed_at + self._p("COM_SPOOLUP_TIME"))
            motion = ramped_climb(start, p, target_z, rate_m_s, self._p("MPC_TKO_RAMP_T"), self._p("MPC_Z_P"))
            self._adopt(motion, phase, on_end)
            return
        self._adopt(kin.plan_vertical(t, p, target_z, rate_m_s), phase, on_end)

    def _line_speed(self, p0: Vec3, target: Vec3, ground_speed: float) -> float:
        """Speed along the straight line so the horizontal part is ``ground_speed``, within the climb limits."""
        d = target - p0
        dist = d.norm()
        if dist == 0:
            return max(ground_speed, 0.1)
        h, vz = d.norm_xy() / dist, abs(d.z) / dist
        limit_z = self._p("MPC_Z_VEL_MAX_UP") if d.z > 0 else self._p("MPC_Z_VEL_MAX_DN")
        speeds = [ground_speed / h] if h > 1e-9 else []
        if vz > 1e-9:
            speeds.append(limit_z / vz)
        return max(min(speeds), 0.05)

    def _fly_to(self, target: Vec3, ground_speed: float, phase: str, on_end=None) -> None:
        t = self.clock()
        p, v = self.state(t)
        target = Vec3(target.x, target.y, max(target.z, self.ground_z))
        speed = self._line_speed(p, target, ground_speed)
        self._adopt(kin.plan_goto(t, p, v, target, speed, self.max_accel), phase, on_end)
        if phase == "goto":
            self._goto = (target, ground_speed)

    def _face(self, p: Vec3, target: Vec3) -> None:
        d = target - p
        if d.norm_xy() > 1.0:
            self.yaw = math.atan2(d.x, d.y)  # NED heading: atan2(east, north)

    def cruise(self) -> float:
        speed = self.cruise_speed if self.cruise_speed is not None else self._p("MPC_XY_CRUISE")
        return min(speed, self._p("MPC_XY_VEL_MAX"))

    # -- requirements ------------------------------------------------------
    def offboard_fresh(self, max_age_s: float) -> bool:
        sp = self.setpoint
        return sp is not None and self.clock() - sp.time_s <= max_age_s

    def offboard_streaming(self) -> bool:
        """Setpoints arriving at more than 2 Hz (the newest younger than half a second) and within COM_OF_LOSS_T."""
        return self.offboard_fresh(min(1.0 / OFFBOARD_MIN_RATE_HZ, self._p("COM_OF_LOSS_T")))

    def manual_fresh(self) -> bool:
        if int(self.params.get("COM_RC_IN_MODE")) == 4:  # stick input disabled
            return False
        return self.manual is not None and self.clock() - self.manual[0] <= self._p("COM_RC_LOSS_T")

    def cannot_run(self, mode: Mode) -> str | None:
        """Why PX4 would refuse ``mode`` now, or None."""
        if mode is Mode.AUTO_LAND:
            return None
        if mode is Mode.AUTO_MISSION:
            return "no valid mission"
        if mode in (Mode.AUTO_FOLLOW_TARGET, Mode.AUTO_PRECLAND):
            return "mode not available on this vehicle"
        if mode is Mode.OFFBOARD:
            if not self.offboard_streaming():
                return "no offboard signal"
        elif mode.is_manual:
            if not self.manual_fresh():
                return "no manual control input"
            if mode is not Mode.POSCTL:
                return None
        if not self.has_fix:
            return "no valid global position estimate"
        if mode in (Mode.AUTO_TAKEOFF, Mode.AUTO_RTL) and self.home is None:
            return "no home position"
        return None

    # -- arming ------------------------------------------------------------
    def arm(self, force: bool = False) -> int:
        if self.armed:
            return ACCEPTED  # PX4 acknowledges arming an armed vehicle, in the air too, and changes nothing
        if not force:
            if self.arming_blocked():
                self.text(CRITICAL, HEADING_NOT_STABLE)
                return TEMPORARILY_REJECTED  # PX4's commander: arming TRANSITION_DENIED
            reason = None
            if not self.has_fix:
                reason = "no valid global position (waiting for GPS fix)"
            elif self.battery < 0.1:
                reason = "battery too low"
            elif (why := self.cannot_run(self.mode)) is not None:
                reason = f"{self.mode.label} not possible: {why}"
            if reason:
                self.text(CRITICAL, f"Arming denied: {reason}")
                return TEMPORARILY_REJECTED
        self.flight.arm()
        self._armed_at, self._took_off, self._disarm_at = self.clock(), False, None
        if self.has_fix and int(self.params.get("COM_HOME_EN")):
            self._set_home(self.state()[0])
        self.text(INFO, "Armed by external command")
        if self.mode is Mode.AUTO_TAKEOFF:
            self._start_takeoff()
        self._changed()
        return ACCEPTED

    def disarm(self, force: bool = False, reason: str = "external command") -> int:
        try:
            if not self.flight.disarm(force):
                return ACCEPTED  # disarmed already
        except Refused as exc:
            self.text(CRITICAL, f"Disarming denied: {exc}")
            return TEMPORARILY_REJECTED
        self._disarm_at, self._takeoff_z = None, None
        if self.in_air:  # forced in the air: it drops
            self._vertical(self.ground_z, 10.0, "fall", self._touched_down)
        if self.mode in (Mode.AUTO_TAKEOFF, Mode.AUTO_LAND, Mode.AUTO_RTL):
            self.mode = Mode.AUTO_LOITER
        self.text(INFO, f"Disarmed by {reason}")
        self._changed()
        return ACCEPTED

    def _set_home(self, p: Vec3) -> None:
        self.home, self.home_geodetic = p, self.geodetic(p)
        self.on_home()

    def set_home(self, position: Vec3 | None) -> int:
        """DO_SET_HOME: here (None) or at ``position`` (local ENU)."""
        if position is None:
            if not self.has_fix:
                return TEMPORARILY_REJECTED
            position = self.state()[0]
        self._set_home(position)
        return ACCEPTED

    # -- modes -------------------------------------------------------------
    def set_mode(self, mode: Mode) -> int:
        if mode is self.mode:
            return ACCEPTED
        why = self.cannot_run(mode)
        if why is not None:
            self.text(CRITICAL, f"Switching to {mode.label} is currently not possible: {why}")
            return TEMPORARILY_REJECTED
        self._enter(mode)
        return ACCEPTED

    def _enter(self, mode: Mode, takeoff_z: float | None = None) -> None:
        self.mode = mode
        self._changed()
        if mode is Mode.AUTO_LOITER:
            if self.in_air:
                self._brake()
        elif mode is Mode.AUTO_TAKEOFF:
            self._takeoff_z = takeoff_z if takeoff_z is not None else self._default_takeoff_z()
            if self.armed:
                self._start_takeoff()
        elif mode is Mode.AUTO_LAND:
            self.text(INFO, "Landing at current position")
            self._start_landing()
        elif mode is Mode.AUTO_RTL:
            self.text(INFO, "Returning to launch")
            self._start_rtl()
        elif mode is Mode.OFFBOARD:
            self.phase, self._on_end = "offboard", None
            self._follow_offboard(force=True)
        elif mode.is_manual:
            self.phase, self._on_end = "manual", None
            self._follow_sticks()

    # -- takeoff, land, return ---------------------------------------------
    def _default_takeoff_z(self) -> float:
        base = self.home.z if self.home is not None else self.ground_z
        return base + self._p("MIS_TAKEOFF_ALT")

    def takeoff(self, altitude_amsl_m: float = math.nan) -> int:
        """NAV_TAKEOFF to ``altitude_amsl_m`` (NaN: MIS_TAKEOFF_ALT above home), never lower than that."""
        why = self.cannot_run(Mode.AUTO_TAKEOFF)
        if why is not None:
            self.text(CRITICAL, f"Takeoff denied: {why}")
            return TEMPORARILY_REJECTED
        z_min = self._default_takeoff_z()
        z = altitude_amsl_m - self.frame.origin.alt_m if math.isfinite(altitude_amsl_m) else z_min
        if self.profile.px4_takeoff_words:
            if z < z_min - 0.1 or not math.isfinite(altitude_amsl_m):
                self.text(INFO, f"Using default takeoff altitude: {self._p('MIS_TAKEOFF_ALT'):.1f} m")
        elif z < z_min - 0.1 and math.isfinite(altitude_amsl_m):
            self.text(WARNING, f"Using minimum takeoff altitude: {self._p('MIS_TAKEOFF_ALT'):.2f} m")
        self._enter(Mode.AUTO_TAKEOFF, takeoff_z=max(z, z_min))
        return ACCEPTED

    def home_amsl_m(self) -> float | None:
        return None if self.home is None else self.frame.origin.alt_m + self.home.z

    def _start_takeoff(self) -> None:
        z = self._takeoff_z if self._takeoff_z is not None else self._default_takeoff_z()
        p, _ = self.state()
        if self.in_air and p.z >= z - 0.05:
            self._enter(Mode.AUTO_LOITER)
            return
        self._lift_off()
        self._vertical(z, self._p("MPC_TKO_SPEED"), "takeoff", self._takeoff_done)

    def _takeoff_done(self, t: float) -> None:
        self._takeoff_z = None
        if self.mode is Mode.AUTO_TAKEOFF and self.body is None:
            self._enter(Mode.AUTO_LOITER)
        elif self.mode is Mode.AUTO_TAKEOFF:  # PX4 holds at the takeoff point, not where the climb has got to
            self.mode = Mode.AUTO_LOITER
            self._still_here("hold")
        else:
            self._still_here()

    def land(self) -> int:
        if self.mode is not Mode.AUTO_LAND:
            self._enter(Mode.AUTO_LAND)
        return ACCEPTED

    def _start_landing(self, at_plan: bool = False) -> None:
        """Land here; with ``at_plan`` (the end of a return) where the plan ended, as PX4 lands at home."""
        if not self.in_air:
            if self.armed and self._disarm_at is None:
                self._touched_down(self.clock())
            return
        if at_plan and self.body is not None:  # the cascade brakes what speed is left on its own
            t = self.clock()
            p, _ = self.flight.state_at(t)
            self._adopt(kin.plan_vertical(t, p, self.ground_z, self._p("MPC_LAND_SPEED")), "land", self._touched_down)
            return
        _, v = self.state()
        if v.norm_xy() > 0.1 and self.max_accel is not None:
            self._brake("land_brake", lambda t: self._descend())
        else:
            self._descend()

    def _descend(self) -> None:
        self._vertical(self.ground_z, self._p("MPC_LAND_SPEED"), "land", self._touched_down)

    def _mode_phase(self) -> str | None:
        """The phase a mode that follows setpoints keeps while it runs."""
        if self.mode is Mode.OFFBOARD:
            return "offboard"
        return "manual" if self.mode.is_manual else None

    def _lift_off(self) -> None:
        if self.flight.lift_off():
            self._took_off = True
            self._disarm_at = None
            self.text(INFO, "Takeoff detected")

    def _touched_down(self, t: float) -> None:
        was_in_air = self.in_air
        self.flight.touch_down(t)
        self._adopt(self.flight.motion, self._mode_phase())
        if was_in_air:
            self.text(INFO, "Landing detected")
        delay = self._p("COM_DISARM_LAND")
        if self.armed and delay > 0:
            self._disarm_at = t + delay

    def rtl(self) -> int:
        return self.set_mode(Mode.AUTO_RTL)

    def _start_rtl(self) -> None:
        if not self.in_air or self.home is None:
            return
        p, _ = self.state()
        z = max(p.z, self.home.z + self._p("RTL_RETURN_ALT"))
        if p.z < z - 0.05:
            self._vertical(z, self._p("MPC_Z_VEL_MAX_UP"), "rtl_climb", lambda t: self._rtl_return(z))
        else:
            self._rtl_return(p.z)

    def _rtl_return(self, z: float) -> None:
        target = Vec3(self.home.x, self.home.y, z)
        self._face(self.state()[0], target)
        self._fly_to(target, self.cruise(), "rtl_return", lambda t: self._start_landing(at_plan=True))

    # -- reposition and speed ----------------------------------------------
    def reposition(self, target: Vec3, ground_speed: float = -1.0, yaw_rad: float = math.nan) -> int:
        """DO_REPOSITION to ``target`` (local ENU; NaN components keep the current one)."""
        why = self.cannot_run(Mode.AUTO_LOITER)
        if why is not None:
            self.text(CRITICAL, f"Reposition denied: {why}")
            return TEMPORARILY_REJECTED
        if self.mode is not Mode.AUTO_LOITER:
            self._enter(Mode.AUTO_LOITER)
        if not self.in_air:
            self.text(WARNING, "Reposition ignored: landed")
            return ACCEPTED
        p, _ = self.state()
        target = Vec3(*(t if math.isfinite(t) else c for t, c in zip(target, p)))
        speed = ground_speed if math.isfinite(ground_speed) and ground_speed > 0 else self.cruise()
        speed = min(speed, self._p("MPC_XY_VEL_MAX"))
        if math.isfinite(yaw_rad):
            self.yaw = yaw_rad
        else:
            self._face(p, target)
        self._fly_to(target, speed, "goto", lambda t: self._still_here())
        return ACCEPTED

    def change_speed(self, speed_type: int, speed: float) -> int:
        """DO_CHANGE_SPEED: speed type 0/1 (air/ground) sets the cruise speed; -1 keeps, -2 restores the default."""
        if not math.isfinite(speed) or (speed <= 0 and speed not in (-1.0, -2.0)):
            return DENIED
        if speed_type not in (0, 1, 2, 3):
            return DENIED
        if speed_type in (2, 3) or speed == -1.0:
            return ACCEPTED  # climb/descent speeds follow MPC_Z_VEL_MAX_*
        self.cruise_speed = None if speed == -2.0 else min(speed, self._p("MPC_XY_VEL_MAX"))
        if self._goto is not None and self.phase == "goto":  # fly the rest of the leg at the new speed
            target, _ = self._goto
            self._fly_to(target, self.cruise(), "goto", self._on_end)
        elif self.phase == "rtl_return" and self.home is not None:
            self._rtl_return(self.state()[0].z)
        return ACCEPTED

    # -- offboard and sticks -----------------------------------------------
    def on_setpoint(self, sp: Setpoint) -> None:
        self.setpoint = sp
        if self.mode is Mode.OFFBOARD:
            self._follow_offboard()

    def on_manual_control(self, x: float, y: float, z: float, r: float) -> None:
        self.manual = (self.clock(), x, y, z, r)

    def _limit(self, v: Vec3) -> Vec3:
        vmax = self._p("MPC_XY_VEL_MAX")
        h = v.norm_xy()
        k = vmax / h if h > vmax else 1.0
        vz = min(v.z, self._p("MPC_Z_VEL_MAX_UP")) if v.z > 0 else max(v.z, -self._p("MPC_Z_VEL_MAX_DN"))
        return Vec3(v.x * k, v.y * k, vz)

    def _command_velocity(self, v_cmd: Vec3) -> None:
        """Ramp to ``v_cmd`` (with the acceleration limit) unless the plan already ends in it."""
        t = self.clock()
        p, v = self.state(t)
        if not self.in_air:
            if v_cmd.z <= 0.05:
                return  # stays on the ground
            self._lift_off()
        phase = self._mode_phase()
        if self.phase == phase and self._velocity is not None and self._velocity.dist(v_cmd) < 1e-9 \
                and self._goto is None:
            return  # already flying it (or ramping to it)
        # realistic: the velocity setpoint goes straight to the velocity loop, which limits the acceleration
        if self.body is not None:
            self._adopt(kin.plan_velocity(t, p, v_cmd, v_cmd), phase, velocity=v_cmd)
        else:
            self._adopt(kin.plan_velocity(t, p, v, v_cmd, self.max_accel), phase, velocity=v_cmd)

    def _follow_offboard(self, force: bool = False) -> None:
        sp = self.setpoint
        if sp is None or not self.armed:
            return
        if math.isfinite(sp.yaw_ned_rad):
            self.yaw = sp.yaw_ned_rad
        t = self.clock()
        p, _ = self.state(t)
        if sp.position_only:
            target = Vec3(*sp.position)
            target = Vec3(target.x, target.y, max(target.z, self.ground_z))
            if self._goto is not None and self._goto[0] == target and not force:
                return
            if not self.in_air:
                if target.z <= self.ground_z + 0.1:
                    return
                self._lift_off()
            speed = self._p("MPC_XY_VEL_MAX")
            self._fly_to(target, speed, "offboard")
            self._goto = (target, speed)
            return
        kp = self._p("MPC_XY_P")
        gains = (kp, kp, self._p("MPC_Z_P") if self.body is not None else kp)
        v = []
        for pos_sp, vel_sp, now, k in zip(sp.position, sp.velocity, p, gains):
            ff = vel_sp if math.isfinite(vel_sp) else 0.0
            v.append(ff + k * (pos_sp - now) if math.isfinite(pos_sp) else ff)
        self._goto = None
        self._command_velocity(self._limit(Vec3(*v)))

    def _follow_sticks(self) -> None:
        if self.manual is None or not self.armed:
            return
        _, x, y, z, r = self.manual
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        vn, ve = c * x - s * y, s * x + c * y  # forward/right about the heading, to north/east
        vmax = self._p("MPC_VEL_MANUAL")
        climb = (z - 0.5) * 2.0
        vz = climb * (self._p("MPC_Z_VEL_MAX_UP") if climb > 0 else self._p("MPC_Z_VEL_MAX_DN"))
        self.yaw = (self.yaw + r * math.radians(150.0) / self.control_hz + math.pi) % (2 * math.pi) - math.pi
        self._command_velocity(self._limit(Vec3(ve * vmax, vn * vmax, vz)))

    # -- the control step ----------------------------------------------------
    def tick(self) -> None:
        t = self.clock()
        dt, self._last_tick = t - self._last_tick, t
        if self.body is not None:
            self._fly_body(t, dt)
        elif self.gusts or self._gust_shift != _STILL:
            self._push_plan(t, dt)
        if not self.has_fix and t >= self.fix_delay_s:
            self.has_fix = True
            self.text(INFO, "GPS fix acquired, global position valid")
            if int(self.params.get("COM_HOME_EN")):
                self._set_home(self.state(t)[0])
        if self.in_air and dt > 0:
            self.battery = max(0.0, self.battery - self.battery_drain_per_s * dt)
        # ground contact (a landing, a fall, a descent in any mode): the flight stopped the plan there
        touchdown_s = self.flight.touchdown_s
        if self.in_air and touchdown_s is not None and t >= touchdown_s:
            self._touched_down(touchdown_s)
        # a finished manoeuvre
        if self._on_end is not None and t >= self.motion.end_time_s:
            on_end, self._on_end = self._on_end, None
            on_end(self.motion.end_time_s)
        self._failsafes(t)
        if self.mode is Mode.OFFBOARD:
            self._follow_offboard()
        elif self.mode.is_manual:
            self._follow_sticks()
        # auto-disarm
        if self.armed and self._disarm_at is not None and t >= self._disarm_at:
            self.disarm(reason="landing")
        elif self.armed and not self.in_air and not self._took_off and self._armed_at is not None:
            delay = self._p("COM_DISARM_PRFLT")
            if delay > 0 and t - self._armed_at >= delay and self.mode is not Mode.AUTO_TAKEOFF:
                self.disarm(reason="auto preflight disarming")
        self._changed()

    # -- the true vehicle ------------------------------------------------------
    def _cascade_gains(self):
        key = tuple(self._p(n) for n in ("MPC_XY_P", "MPC_Z_P", "MPC_ACC_HOR", "MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP",
                                         "MPC_Z_VEL_MAX_DN"))
        if key != self._gains_key:
            xy_p, z_p, acc, vmax, up, dn = key
            self._gains_key = key
            self._gains = replace(self.profile.dynamics, pos_xy_1_s=xy_p, pos_z_1_s=z_p,
                                  accel_xy_m_s2=acc if acc > 0 else 100.0, speed_xy_m_s=vmax, speed_up_m_s=up,
                                  speed_down_m_s=dn)
        return self._gains

    def _update_estimate(self) -> None:
        body, est = self.body, self.estimator
        p, v = body.position, body.velocity
        if est is not None:
            p, v = p + est.position_error, v + est.velocity_error
        self._est = (p, v)

    def _fly_body(self, t: float, dt: float) -> None:
        """Realistic profile: one step of the cascade flying the true vehicle on the estimate, then a new estimate."""
        if dt <= 0:
            return
        body = self.body
        spooling = self.phase == "takeoff" and t < self.motion.start_time_s  # the climb has not begun
        if self.in_air and self.armed and not spooling:
            ref_p, ref_v = self.flight.state_at(t)
            position = _FREE if self._velocity is not None else tuple(ref_p)  # velocity plans: no position loop
            p_est, v_est = self._est
            body.step(dt, self._cascade_gains(), position, tuple(ref_v), p_est, v_est, self.wind(t))
        else:  # on the ground, or disarmed in the air (it drops)
            body.settle(dt, self._p("MPC_LAND_SPEED") if self.armed else 5.0)
        if self.estimator is not None:
            self.estimator.step(dt, body.velocity)
        self._update_estimate()

    def _push_plan(self, t: float, dt: float) -> None:
        """Ideal profile: a gust moves the plan itself; once it stops, the vehicle flies back to where it was going."""
        w = self.wind(t)
        if w != _STILL and dt > 0 and self.in_air:
            d = w.scale(dt)
            segs = tuple(kin.Segment(s.t0_s, s.p0 + d, s.v0, s.a, s.t1_s) for s in self.motion.segments)
            self.flight.fly(kin.Motion(segs))
            self._gust_shift = self._gust_shift + d
            self._changed()
        elif w == _STILL and self._gust_shift != _STILL:
            shift, self._gust_shift = self._gust_shift, _STILL
            last = self.motion.segments[-1]
            resting = last.v0 == _STILL and last.a == _STILL and last.t1_s == math.inf
            if self.in_air and resting and self._velocity is None and self.phase not in ("land", "fall"):
                target = last.p0 - shift
                self._fly_to(target, self.cruise(), self.phase or "hold", self._on_end)
                if self.phase != "goto":
                    self._goto = None

    def _offboard_lost(self) -> None:
        """PX4's offboard-loss reaction (commander's checkModeFallback): COM_OBL_RC_ACT names a mode; a manual
        mode without manual control falls to the next (Position, Altitude, Stabilized), and a mode that still
        cannot run ends in Return; Return without home lands."""
        act = int(self.params.get("COM_OBL_RC_ACT"))
        what = "no offboard signal"
        if act == 7:
            self.text(CRITICAL, f"Failsafe activated: {what}, disarming")
            self.disarm(force=True, reason="failsafe")
            return
        chain = {0: (Mode.POSCTL, Mode.ALTCTL, Mode.STABILIZED), 1: (Mode.ALTCTL, Mode.STABILIZED),
                 2: (Mode.STABILIZED,), 3: (Mode.AUTO_RTL,), 4: (Mode.AUTO_LAND,), 5: (Mode.AUTO_LOITER,),
                 6: (Mode.AUTO_LAND,)}.get(act, (Mode.POSCTL, Mode.ALTCTL, Mode.STABILIZED))  # 6: no termination
        mode = next((m for m in chain if self.cannot_run(m) is None), None)
        if mode is None:
            mode = Mode.AUTO_RTL if self.cannot_run(Mode.AUTO_RTL) is None else Mode.AUTO_LAND
        self.text(CRITICAL, f"Failsafe activated: {what}, switching to {mode.label}")
        self._enter(mode)

    def _failsafe_to(self, action: str, what: str) -> None:
        """``action`` rtl, land or hold; a mode that cannot run falls back to Land, as PX4's does."""
        if action == "rtl" and self.cannot_run(Mode.AUTO_RTL) is None:
            mode = Mode.AUTO_RTL
        elif action == "land" or self.cannot_run(Mode.AUTO_LOITER) is not None:
            mode = Mode.AUTO_LAND
        else:
            mode = Mode.AUTO_LOITER
        self.text(CRITICAL, f"Failsafe activated: {what}, switching to {mode.label}")
        self._enter(mode)

    def _failsafes(self, t: float) -> None:
        if self.mode is Mode.OFFBOARD and not self.offboard_fresh(self._p("COM_OF_LOSS_T")):
            if self.armed and self.profile.px4_failsafe_fallbacks:
                self._offboard_lost()
            elif self.armed:
                action = {3: "rtl", 4: "land"}.get(int(self.params.get("COM_OBL_RC_ACT")), "hold")
                self._failsafe_to(action, "no offboard signal")
            else:
                self._enter(Mode.AUTO_LOITER)
        elif self.mode.is_manual and not self.manual_fresh():
            if self.armed:
                action = {2: "rtl", 3: "land"}.get(int(self.params.get("NAV_RCL_ACT")), "hold")
                self._failsafe_to(action, "manual control lost")
            else:
                self._enter(Mode.AUTO_LOITER)
