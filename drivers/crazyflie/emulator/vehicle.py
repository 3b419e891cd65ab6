"""One emulated Crazyflie: the shared flight model driven by the firmware's commanders.

The true vehicle is a ``hail.model.Flight`` (in the air or on the ground, its Motion);
this module decides, as crazyflie-firmware's commander and supervisor do, which source
flies it and what happens when a source goes quiet:

- Setpoint priority (commander.c): a low-level setpoint (generic commander, legacy RPYT)
  takes the CRTP priority and stops the high-level commander. From then on high-level
  commands are planned and answered (0) but not flown, until ``notify_setpoint_stop``
  relaxes the priority. After that, the high-level commander flies again: a go_to starts
  from the current state; a stopped high-level commander commands motors off at its next
  step (10 ms: current firmware ignores ``remain_valid_ms``, "an artifact of the old
  pull-based high-level commander"; ``legacy_notify_stop`` honours it, as firmware before
  that change kept the last setpoint valid that long).
- Commander watchdog (supervisor.c): a low-level setpoint older than 0.5 s levels the
  vehicle out (it keeps its height and coasts horizontally); older than 2 s it locks.
- High-level commander (planner.c): takeoff only from the stopped state (else answers 1),
  land unless already landing, go_to from anywhere; each one the 7th-order trajectory
  of ``trajectory.py`` arriving at its duration. A finished landing stops the commander
  (motors off). ``stop`` stops it (motors off).
- The motors run only when the supervisor allows (armed, not locked): unarmed, a takeoff
  is planned but the vehicle stays on the ground. Motors off in the air is a free fall.

Times are the emulator's clock in seconds; positions local ENU metres; yaw degrees
counter-clockwise from east as ``stateEstimate.yaw`` reports it. ``advance(t)`` brings the
vehicle to ``t`` (touchdown, finished landings, watchdogs, supervisor timeouts) and is
called before every command and every sample.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from hail.model import Flight
from hail.model.kinematics import Motion, Segment, plan_goto, plan_velocity
from hail.types import Vec3

from . import trajectory
from .localization import Estimate
from .supervisor import Supervisor

GRAVITY_M_S2 = 9.81
LEVEL_OUT_S = 0.5  # COMMANDER_WDT_TIMEOUT_STABILIZE
SHUTDOWN_S = 2.0  # COMMANDER_WDT_TIMEOUT_SHUTDOWN
HL_STEP_S = 0.01  # RATE_HL_COMMANDER: 100 Hz
FULL_VOLTS, EMPTY_VOLTS, LOW_VOLTS = 4.2, 3.0, 3.2
_STILL = Vec3()

# high-level planner states (planner.h)
HL_IDLE, HL_FLYING, HL_LANDING = "idle", "flying", "landing"
# who flies the vehicle
SRC_HL, SRC_LOW, SRC_RELAXED = "high-level", "low-level", "relaxed"


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


@dataclass
class YawTrack:
    """Yaw as a linear ramp from ``yaw0_deg`` at ``t0_s`` at ``rate_deg_s``, until ``t1_s``."""

    t0_s: float = 0.0
    yaw0_deg: float = 0.0
    rate_deg_s: float = 0.0
    t1_s: float = math.inf

    def at(self, t_s: float) -> float:
        dt = min(max(t_s, self.t0_s), self.t1_s) - self.t0_s
        return _wrap_deg(self.yaw0_deg + self.rate_deg_s * dt)

    @classmethod
    def towards(cls, t_s: float, yaw_now_deg: float, yaw_target_deg: float, duration_s: float) -> YawTrack:
        turn = _wrap_deg(yaw_target_deg - yaw_now_deg)
        if duration_s <= 0 or turn == 0.0:
            return cls(t_s, _wrap_deg(yaw_target_deg), 0.0)
        return cls(t_s, yaw_now_deg, turn / duration_s, t_s + duration_s)


@dataclass(frozen=True)
class Limits:
    xy_vel_max_m_s: float = 1.0  # posCtlPid.xVelMax / yVelMax: position setpoints
    z_vel_max_m_s: float = 1.0  # posCtlPid.zVelMax


class Vehicle:
    def __init__(self, start: Vec3, t_s: float = 0.0, *, auto_arm: bool = False, mocap_only: bool = False,
                 battery_drain_per_s: float = 1.0 / 420, limits: Limits = Limits(),
                 legacy_notify_stop: bool = False, on_event: Callable[[str], None] | None = None):
        self.flight = Flight.placed(start, t_s)
        self.supervisor = Supervisor(auto_arm=auto_arm)
        self.estimate = Estimate(mocap_only, self.flight.position_at(t_s))
        self.limits = limits
        self.legacy_notify_stop = legacy_notify_stop
        self.yaw = YawTrack(t_s, 0.0, 0.0)
        self.battery_drain_per_s = battery_drain_per_s
        self.air_time_s = 0.0
        self._t_s = t_s
        self._on_event = on_event or (lambda text: None)
        self.motors_on = False
        self.source = SRC_HL
        self.hl_state = HL_IDLE
        self.hl_end_s = t_s  # when the current high-level trajectory ends
        self.hl_target: Vec3 | None = None  # its target, estimate frame
        self.hl_linear = False
        self.low_last_s: float | None = None  # the last low-level setpoint
        self.low_level_out = False  # the watchdog has levelled the vehicle out
        self.relaxed_until_s = t_s
        self.target: Vec3 = self.estimate.to_estimate(self.flight.position_at(t_s))  # ctrltarget, estimate frame
        self.commands = 0
        if self.flight.in_air:  # placed in the air: armed, hovering under the high-level commander
            self.supervisor.request_arming(True, t_s)
            self.motors_on = True
            self.hl_state = HL_FLYING
            self.hl_target = self.target

    # -- time ----------------------------------------------------------------------
    def advance(self, t_s: float) -> None:
        t_s = max(t_s, self._t_s)
        f = self.flight
        if f.in_air:
            self.air_time_s += t_s - self._t_s
        self._t_s = t_s
        if f.touchdown_s is not None and t_s >= f.touchdown_s:
            touchdown_s = f.touchdown_s
            if self.motors_on:
                self.supervisor.motors_running(touchdown_s)
            f.touch_down(touchdown_s)
            if self.hl_state == HL_LANDING:
                self.hl_state = HL_IDLE
                self._motors_off(touchdown_s, None)
        if self.hl_state == HL_LANDING and t_s >= self.hl_end_s and self.source != SRC_LOW:
            self.hl_state = HL_IDLE  # plan_current_goal: a finished landing stops the planner
            self._motors_off(self.hl_end_s, None)
        if self.source == SRC_LOW and self.low_last_s is not None and self.motors_on:
            age = t_s - self.low_last_s
            if age > SHUTDOWN_S:
                self._lock(t_s, "commander watchdog timeout")
            elif age > LEVEL_OUT_S and not self.low_level_out and f.in_air:
                self.low_level_out = True
                t = self.low_last_s + LEVEL_OUT_S
                v = f.motion.velocity_at(t)
                f.fly(plan_velocity(t, f.position_at(t), v, Vec3(v.x, v.y, 0.0)))
                self.yaw = YawTrack(t, self.yaw.at(t), 0.0)
                self._on_event("commander watchdog: levelling out")
        if self.source == SRC_RELAXED and t_s >= self.relaxed_until_s:
            self._resume_hl(self.relaxed_until_s)
        what = self.supervisor.update(t_s, f.in_air and self.motors_on)
        if what:
            self._on_event(what)
            if not self.supervisor.motors_allowed:
                self._motors_off(t_s, None)

    def _resume_hl(self, t_s: float) -> None:
        """The priority is relaxed and the high-level commander takes over: stopped, it
        commands motors off; planned while ignored, it flies on to its target."""
        self.source = SRC_HL
        if self.hl_state == HL_IDLE:
            self._motors_off(t_s, None)
        elif self.hl_target is not None:
            remaining_s = max(self.hl_end_s - t_s, 0.5)
            self._plan(t_s, self.hl_target, None, remaining_s, keep_velocity=True)

    # -- state ---------------------------------------------------------------------
    def truth(self, t_s: float) -> tuple[Vec3, Vec3]:
        return self.flight.state_at(t_s)

    def estimated(self, t_s: float) -> tuple[Vec3, Vec3]:
        p, v = self.flight.state_at(t_s)
        return self.estimate.to_estimate(p), v

    def estimated_yaw(self, t_s: float) -> float:
        return _wrap_deg(self.yaw.at(t_s) + self.estimate.yaw_offset_deg)

    def battery_fraction(self) -> float:
        return max(0.0, 1.0 - self.battery_drain_per_s * self.air_time_s)

    def vbat(self) -> float:
        return EMPTY_VOLTS + (FULL_VOLTS - EMPTY_VOLTS) * self.battery_fraction()

    def hl_active(self) -> bool:
        return self.hl_state in (HL_FLYING, HL_LANDING)

    def hl_finished(self, t_s: float) -> bool:
        return t_s >= self.hl_end_s

    def info_bits(self, t_s: float) -> int:
        return self.supervisor.info_bits(t_s, self.hl_active(), self.hl_finished(t_s))

    # -- motors ----------------------------------------------------------------------
    def _motors_off(self, t_s: float, reason: str | None) -> None:
        if reason:
            self._on_event(reason)
        if self.motors_on and self.flight.in_air:
            self.supervisor.motors_running(t_s)
        self.motors_on = False
        f = self.flight
        if f.in_air:
            p, v = f.state_at(t_s)
            f.fly(Motion((Segment(t_s, p, v, Vec3(0.0, 0.0, -GRAVITY_M_S2)),)))
        self.yaw = YawTrack(t_s, self.yaw.at(t_s), 0.0)

    def _lock(self, t_s: float, reason: str) -> None:
        self.supervisor.lock(reason)
        self.hl_state = HL_IDLE
        self._motors_off(t_s, f"locked: {reason}")

    def emergency_stop(self, t_s: float, reason: str = "emergency stop") -> None:
        self.advance(t_s)
        self._lock(t_s, reason)

    def request_arming(self, t_s: float, do_arm: bool) -> bool:
        self.advance(t_s)
        ok = self.supervisor.request_arming(do_arm, t_s)
        if ok and not do_arm:
            self.hl_state = HL_IDLE
            self._motors_off(t_s, None)
        return ok

    def _fly(self, t_s: float, motion: Motion) -> None:
        """Fly ``motion`` (true frame) with the motors on; from the ground it lifts off."""
        f = self.flight
        if not f.in_air:
            f.lift_off()
        f.fly(motion)
        self.motors_on = True
        self.supervisor.motors_running(t_s)

    # -- high-level commander ----------------------------------------------------------
    def _hl_flies(self) -> bool:
        return self.source != SRC_LOW

    def _setpoint_state(self, t_s: float) -> tuple[Vec3, Vec3, Vec3]:
        """(position, velocity, acceleration) the planner starts from, true frame."""
        m = self.flight.motion
        p, v = m.state_at(t_s)
        seg = m._segment(t_s, left=False)
        a = seg.a if t_s < seg.t1_s else _STILL
        return p, v, a

    def _plan(self, t_s: float, target_est: Vec3, yaw_deg: float | None, duration_s: float, linear: bool = False,
              keep_velocity: bool = False) -> None:
        self.hl_end_s = t_s + duration_s
        self.hl_target = target_est
        self.target = target_est
        if not self._hl_flies():
            return  # planned, not flown: the low-level setpoints hold the priority
        self.source = SRC_HL
        yaw_now = self.yaw.at(t_s)
        yaw_to = yaw_now if yaw_deg is None else yaw_deg - self.estimate.yaw_offset_deg
        self.yaw = YawTrack.towards(t_s, yaw_now, yaw_to, duration_s)
        if not self.supervisor.motors_allowed:
            return  # the supervisor replaces the setpoints with motors off: the vehicle stays put
        f = self.flight
        target = self.estimate.to_truth(target_est)
        if not f.in_air and target.z <= f.ground_z:
            return
        p, v, a = self._setpoint_state(t_s)
        if not keep_velocity or not f.in_air:
            v, a = _STILL, _STILL
        if linear:
            motion = trajectory.linear(t_s, p, target, duration_s)
        else:
            motion = trajectory.smooth(t_s, p, v, target, duration_s, a)
        self._fly(t_s, motion)

    def takeoff(self, t_s: float, height_m: float, yaw_deg: float | None, duration_s: float) -> int:
        self.advance(t_s)
        self.commands += 1
        if self.hl_state != HL_IDLE or not duration_s > 0:
            return 1
        p = self.estimated(t_s)[0]
        self.hl_state = HL_FLYING
        self._plan(t_s, Vec3(p.x, p.y, height_m), yaw_deg, duration_s)
        return 0

    def land(self, t_s: float, height_m: float, yaw_deg: float | None, duration_s: float) -> int:
        self.advance(t_s)
        self.commands += 1
        if self.hl_state == HL_LANDING or not duration_s > 0:
            return 1
        p = self.estimated(t_s)[0]
        self.hl_state = HL_LANDING
        self._plan(t_s, Vec3(p.x, p.y, height_m), yaw_deg, duration_s)
        return 0

    def go_to(self, t_s: float, target_m: Vec3, yaw_deg: float, duration_s: float, relative: bool = False,
              linear: bool = False) -> int:
        self.advance(t_s)
        self.commands += 1
        if not duration_s > 0:
            return 1
        continuing = self.hl_state != HL_IDLE and self._hl_flies()
        if relative:
            base = self.target if continuing else self.estimated(t_s)[0]
            target_m = Vec3(base.x + target_m.x, base.y + target_m.y, base.z + target_m.z)
            yaw_deg = self.estimated_yaw(t_s) + yaw_deg
        self.hl_state = HL_FLYING
        self._plan(t_s, Vec3(*target_m), yaw_deg, duration_s, linear=linear, keep_velocity=True)
        return 0

    def hl_stop(self, t_s: float) -> int:
        self.advance(t_s)
        self.commands += 1
        self.hl_state = HL_IDLE
        self.hl_end_s = t_s
        if self._hl_flies():
            self._motors_off(t_s, None)
        return 0

    # -- low-level setpoints -----------------------------------------------------------
    def _low_level(self, t_s: float) -> bool:
        """A low-level setpoint arrives: it takes the priority and stops the high-level
        commander. True when the motors may follow it."""
        self.advance(t_s)
        self.commands += 1
        self.source = SRC_LOW
        self.low_last_s = t_s
        self.low_level_out = False
        self.hl_state = HL_IDLE
        self.hl_end_s = min(self.hl_end_s, t_s)
        return self.supervisor.motors_allowed

    def setpoint_stop(self, t_s: float) -> None:
        self._low_level(t_s)
        self._motors_off(t_s, None)

    def setpoint_velocity(self, t_s: float, velocity: Vec3, yaw_rate_deg_s: float) -> None:
        if not self._low_level(t_s):
            return
        f = self.flight
        if not f.in_air and velocity.z <= 0:
            return
        p, v = f.state_at(t_s)
        self._fly(t_s, plan_velocity(t_s, p, v, velocity))
        self.yaw = YawTrack(t_s, self.yaw.at(t_s), yaw_rate_deg_s)
        self.target = self.estimate.to_estimate(p)

    def setpoint_position(self, t_s: float, target_m: Vec3, yaw_deg: float) -> None:
        if not self._low_level(t_s):
            return
        f = self.flight
        target = self.estimate.to_truth(target_m)
        self.target = Vec3(*target_m)
        if not f.in_air and target.z <= f.ground_z:
            return
        p = f.position_at(t_s)
        d = p.dist(target)
        if d == 0.0:
            motion = Motion((Segment(t_s, target, _STILL, _STILL),))
        else:
            horizontal = math.hypot(target.x - p.x, target.y - p.y)
            # the position controller's velocity limits, per axis group
            t_xy = horizontal / self.limits.xy_vel_max_m_s
            t_z = abs(target.z - p.z) / self.limits.z_vel_max_m_s
            motion = plan_goto(t_s, p, _STILL, target, d / max(t_xy, t_z))
        self._fly(t_s, motion)
        self.yaw = YawTrack(t_s, _wrap_deg(yaw_deg - self.estimate.yaw_offset_deg), 0.0)

    def setpoint_hover(self, t_s: float, vx_body: float, vy_body: float, yaw_rate_deg_s: float,
                       z_m: float) -> None:
        if not self._low_level(t_s):
            return
        f = self.flight
        yaw = math.radians(self.yaw.at(t_s))
        vx = vx_body * math.cos(yaw) - vy_body * math.sin(yaw)
        vy = vx_body * math.sin(yaw) + vy_body * math.cos(yaw)
        z = self.estimate.to_truth(Vec3(0.0, 0.0, z_m)).z
        if not f.in_air and z <= f.ground_z:
            return
        p = f.position_at(t_s)
        dz = z - p.z
        if dz == 0.0:
            motion = Motion((Segment(t_s, p, Vec3(vx, vy, 0.0), _STILL),))
        else:
            rate = self.limits.z_vel_max_m_s
            t1 = t_s + abs(dz) / rate
            climb = Segment(t_s, p, Vec3(vx, vy, math.copysign(rate, dz)), _STILL, t1)
            motion = Motion((climb, Segment(t1, climb.position_at(t1), Vec3(vx, vy, 0.0), _STILL)))
        self._fly(t_s, motion)
        self.yaw = YawTrack(t_s, self.yaw.at(t_s), yaw_rate_deg_s)
        est = self.estimated(t_s)[0]
        self.target = Vec3(est.x, est.y, z_m)

    def setpoint_attitude(self, t_s: float, thrust: float) -> None:
        """A legacy roll/pitch/yaw-rate/thrust setpoint: zero thrust stops the motors (cflib's
        ``close_link`` sends one); otherwise the vehicle is taken to hold where it is."""
        if not self._low_level(t_s):
            return
        if thrust <= 0:
            self._motors_off(t_s, None)
            return
        f = self.flight
        if f.in_air:
            p, v = f.state_at(t_s)
            self._fly(t_s, plan_velocity(t_s, p, v, _STILL))

    def notify_setpoint_stop(self, t_s: float, remain_valid_ms: int) -> None:
        self.advance(t_s)
        self.commands += 1
        if self.source != SRC_LOW:
            return
        self.source = SRC_RELAXED
        hold_s = max(0, remain_valid_ms) / 1000.0 if self.legacy_notify_stop else HL_STEP_S
        self.relaxed_until_s = t_s + hold_s
        self.advance(t_s)

    # -- localization --------------------------------------------------------------------
    def external_position(self, t_s: float, position: Vec3, yaw_deg: float | None = None) -> None:
        """An external position (and, from a pose, the yaw it says): the estimate takes them."""
        self.advance(t_s)
        self.estimate.feed(t_s, position, self.flight.position_at(t_s))
        if yaw_deg is not None:
            self.estimate.yaw_offset_deg = _wrap_deg(yaw_deg - self.yaw.at(t_s))

    def reset_estimate(self, t_s: float) -> None:
        self.advance(t_s)
        self.estimate.reset(self.flight.position_at(t_s))
