"""SimDriver: a simulated vehicle whose motion is analytic and whose events are loop timers.

There is no stepping loop. A command replaces the vehicle's Motion and schedules
one timer for the moment the manoeuvre completes (arrival, altitude reached,
touchdown); on the virtual-time loop the clock jumps straight to it. State
between events is evaluated from the Motion when asked.
"""

from __future__ import annotations

import asyncio
from typing import AsyncIterator, Callable

from pydantic import BaseModel, ConfigDict, Field

from hail import clock
from hail.driver import Driver, RunContext, VehicleSpec
from hail.errors import CommandRejected, LinkError, Reason
from hail.types import ZERO, Telemetry, Vec3

from . import kinematics as kin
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
        start = Vec3(*spec.start) if spec.start is not None else Vec3()
        # A vehicle placed above the ground starts flying (armed, holding); the ground is z = 0.
        airborne = start.z > 0
        self._ground_z = 0.0 if airborne else start.z
        self._motion = kin.plan_hold(0.0, start, Vec3())
        self._armed = self._in_air = airborne
        self._mode, self._target = ("HOLD" if airborne else "IDLE"), None
        self._battery, self._air_since_s = 1.0, (0.0 if airborne else None)  # battery at last takeoff, and when
        self._event_timer: asyncio.TimerHandle | None = None
        self._periodic_timer: asyncio.TimerHandle | None = None
        self._queue: asyncio.Queue[Telemetry | None] = asyncio.Queue()
        self._connected = self._closed = False
        self._cached: Telemetry | None = None  # sample() at the latest instant asked
        self._listener = None  # push_telemetry's callback, once the agent asks for push

    # -- lifecycle ---------------------------------------------------------
    async def connect(self, timeout_s: float = 10.0) -> None:
        if self._closed:
            raise LinkError(f"{self.vehicle_id}: driver is closed")
        if self._connected:
            return
        t = clock.now()
        self._motion = kin.plan_hold(t, self._motion.position_at(t), Vec3())
        self.world.add_vehicle(self.vehicle_id, self._motion)
        self._connected = True
        if self.opts.telemetry_period_s is not None:
            self._tick(t, 1)
        self._emit(t)

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._cached = None
        for timer in (self._event_timer, self._periodic_timer):
            if timer is not None:
                timer.cancel()
        if self._connected:
            self.world.remove_vehicle(self.vehicle_id)
            self._connected = False
        self._queue.put_nowait(None)  # ends the telemetry stream

    # -- telemetry ---------------------------------------------------------
    async def telemetry(self) -> AsyncIterator[Telemetry]:
        while (sample := await self._queue.get()) is not None:
            yield sample
        self._queue.put_nowait(None)  # a later iterator ends too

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
        position, velocity = self._motion.state_at(t_s)  # one segment lookup for both
        return Telemetry(
            time_s=t_s,
            position=position,
            velocity=velocity,
            armed=self._armed,
            in_air=self._in_air,
            connected=self._connected,
            battery_fraction=self._battery_at(t_s),
            mode=self._mode,
            target=self._target,
        )

    def _battery_at(self, t_s: float) -> float:
        if self._air_since_s is None or not self.opts.battery_drain_per_s:  # no drain: max(0, b - 0) is b
            return self._battery
        return max(0.0, self._battery - self.opts.battery_drain_per_s * (t_s - self._air_since_s))

    def push_telemetry(self, callback) -> bool:
        """Samples go straight to ``callback`` from now on (the queue's backlog first)."""
        while not self._queue.empty():
            sample = self._queue.get_nowait()
            if sample is not None:
                callback(sample)
        self._listener = callback
        return True

    def _emit(self, t_s: float | None = None) -> None:
        now_s = clock.now()
        sample = self._telemetry_at(now_s if t_s is None else t_s)
        self._cached = sample if sample.time_s == now_s else None  # it is the state at this instant
        self.world.events += 1
        if self._listener is not None:
            self._listener(sample)
        else:
            self._queue.put_nowait(sample)

    def _tick(self, t0_s: float, k: int) -> None:
        # Periodic samples at t0 + k * period: multiplied, not summed, so they do not drift.
        self._periodic_timer = self._call_at(t0_s + k * self.opts.telemetry_period_s, self._periodic, t0_s, k)

    def _periodic(self, t0_s: float, k: int) -> None:
        self._emit(t0_s + k * self.opts.telemetry_period_s)
        self._tick(t0_s, k + 1)

    @staticmethod
    def _call_at(t_s: float, callback: Callable[..., object], *args) -> asyncio.TimerHandle:
        # loop.time() and clock.now() differ by the run's epoch.
        loop = asyncio.get_running_loop()
        return loop.call_at(loop.time() + (t_s - clock.now()), callback, *args)

    # -- planning ----------------------------------------------------------
    def _state_now(self, velocity: bool = True) -> tuple[float, Vec3, Vec3]:
        """Now, the position, and the velocity (zero when ``velocity`` is False: the planner ignores it)."""
        t = clock.now()
        # The left limit: a command issued at the instant of a planned stop keeps the
        # momentum it had (a non-stopping waypoint chain flies through).
        p = self._motion.position_at(t)
        return t, p, (self._motion.velocity_at(t, left=True) if velocity else ZERO)

    def _adopt(self, motion: kin.Motion, mode: str, target: Vec3 | None = None,
               on_end: Callable[[float], None] | None = None, after_s: float = 0.0) -> None:
        """Replace the plan: cancel the old plan's pending event, tell the world, report it."""
        if self._event_timer is not None:
            self._event_timer.cancel()
            self._event_timer = None
        self._motion, self._mode, self._target = motion, mode, target
        self.world.set_motion(self.vehicle_id, motion)
        self.world.events += 1
        if on_end is not None:
            t_end = motion.end_time_s + after_s
            self._event_timer = self._call_at(t_end, on_end, t_end)
        self._emit()

    def _reached(self, t_s: float) -> None:
        """The manoeuvre is done: report it at the planned instant, where the position is exact."""
        self._event_timer = None
        self._mode = "HOLD" if self._in_air else "IDLE"
        self._emit(t_s)

    def _settled(self, t_s: float) -> None:
        """A speed ramp ended (velocity reached, or stopped): report the new steady state."""
        self._event_timer = None
        self._emit(t_s)

    def _touched_down(self, t_s: float) -> None:
        self._battery, self._air_since_s = self._battery_at(t_s), None
        self._in_air = self._armed = False
        self._reached(t_s)

    @staticmethod
    def _plan(command: str, planner, *args) -> kin.Motion:
        try:
            return planner(*args)
        except ValueError as exc:  # degenerate request (zero speed towards a distinct target)
            raise CommandRejected(Reason.VEHICLE_REJECTED, str(exc), command) from exc

    def _check(self, command: str, in_air: bool = False) -> None:
        if not self._connected:
            raise LinkError(f"{self.vehicle_id}: {command} while not connected")
        if in_air and not self._in_air:
            raise CommandRejected(Reason.VEHICLE_REJECTED, "not in air", command)

    # -- commands ----------------------------------------------------------
    async def arm(self) -> None:
        self._check("arm")
        if self._in_air:
            raise CommandRejected(Reason.VEHICLE_REJECTED, "already in air", "arm")
        self._armed = True
        self._emit()

    async def takeoff(self, altitude_m: float) -> None:
        self._check("takeoff")
        if not self._armed:
            raise CommandRejected(Reason.VEHICLE_REJECTED, "not armed", "takeoff")
        if not altitude_m > self._ground_z:
            raise CommandRejected(Reason.VEHICLE_REJECTED, "takeoff altitude not above the ground", "takeoff")
        t, p, _ = self._state_now(velocity=False)
        motion = self._plan("takeoff", kin.plan_vertical, t, p, altitude_m, self.opts.climb_rate_m_s)
        if not self._in_air:
            self._in_air, self._air_since_s = True, t
        self._adopt(motion, "TAKEOFF", on_end=self._reached)

    async def land(self) -> None:
        self._check("land")
        if not self._in_air:  # already down: just disarm
            self._armed = False
            self._emit()
            return
        t, p, _ = self._state_now(velocity=False)
        motion = kin.plan_vertical(t, p, self._ground_z, self.opts.descent_rate_m_s)
        self._adopt(motion, "LAND", on_end=self._touched_down)

    async def goto(self, target: Vec3, speed_m_s: float) -> None:
        self._check("goto", in_air=True)
        target = target if type(target) is Vec3 else Vec3(*target)
        o = self.opts
        # Without an acceleration limit the speed jumps to cruise: the current velocity is not needed.
        t, p, v = self._state_now(velocity=o.max_accel_m_s2 is not None)
        motion = self._plan("goto", kin.plan_goto, t, p, v, target, speed_m_s, o.max_accel_m_s2, o.stop_at_waypoints)
        # The target stays reported after arrival: the vehicle holds there.
        self._adopt(motion, "GOTO", target, on_end=self._reached, after_s=o.dwell_s)

    async def set_velocity(self, velocity: Vec3) -> None:
        self._check("set_velocity", in_air=True)
        t, p, v = self._state_now()
        motion = kin.plan_velocity(t, p, v, Vec3(*velocity), self.opts.max_accel_m_s2)
        self._adopt(motion, "VELOCITY", on_end=self._settled if motion.end_time_s > t else None)

    async def hold(self) -> None:
        self._check("hold")
        if not self._in_air:  # on the ground there is nothing to stop
            self._emit()
            return
        t, p, v = self._state_now()
        motion = kin.plan_hold(t, p, v, self.opts.max_accel_m_s2)
        self._adopt(motion, "HOLD", on_end=self._settled if motion.end_time_s > t else None)
