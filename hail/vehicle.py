"""One vehicle as the runner and the operator see it: its driver, its state,
the autonomy gate, the bounds, and the two command paths.

The *algorithm path* (``vehicle.agent``) passes the gate: Autonomy Mode on and
the vehicle ready, then argument checks, then the bounds, then the driver. The
*operator path* (methods of ``Vehicle``) skips the gate but not the checks or
bounds; an operator motion command takes over, switching Autonomy Mode off.
Closing the gate (operator switch, or readiness lost) cancels the algorithm's
pending commands with ``CommandCancelled`` and leaves the vehicle holding.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import replace
from typing import Any, Awaitable, Callable

from . import clock
from .agent import Command, MobilityAgent
from .bounds import Bounds
from .commands import as_positive, as_vec3
from .driver import Driver
from .errors import ArrivalTimeout, CommandCancelled, CommandRejected, DriverError, HailError, LinkError, Reason
from .gate import readiness
from .streams import Broadcast
from .types import State, Telemetry, Vec3

EventSink = Callable[[str, dict], None]
FENCE_GUARD_LEAD_S = 0.2  # hold this long before a velocity command would cross the fence


def _no_events(kind: str, record: dict) -> None:
    pass


CONNECT_GRACE_S = 1.0


class Vehicle:
    def __init__(
        self,
        driver: Driver,
        frame: Any = None,
        bounds: Bounds = Bounds(),
        max_telemetry_age_s: float = 1.0,
        on_event: EventSink | None = None,
    ):
        self.driver = driver
        self.id = driver.vehicle_id
        self.frame = frame
        self.bounds = bounds
        self.max_telemetry_age_s = max_telemetry_age_s
        self._emit = on_event or _no_events
        self._tel: Telemetry | None = None
        self._autonomy = False
        self._gate_epoch = 0  # bumped whenever the gate closes
        self._gate_cause: tuple[Reason, str] = (Reason.NOT_AUTONOMOUS, "")
        self._target: Vec3 | None = None
        self._pending: set[asyncio.Task] = set()  # tasks awaiting an algorithm command
        self._gate_cancelled: set[asyncio.Task] = set()  # of those, the ones the gate cancelled
        self._background: set[asyncio.Task] = set()
        self._states: Broadcast[State] = Broadcast()
        self._autonomy_changed: asyncio.Event | None = None
        self._pump_task: asyncio.Task | None = None
        self._watchdog: asyncio.TimerHandle | None = None
        self._fence_guard: asyncio.TimerHandle | None = None
        self._samples = False  # does the driver compute exact state on demand?
        self._state_cache: tuple | None = None  # (telemetry, time, target, autonomy, State)
        self.counts = {"accepted": 0, "rejected": 0}
        self.agent = MobilityAgent(self)

    # -- lifecycle ---------------------------------------------------------
    async def connect(self, timeout_s: float = 10.0) -> None:
        t0_s = clock.now()
        try:
            # A driver raises its own, more specific LinkError at timeout_s; this is the backstop.
            await clock.wait_for(self.driver.connect(timeout_s), timeout_s + CONNECT_GRACE_S)
        except TimeoutError as exc:
            raise LinkError(f"{self.id}: no vehicle answered within {timeout_s:g} s") from exc
        self._samples = self.driver.sample() is not None
        if not self.driver.push_telemetry(self._on_telemetry):
            self._pump_task = asyncio.get_running_loop().create_task(self._pump(), name=f"hail-pump-{self.id}")
        # Return once the first sample is in: until then ``state`` and readiness know nothing.
        try:
            await self.wait_until(lambda s: self._tel is not None, max(0.0, timeout_s - (clock.now() - t0_s)))
        except TimeoutError as exc:
            raise LinkError(f"{self.id}: connected, but no telemetry within {timeout_s:g} s") from exc

    async def close(self) -> None:
        self._autonomy = False
        # Pending algorithm commands end in CommandCancelled, not a bare CancelledError.
        self._gate_epoch += 1
        self._gate_cause = (Reason.LINK_LOST, "vehicle closed")
        self._cancel_pending()
        self._signal_autonomy()
        for h in (self._watchdog, self._fence_guard):
            if h is not None:
                h.cancel()
        for task in list(self._background):
            task.cancel()
        if self._pump_task is not None:
            self._pump_task.cancel()
            await asyncio.gather(self._pump_task, return_exceptions=True)
            self._pump_task = None
        await self.driver.close()
        self._states.close()

    # -- state ---------------------------------------------------------------
    def _make_state(self, tel: Telemetry | None, now_s: float) -> State:
        if tel is None:
            return State(self.id, now_s, Vec3(math.nan, math.nan, math.nan), Vec3(), 0.0, False, False, False,
                         False, None, "", False, False, "no telemetry received", self._target, False, math.inf,
                         self.frame)
        age_s = now_s - tel.time_s
        reason, detail = readiness(tel, age_s, self.max_telemetry_age_s)
        return State(
            self.id, now_s, tel.position, tel.velocity, tel.yaw_deg, tel.armed, tel.in_air, tel.connected,
            tel.position_known, tel.battery_fraction, tel.mode, self._autonomy, reason is None, detail,
            self._target, reason is not Reason.LINK_LOST, age_s, self.frame,
        )

    def _telemetry_now(self) -> Telemetry | None:
        if self._samples and self._tel is not None and self._tel.connected:
            return self.driver.sample() or self._tel
        return self._tel

    @property
    def position(self) -> Vec3:
        """The position ``state`` would report, without building a whole State."""
        tel = self._telemetry_now()
        return tel.position if tel is not None else Vec3(math.nan, math.nan, math.nan)

    @property
    def state(self) -> State:
        tel, now_s = self._telemetry_now(), clock.now()
        c = self._state_cache  # algorithms read state several times per instant
        if c is not None and c[0] is tel and c[1] == now_s and c[2] is self._target and c[3] == self._autonomy:
            return c[4]
        state = self._make_state(tel, now_s)
        self._state_cache = (tel, now_s, self._target, self._autonomy, state)
        return state

    def states(self):
        """A stream of every state from now on (own queue per subscriber)."""
        return self._states.subscribe()

    def readiness(self) -> tuple[Reason | None, str]:
        tel = self._telemetry_now()
        age_s = clock.now() - tel.time_s if tel is not None else math.inf
        return readiness(tel, age_s, self.max_telemetry_age_s)

    @property
    def ready(self) -> bool:
        return self.readiness()[0] is None

    @property
    def autonomy(self) -> bool:
        return self._autonomy

    async def _pump(self) -> None:
        try:
            async for tel in self.driver.telemetry():
                self._on_telemetry(tel)
        except asyncio.CancelledError:
            raise
        except HailError as exc:
            self._emit("event", {"vehicle": self.id, "event": "telemetry_failed", "detail": str(exc)})
        # Upstream ended: the link is gone.
        last = self._tel
        if last is not None:
            self._tel = replace(last, connected=False)
        self._check_readiness()

    def _on_telemetry(self, tel: Telemetry) -> None:
        self._tel = tel
        if self._states.subscribers or self._emit is not _no_events:  # a State only for someone to see
            now_s = clock.now()
            state = self._make_state(tel, now_s)
            self._state_cache = (tel, now_s, self._target, self._autonomy, state)
            self._states.publish(state)
            self._emit("state", {"vehicle": self.id, "state": state})
        if not self._samples:
            if self._watchdog is not None:
                self._watchdog.cancel()
            self._watchdog = asyncio.get_running_loop().call_later(
                self.max_telemetry_age_s * 1.001, self._check_readiness
            )
        if self._autonomy:
            reason, detail = readiness(tel, clock.now() - tel.time_s, self.max_telemetry_age_s)
            if reason is not None:
                self._close_gate(reason, detail)

    def _check_readiness(self) -> None:
        reason, detail = self.readiness()
        if reason is not None and self._autonomy:
            self._close_gate(reason, detail)

    # -- the gate --------------------------------------------------------------
    def set_autonomy(self, on: bool) -> None:
        """Operator switch. On only when ready; off cancels pending algorithm commands and holds."""
        if not on:
            self._close_gate(Reason.NOT_AUTONOMOUS, "operator switched Autonomy Mode off")
            return
        reason, detail = self.readiness()
        if reason is not None:
            self._log_command("operator", "set_autonomy", False, reason, detail)
            raise CommandRejected(reason, detail, "set_autonomy")
        if not self._autonomy:
            self._autonomy = True
            self._emit("event", {"vehicle": self.id, "event": "autonomy_on", "detail": ""})
            self._signal_autonomy()

    def _signal_autonomy(self) -> None:
        if self._autonomy_changed is not None:
            self._autonomy_changed.set()
            self._autonomy_changed = None

    async def wait_autonomy(self, on: bool = True, timeout_s: float | None = None) -> None:
        async with clock.timeout(timeout_s):
            while self._autonomy != on:
                if self._autonomy_changed is None:
                    self._autonomy_changed = asyncio.Event()
                await self._autonomy_changed.wait()

    def _close_gate(self, cause: Reason, detail: str, hold: bool = True) -> None:
        if not self._autonomy:
            return
        self._autonomy = False
        self._gate_epoch += 1
        self._gate_cause = (cause, detail)
        self._emit("event", {"vehicle": self.id, "event": "autonomy_off", "detail": f"{cause.value}: {detail}"})
        if hold:  # scheduled first, so the hold is sent before any cancelled command resumes
            self._spawn(self._hold_quietly(f"gate closed: {detail}"))
        self._cancel_pending()
        self._signal_autonomy()

    def _cancel_pending(self) -> None:
        current = asyncio.current_task()
        for task in self._pending:
            if task is not current and not task.done():  # the current one notices the epoch change itself
                self._gate_cancelled.add(task)
                task.cancel()
        self._pending.clear()

    def _spawn(self, coro) -> None:
        task = asyncio.get_running_loop().create_task(coro)
        self._background.add(task)
        task.add_done_callback(self._background.discard)

    async def _hold_quietly(self, why: str) -> None:
        try:
            await self._dispatch("operator", "hold", self.driver.hold())
            self._target = None
        except HailError as exc:
            self._emit("event", {"vehicle": self.id, "event": "hold_failed", "detail": f"{why}; {exc}"})

    # -- dispatch ------------------------------------------------------------------
    def _log_command(self, path: str, command: str, accepted: bool, reason: Reason | None, detail: str,
                     args: dict | None = None) -> None:
        self.counts["accepted" if accepted else "rejected"] += 1
        self._emit("command", {"vehicle": self.id, "path": path, "command": command, "accepted": accepted,
                               "reason": reason.value if reason else None, "detail": detail, **(args or {})})

    def _reject(self, path: str, exc: CommandRejected, args: dict | None = None) -> CommandRejected:
        self._log_command(path, exc.command, False, exc.reason, exc.detail, args)
        return exc

    async def _dispatch(self, path: str, command: str, call: Awaitable, args: dict | None = None) -> None:
        """Send one driver call; translate failures at this boundary."""
        try:
            await call
        except CommandRejected as exc:
            exc.command = exc.command or command
            raise self._reject(path, exc, args) from None
        except LinkError as exc:
            raise self._reject(path, CommandRejected(Reason.LINK_LOST, str(exc), command), args) from exc
        except DriverError as exc:
            raise self._reject(path, CommandRejected(Reason.VEHICLE_REJECTED, str(exc), command), args) from exc
        except HailError:
            raise
        except Exception as exc:  # a driver bug: surface it, in our tree
            raise DriverError(f"{self.id}: driver '{self.driver.name}' failed in {command}: {exc!r}") from exc
        self._log_command(path, command, True, None, "", args)

    def _check_gate(self, command: str) -> None:
        if not self._autonomy:
            cause, why = self._gate_cause  # what closed the gate last: says why an algorithm is shut out
            detail = "Autonomy Mode is off" + (f" ({cause.value}: {why})" if cause is not Reason.NOT_AUTONOMOUS
                                               else f" ({why})" if why else "")
            raise CommandRejected(Reason.NOT_AUTONOMOUS, detail, command)
        reason, detail = self.readiness()
        if reason is not None:
            raise CommandRejected(reason, detail, command)

    def _check_capability(self, command: str, capability: str) -> None:
        if capability not in self.driver.capabilities:
            raise CommandRejected(Reason.UNSUPPORTED, f"driver '{self.driver.name}' cannot {capability}", command)

    async def _run_algorithm(self, command: str, build: Callable[[], tuple[Awaitable, dict]]):
        """Gate, checks and bounds, then the driver call as a cancellable pending command."""
        try:
            self._check_gate(command)
            call, args = build()
        except CommandRejected as exc:
            raise self._reject("algorithm", exc) from None
        return await self._pending_call(command, self._dispatch("algorithm", command, call, args))

    async def _pending_call(self, command: str, coro: Awaitable):
        """Await ``coro`` in the calling task, registered as pending: closing the gate
        cancels that task and this turns the cancellation into ``CommandCancelled``.
        (No extra task per command: this sits on every algorithm command's path.)"""
        task = asyncio.current_task()
        assert task is not None
        epoch = self._gate_epoch
        self._pending.add(task)
        try:
            result = await coro
        except asyncio.CancelledError:
            if task in self._gate_cancelled:
                self._gate_cancelled.discard(task)
                if task.uncancel() == 0:  # nobody else wants this task cancelled
                    cause, detail = self._gate_cause
                    raise CommandCancelled(detail, command, cause) from None
            raise
        finally:
            self._pending.discard(task)
        if self._gate_epoch != epoch:  # the gate closed while the call ran without suspending
            cause, detail = self._gate_cause
            raise CommandCancelled(detail, command, cause)
        return result

    # -- command builders (checks + bounds; shared by both paths) -------------------
    def _build_goto(self, point, speed_m_s) -> tuple[Awaitable, dict]:
        target = as_vec3(point, "point", "goto")
        if speed_m_s is None:
            speed_m_s = self.bounds.limits.max_speed_m_s
            if not math.isfinite(speed_m_s):
                raise CommandRejected(Reason.INVALID, "speed_m_s is required when no speed limit is set", "goto")
        speed = as_positive(speed_m_s, "speed_m_s", "goto")
        self._check_capability("goto", "goto")
        # the position a State would report, without building the whole State
        here = self._telemetry_now().position if self._tel is not None and self._tel.position_known else None
        target, speed = self.bounds.check_goto(here, target, speed)
        return self._goto_call(target, speed), {"target": list(target), "speed_m_s": speed}

    async def _goto_call(self, target: Vec3, speed: float) -> None:
        self._cancel_fence_guard()
        await self.driver.goto(target, speed)
        self._target = target

    def _build_velocity(self, velocity) -> tuple[Awaitable, dict]:
        v = as_vec3(velocity, "velocity", "set_velocity")
        self._check_capability("set_velocity", "velocity")
        v = self.bounds.check_velocity(v)
        return self._velocity_call(v), {"velocity": list(v)}

    async def _velocity_call(self, v: Vec3) -> None:
        self._cancel_fence_guard()
        await self.driver.set_velocity(v)
        self._target = None
        fence = self.bounds.geofence
        if fence is not None and v.norm() > 0:
            # Dead-reckon from the last sample: periodic telemetry can be up to a period old.
            s = self.state
            here = s.position + s.velocity.scale(s.age_s) if s.age_s > 0 else s.position
            inside_s = fence.exit_time_s(here, v)
            if math.isfinite(inside_s):
                lead_s = FENCE_GUARD_LEAD_S + 0.5 * self.driver.stopping_time_s(v.norm())  # room to brake
                delay = max(0.0, inside_s - lead_s)
                self._fence_guard = asyncio.get_running_loop().call_later(delay, self._on_fence_guard)

    def _cancel_fence_guard(self) -> None:
        if self._fence_guard is not None:
            self._fence_guard.cancel()
            self._fence_guard = None

    def _on_fence_guard(self) -> None:
        self._fence_guard = None
        self._emit("event", {"vehicle": self.id, "event": "fence_guard_hold",
                             "detail": "velocity command would leave the geofence"})
        self._spawn(self._hold_quietly("fence guard"))

    def _build_hold(self) -> tuple[Awaitable, dict]:
        self._check_capability("hold", "hold")
        return self._hold_call(), {}

    async def _hold_call(self) -> None:
        self._cancel_fence_guard()
        await self.driver.hold()
        self._target = None

    def _build_takeoff(self, altitude_m) -> tuple[Awaitable, dict]:
        alt = as_positive(altitude_m, "altitude_m", "takeoff")
        self._check_capability("takeoff", "takeoff")
        fence = self.bounds.geofence
        if fence is not None and not fence.altitude_min_m <= alt <= fence.altitude_max_m:
            raise CommandRejected(Reason.OUT_OF_BOUNDS, f"altitude {alt:g} m outside the geofence band "
                                  f"[{fence.altitude_min_m:g}, {fence.altitude_max_m:g}] m", "takeoff")
        return self._takeoff_call(alt), {"altitude_m": alt}

    async def _takeoff_call(self, alt: float) -> None:
        self._cancel_fence_guard()  # a climb supersedes the velocity command the guard was for
        await self.driver.takeoff(alt)

    def _build_land(self) -> tuple[Awaitable, dict]:
        self._check_capability("land", "land")
        return self._land_call(), {}

    async def _land_call(self) -> None:
        self._cancel_fence_guard()
        await self.driver.land()
        self._target = None

    # -- operator path -------------------------------------------------------------
    async def _operator(self, command: str, build: Callable[[], tuple[Awaitable, dict]], takeover: bool = True):
        try:
            call, args = build()
        except CommandRejected as exc:
            raise self._reject("operator", exc) from None
        took_over = takeover and self._autonomy
        if takeover:
            # No hold of its own: it would land after, and cancel, the operator's command.
            self._close_gate(Reason.NOT_AUTONOMOUS, f"operator command {command}", hold=False)
        try:
            await self._dispatch("operator", command, call, args)
        except HailError:
            if took_over:  # the operator's command failed: leave the vehicle holding, as a closed gate does
                self._spawn(self._hold_quietly(f"operator command {command} failed"))
            raise

    async def arm(self) -> None:
        def build():
            self._check_capability("arm", "arm")
            return self.driver.arm(), {}

        await self._operator("arm", build, takeover=False)

    async def takeoff(self, altitude_m: float) -> None:
        await self._operator("takeoff", lambda: self._build_takeoff(altitude_m))

    async def land(self) -> None:
        await self._operator("land", self._build_land)

    async def goto(self, point, speed_m_s: float | None = None) -> Command:
        await self._operator("goto", lambda: self._build_goto(point, speed_m_s))
        return Command(self, "goto", self._target, clock.now())

    async def set_velocity(self, velocity) -> None:
        await self._operator("set_velocity", lambda: self._build_velocity(velocity))

    async def hold(self) -> None:
        await self._operator("hold", self._build_hold)

    # -- arrival -------------------------------------------------------------------
    async def wait_until(self, predicate: Callable[[State], bool], timeout_s: float | None = None) -> State:
        """The first state (current or future) for which ``predicate`` holds."""
        sub = self._states.subscribe()
        try:
            async with clock.timeout(timeout_s):
                s = self.state
                if predicate(s):
                    return s
                async for s in sub:
                    if predicate(s):
                        return s
            raise LinkError(f"{self.id}: telemetry ended")
        finally:
            sub.close()

    async def arrived(self, target=None, tolerance_m: float = 0.5, timeout_s: float | None = None) -> State:
        goal = as_vec3(target, "target", "arrived") if target is not None else self._target
        if goal is None:
            raise CommandRejected(Reason.INVALID, "no target to arrive at", "arrived")
        try:
            return await self.wait_until(lambda s: s.position.dist(goal) <= tolerance_m, timeout_s)
        except TimeoutError:
            raise ArrivalTimeout(f"{self.id} did not reach {tuple(round(c, 2) for c in goal)} "
                                 f"within {timeout_s:g} s") from None
