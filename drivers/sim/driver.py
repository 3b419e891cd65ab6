"""SimDriver: a simulated vehicle whose motion is analytic and whose events are loop timers.

The vehicle is the shared virtual-vehicle model (``hail.model.Flight``). There is no
stepping loop: a command replaces the flight's Motion and schedules one timer for the
moment the manoeuvre completes (arrival, altitude reached, touchdown, which includes a
descent stopped by the ground); on the virtual-time loop the clock jumps straight to it.
State between events is evaluated from the Motion when asked.
"""

from __future__ import annotations

import asyncio
from typing import AsyncIterator, Callable

from pydantic import BaseModel, ConfigDict, Field

from hail import clock
from hail.driver import Driver, RunContext, VehicleSpec
from hail.driver_kit import LinkGuard, TelemetryQueue, call_at_run_time, make_telemetry
from hail.errors import CommandRejected, Reason
from hail.model import Flight
from hail.types import Telemetry, Vec3
from hail.vloop import running_loop

from .world import SimWorld


class SimDriver(Driver):
    name = "sim"
    virtual = True
    summary = "pure-kinematic simulator (virtual time)"

    class Options(BaseModel):
        model_config = ConfigDict(extra="forbid")

        max_accel_m_s2: float | None = Field(None, gt=0)  # None: speed changes are instant
        stop_at_waypoints: bool = True  # False: arrive at cruise speed, ready for the next leg
        dwell_s: float = Field(0.0, ge=0)  # still at a goto target this long before reporting arrival
        climb_rate_m_s: float = Field(1.0, gt=0)
        descent_rate_m_s: float = Field(0.5, gt=0)
        telemetry_period_s: float | None = Field(None, gt=0)  # None: event samples only
        battery_drain_per_s: float = Field(0.0, ge=0)  # battery fraction lost per second in the air

    def __init__(self, spec: VehicleSpec, context: RunContext):
        super().__init__(spec, context)
        self.opts = self.parse_options(spec.options)
        self.world: SimWorld = context.shared("sim.world", lambda: SimWorld(seed=context.seed))
        self._id = spec.vehicle_id  # vehicle_id, without the property on every plan
        # A vehicle placed above the ground starts flying (armed, holding); the ground is z = 0.
        self._flight = Flight.placed(spec.start)
        airborne = self._flight.in_air
        self._mode, self._target = ("HOLD" if airborne else "IDLE"), None
        self._battery, self._air_since_s = 1.0, (0.0 if airborne else None)  # battery at last takeoff, and when
        self._event_timer: asyncio.TimerHandle | None = None
        self._periodic_timer: asyncio.TimerHandle | None = None
        self._samples = TelemetryQueue()
        self._link = LinkGuard(spec.vehicle_id)
        self._cached: Telemetry | None = None  # sample() at the latest instant asked
        self._listener = None  # push_telemetry's callback, once the agent asks for push

    # -- lifecycle ---------------------------------------------------------
    async def connect(self, timeout_s: float = 10.0) -> None:
        if not self._link.should_connect():
            return
        t = clock.now()
        self._flight.hold(t)  # airborne: still where it is, from now
        self.world.add_vehicle(self.vehicle_id, self._flight.motion)
        self._link.connected = True
        if self.opts.telemetry_period_s is not None:
            self._tick(t, 1)
        self._emit(t)

    async def close(self) -> None:
        if not self._link.should_close():
            return
        self._cached = None
        for timer in (self._event_timer, self._periodic_timer):
            if timer is not None:
                timer.cancel()
        if self._link.connected:
            self.world.remove_vehicle(self.vehicle_id)
            self._link.connected = False
        self._samples.end()

    # -- telemetry ---------------------------------------------------------
    def telemetry(self) -> AsyncIterator[Telemetry]:
        return self._samples.stream()

    def sample(self) -> Telemetry:
        # The agent asks several times per instant (gate, bounds, arrival); every state
        # change goes through _emit, which drops this cache.
        t = clock.now()
        cached = self._cached
        if cached is None or cached.time_s != t:
            cached = self._cached = self._telemetry_at(t)
        return cached

    def stopping_time_s(self, speed_m_s: float) -> float:
        a = self.opts.max_accel_m_s2
        return speed_m_s / a if a else 0.0

    def _telemetry_at(self, t_s: float) -> Telemetry:
        f = self._flight
        position, velocity = f.motion.state_at(t_s)  # one segment lookup for both
        # _battery_at, without the call when the battery does not drain (on the ground, or no drain set)
        battery = self._battery if self._air_since_s is None or not self.opts.battery_drain_per_s \
            else self._battery_at(t_s)
        # time, position, velocity, yaw, armed, in air, connected, position known, battery, mode, target
        return make_telemetry(t_s, position, velocity, 0.0, f.armed, f.in_air, self._link.connected, True, battery,
                              self._mode, self._target)

    def _battery_at(self, t_s: float) -> float:
        if self._air_since_s is None or not self.opts.battery_drain_per_s:  # no drain: max(0, b - 0) is b
            return self._battery
        return max(0.0, self._battery - self.opts.battery_drain_per_s * (t_s - self._air_since_s))

    def push_telemetry(self, callback) -> bool:
        """Samples go straight to ``callback`` from now on (the queue's backlog first)."""
        for sample in self._samples.drain():
            callback(sample)
        self._listener = callback
        return True

    def _emit(self, t_s: float | None = None) -> None:
        now_s = clock.now()
        self._emit_at(now_s if t_s is None else t_s, now_s)

    def _emit_at(self, t_s: float, now_s: float) -> None:
        """Report the state at ``t_s``; ``now_s`` is ``clock.now()``."""
        sample = self._telemetry_at(t_s)
        self._cached = sample if t_s == now_s else None  # it is the state at this instant
        self.world.events += 1
        listener = self._listener
        if listener is not None:
            listener(sample)
        else:
            self._samples.put(sample)

    def _tick(self, t0_s: float, k: int) -> None:
        # Periodic samples at t0 + k * period: multiplied, not summed, so they do not drift.
        self._periodic_timer = call_at_run_time(t0_s + k * self.opts.telemetry_period_s, self._periodic, t0_s, k)

    def _periodic(self, t0_s: float, k: int) -> None:
        self._emit(t0_s + k * self.opts.telemetry_period_s)
        self._tick(t0_s, k + 1)

    # -- planning ----------------------------------------------------------
    def _adopt(self, now_s: float, mode: str, target: Vec3 | None = None,
               on_end: Callable[[float], None] | None = None, after_s: float = 0.0) -> None:
        """The flight has a new plan, made at ``now_s`` (``clock.now()`` of the command, which has not
        awaited since): cancel the old plan's pending event, tell the world, report it."""
        timer = self._event_timer
        if timer is not None:
            timer.cancel()
            self._event_timer = None
        f = self._flight
        motion = f.motion
        self._mode, self._target = mode, target
        world = self.world
        world._motions[self._id] = motion  # world.set_motion, inline
        if world._listeners:
            world._notify(self._id, motion)
        world.events += 1
        if f.touchdown_s is not None:  # the plan ends on the ground
            on_end, t_end = self._touched_down, f.touchdown_s
        elif on_end is not None:
            t_end = motion.end_time_s + after_s
        if on_end is not None:
            # call_at_run_time(t_end, ...), with the clock reading of this instant taken once
            loop = running_loop()
            self._event_timer = loop.call_at(loop.time() + (t_end - now_s), on_end, t_end)
        self._emit_at(now_s, now_s)

    def _reached(self, t_s: float) -> None:
        """The manoeuvre is done: report it at the planned instant, where the position is exact."""
        self._event_timer = None
        self._mode = "HOLD" if self._flight.in_air else "IDLE"
        self._emit_at(t_s, clock.now())

    def _settled(self, t_s: float) -> None:
        """A speed ramp ended (velocity reached, or stopped): report the new steady state."""
        self._event_timer = None
        self._emit_at(t_s, clock.now())

    def _touched_down(self, t_s: float) -> None:
        self._battery, self._air_since_s = self._battery_at(t_s), None
        f = self._flight
        motion = f.motion
        f.touch_down(t_s)
        f.disarm()  # the simulator disarms on touchdown, as after a land
        if f.motion is not motion:
            self.world.set_motion(self._id, f.motion)
        self._reached(t_s)

    def _check(self, command: str) -> float:
        """Now, once the link is up (``LinkError`` otherwise)."""
        link = self._link
        if link.closed or not link.connected:  # when require_connected raises
            link.require_connected(command)
        return clock.now()

    @staticmethod
    def _refused(command: str, exc: ValueError) -> CommandRejected:
        # the flight's refusal (not in air) or a degenerate request (zero speed towards a distinct target)
        return CommandRejected(Reason.VEHICLE_REJECTED, str(exc), command)

    # -- commands ----------------------------------------------------------
    async def arm(self) -> None:
        self._check("arm")
        if self._flight.arm():  # armed already (in the air too): accepted, nothing changes
            self._emit()

    async def takeoff(self, altitude_m: float) -> None:
        t = self._check("takeoff")
        f = self._flight
        was_in_air = f.in_air
        try:
            f.take_off(t, altitude_m, self.opts.climb_rate_m_s)
        except ValueError as exc:
            raise self._refused("takeoff", exc) from exc
        if not was_in_air:
            self._air_since_s = t
        self._adopt(t, "TAKEOFF", on_end=self._reached)

    async def land(self) -> None:
        t = self._check("land")
        f = self._flight
        if f.land(t, self.opts.descent_rate_m_s) is None:  # already down: just disarm
            f.disarm()
            self._emit()
            return
        self._adopt(t, "LAND")  # touchdown ends it

    async def goto(self, target: Vec3, speed_m_s: float) -> None:
        t = self._check("goto")
        target = target if type(target) is Vec3 else Vec3(*target)
        o = self.opts
        try:
            self._flight.goto(t, target, speed_m_s, o.max_accel_m_s2, o.stop_at_waypoints)
        except ValueError as exc:
            raise self._refused("goto", exc) from exc
        # The target stays reported after arrival: the vehicle holds there.
        self._adopt(t, "GOTO", target, on_end=self._reached, after_s=o.dwell_s)

    async def set_velocity(self, velocity: Vec3) -> None:
        t = self._check("set_velocity")
        accel = self.opts.max_accel_m_s2
        try:
            motion = self._flight.velocity(t, velocity if type(velocity) is Vec3 else Vec3(*velocity), accel)
        except ValueError as exc:
            raise self._refused("set_velocity", exc) from exc
        # Without an acceleration limit the plan is steady from t (end_time_s is t), or it meets the
        # ground, whose touchdown _adopt schedules instead: no ramp to settle either way.
        self._adopt(t, "VELOCITY", on_end=None if accel is None or not motion.end_time_s > t else self._settled)

    async def hold(self) -> None:
        t = self._check("hold")
        motion = self._flight.hold(t, self.opts.max_accel_m_s2)
        if motion is None:  # on the ground there is nothing to stop
            self._emit()
            return
        self._adopt(t, "HOLD", on_end=self._settled if motion.end_time_s > t else None)
