"""One vehicle as the runner and the operator see it: its driver, its state,
the autonomy gate, the bounds, and the two command paths.

The *algorithm path* (``vehicle.agent``) passes the gate: Autonomy Mode on and
the vehicle ready, then argument checks, then the bounds, then the driver. The
*operator path* (methods of ``Vehicle``) skips the gate but not the checks or
bounds; an operator motion command takes over, switching Autonomy Mode off.
Closing the gate (operator switch, or readiness lost) cancels the algorithm's
pending commands with ``CommandCancelled`` and leaves the vehicle holding.
Whatever the path, the vehicle carries out one command at a time and the latest
wins (``hail.slot``): the gate's hold reaches the driver only after a cancelled
command has unwound.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import replace
from typing import Awaitable, Callable

from . import clock
from .agent import Command, MobilityAgent
from .bounds import Bounds
from .cancellation import Canceller
from .commands import as_positive, as_timeout, as_vec3
from .driver import Driver
from .errors import (ArrivalTimeout, CommandCancelled, CommandRejected, DriverError, HailError, LinkError, Reason,
                     WaitTimeout)
from .fence_guard import FenceGuard
from .gate import Gate, HoldOff, readiness
from .orders import Order, Orders
from .safety_monitor import SafetyMonitor, SafetySettings
from .slot import CommandSlot
from .streams import Broadcast
from .types import State, Telemetry, Vec3, fast_constructor
from .vloop import arm_expiry, running_loop

EventSink = Callable[[str, dict], None]
CONNECT_GRACE_S = 1.0


# arrived()'s default tolerances: a GPS estimate jitters by centimetres horizontally and wanders
# by tenths of a metre vertically about where the autopilot holds.
ARRIVAL_HORIZONTAL_M = 0.5
ARRIVAL_VERTICAL_M = 0.5


def _no_events(kind: str, record: dict) -> None:
    pass


_state_init = fast_constructor(State)


class Vehicle:
    def __init__(
        self,
        driver: Driver,
        frame=None,
        bounds: Bounds = Bounds(),
        max_telemetry_age_s: float = 1.0,
        on_event: EventSink | None = None,
        readiness_hold_off_s: float = 0.5,
        safety: SafetySettings | None = None,
    ):
        self.driver = driver
        self.id = driver.vehicle_id
        self.frame = frame
        self.bounds = bounds
        self.max_telemetry_age_s = max_telemetry_age_s
        self._emit = on_event or _no_events
        # An event stream says whether anyone listens; a plain callback always does.
        self._listening = getattr(on_event, "listening", None) or (lambda: on_event is not None)
        self._tel: Telemetry | None = None
        self.target: Vec3 | None = None  # the accepted goto's target
        self.layer_m: float | None = None  # the altitude (local z) the launch gave it: where it flies
        self._canceller = Canceller()
        self.gate = Gate(self._canceller, self._gate_changed)
        self._hold_off = HoldOff(readiness_hold_off_s)  # one flip of a health flag does not close the gate
        self._hold_off_timer: asyncio.TimerHandle | None = None
        self._slot = CommandSlot(self._canceller)
        self.orders = Orders(self)
        self.fence_guard = FenceGuard(self)
        self._background: set[asyncio.Task] = set()  # safety holds; awaited at close
        self._states: Broadcast[State] = Broadcast()
        self._waiters: list[tuple[Callable, asyncio.Future, bool]] = []  # _wait's (predicate, future, on_position)
        self._pump_task: asyncio.Task | None = None
        self._watchdog: asyncio.TimerHandle | None = None  # the staleness check, due at _stale_at
        self._stale_at = math.inf  # loop time at which the latest sample is too old
        self._samples = False  # does the driver compute exact state on demand?
        self._state_cache: tuple | None = None  # (telemetry, time, target, autonomy, State)
        self._readiness_cache: tuple | None = None  # (telemetry, time, max age, verdict)
        self.counts = {"accepted": 0, "rejected": 0, "cancelled": 0}
        self.last_motion: str | None = None  # the latest motion command that reached the driver
        self.last_motion_args: dict = {}  # and its arguments (a takeoff's altitude_m)
        # Bounds on telemetry (hail.safety_monitor); None when the configuration turns it off.
        self.safety_monitor = SafetyMonitor(self, safety) if safety is not None and safety.enabled else None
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
        # Pending algorithm commands end in CommandCancelled, not a bare CancelledError.
        if self.safety_monitor is not None:
            await self.safety_monitor.stop()
        self.gate.shut(Reason.LINK_LOST, "vehicle closed")
        if self._watchdog is not None:
            self._watchdog.cancel()
        if self._hold_off_timer is not None:
            self._hold_off_timer.cancel()
        self.fence_guard.cancel()
        for task in self._background:
            task.cancel()
        await asyncio.gather(*self._background, return_exceptions=True)
        if self._pump_task is not None:
            self._pump_task.cancel()
            await asyncio.gather(self._pump_task, return_exceptions=True)
            self._pump_task = None
        await self.driver.close()
        self._states.close()
        self._wake_waiters(None)

    # -- state ---------------------------------------------------------------
    def _make_state(self, tel: Telemetry | None, now_s: float) -> State:
        autonomy = self.gate.on
        if tel is None:
            return State(self.id, now_s, Vec3(math.nan, math.nan, math.nan), Vec3(), 0.0, False, False, False,
                         False, None, "", autonomy, False, "no telemetry received", self.target, False, math.inf,
                         self.frame)
        age_s = now_s - tel.time_s
        reason, detail = self._readiness_of(tel, now_s)
        return _state_init(
            self.id, now_s, tel.position, tel.velocity, tel.yaw_deg, tel.armed, tel.in_air, tel.connected,
            tel.position_known, tel.battery_fraction, tel.mode, autonomy, reason is None, detail,
            self.target, reason is not Reason.LINK_LOST, age_s, self.frame,
        )

    def _cached_state(self, tel: Telemetry, now_s: float) -> State:
        """The State of sample ``tel`` at ``now_s``, kept as what ``state`` returns at this instant."""
        state = self._make_state(tel, now_s)
        self._state_cache = (tel, now_s, self.target, self.gate.on, state)
        return state

    def _telemetry_now(self) -> Telemetry | None:
        if self._samples and self._tel is not None and self._tel.connected:
            return self.driver.sample() or self._tel
        return self._tel

    @property
    def position(self) -> Vec3:
        """The position ``state`` would report, without building a whole State."""
        tel = self._telemetry_now()
        return tel.position if tel is not None else Vec3(math.nan, math.nan, math.nan)

    def known_position(self) -> Vec3 | None:
        """The current position, or None while it is unknown (what the bounds check a path from)."""
        tel = self._telemetry_now() if self._tel is not None and self._tel.position_known else None
        return tel.position if tel is not None else None

    @property
    def telemetry(self) -> Telemetry | None:
        """The latest sample the driver reported (None before the first)."""
        return self._tel

    @property
    def state(self) -> State:
        tel, now_s = self._telemetry_now(), clock.now()
        c = self._state_cache  # algorithms read state several times per instant
        if c is not None and c[0] is tel and c[1] == now_s and c[2] is self.target and c[3] == self.gate.on:
            return c[4]
        return self._cached_state(tel, now_s)

    def states(self):
        """A stream of every state from now on (own queue per subscriber)."""
        return self._states.subscribe()

    def readiness(self) -> tuple[Reason | None, str]:
        tel = self._telemetry_now()
        if tel is None:
            return readiness(None, math.inf, self.max_telemetry_age_s)
        return self._readiness_of(tel, clock.now())

    def _readiness_of(self, tel: Telemetry, now_s: float) -> tuple[Reason | None, str]:
        """``gate.readiness`` of ``tel`` at ``now_s``, computed once per sample and instant (the
        gate, the state and the command checks all ask for it, several times a command)."""
        c = self._readiness_cache
        max_age_s = self.max_telemetry_age_s
        if c is not None and c[0] is tel and c[1] == now_s and c[2] == max_age_s:
            return c[3]
        verdict = readiness(tel, now_s - tel.time_s, max_age_s)
        self._readiness_cache = (tel, now_s, max_age_s, verdict)
        return verdict

    @property
    def ready(self) -> bool:
        return self.readiness()[0] is None

    @property
    def autonomy(self) -> bool:
        return self.gate.on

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
        now_s = clock.now()
        listening = self._listening()
        state = None
        if self._states._subs or listening:  # a State only for someone to see
            state = self._cached_state(tel, now_s)
            self._states.publish(state)
            if listening:
                self._emit("state", {"vehicle": self.id, "state": state})
        if self._waiters:  # (those that look at the position only build no State for a sample that fails them)
            self._wake_waiters(tel, now_s, state)
        if not self._samples:
            # The staleness check is due max age after the latest sample. One timer serves a stream of
            # samples: it moves the deadline along when it fires early (no timer made and cancelled
            # per sample), and checks at the same instant the latest sample's own timer would have.
            loop = running_loop()
            self._stale_at = loop.time() + self.max_telemetry_age_s * 1.001
            if self._watchdog is None:
                self._watchdog = loop.call_at(self._stale_at, self._on_watchdog)
        if self.gate.on:
            reason, detail = self._readiness_of(tel, now_s)
            if reason is None and self._hold_off_timer is None:
                self._hold_off.reset()  # what _judge does for a ready vehicle with no hold-off running
            else:
                self._judge(reason, detail)
        if self.safety_monitor is not None:
            self.safety_monitor.on_sample(tel)

    def _on_watchdog(self) -> None:
        if self._stale_at > self._watchdog.when():  # a newer sample came in: its deadline, not this one
            self._watchdog = running_loop().call_at(self._stale_at, self._on_watchdog)
            return
        self._watchdog = None
        self._check_readiness()

    def _check_readiness(self) -> None:
        if self.gate.on:
            self._judge(*self.readiness())

    def _judge(self, reason: Reason | None, detail: str) -> None:
        """Close the gate for ``reason``, unless it is a NOT_READY flag still within its hold-off:
        then look again when the hold-off ends."""
        if self._hold_off_timer is not None:
            self._hold_off_timer.cancel()
            self._hold_off_timer = None
        left_s = self._hold_off.verdict(reason, clock.now())
        if left_s is not None:
            self._hold_off_timer = running_loop().call_later(left_s, self._check_readiness)
        elif reason is not None:
            self._close_gate(reason, detail)

    # -- the gate --------------------------------------------------------------
    def set_autonomy(self, on: bool) -> None:
        """Operator switch. On only when ready; off cancels pending algorithm commands and holds.
        Either way the operator takes over from a safety recovery."""
        recovering = self.safety_monitor is not None and self.safety_monitor.operator_took_over()
        if not on:
            if recovering and not self.gate.on:  # the recovery's motion stops here, as a closing gate's would
                self._hold_in_background("operator switched Autonomy Mode off during a safety recovery")
            self._close_gate(Reason.NOT_AUTONOMOUS, "operator switched Autonomy Mode off")
            return
        reason, detail = self.readiness()
        if reason is not None:
            self._log_command("operator", "set_autonomy", False, reason, detail)
            raise CommandRejected(reason, detail, "set_autonomy")
        self._hold_off.reset()
        self.gate.open()

    def resume_autonomy(self) -> None:
        """Autonomy Mode back on after a safety recovery (the caller has checked readiness)."""
        self._hold_off.reset()
        self.gate.open()

    def end_autonomy(self, detail: str) -> None:
        """Switch Autonomy Mode off without a hold of the gate's own: for a caller whose next
        command (a hold, a land) is what the vehicle should do."""
        self._close_gate(Reason.NOT_AUTONOMOUS, detail, hold=False)

    async def wait_autonomy(self, on: bool = True, timeout_s: float | None = None) -> None:
        await self.gate.wait(on, timeout_s)

    def _gate_changed(self, on: bool, cause: Reason | None, detail: str) -> None:
        self._emit("event", {"vehicle": self.id, "event": "autonomy_on" if on else "autonomy_off",
                             "detail": f"{cause.value}: {detail}" if cause is not None else ""})

    def _close_gate(self, cause: Reason, detail: str, hold: bool = True) -> None:
        if not self.gate.on:
            return
        self._hold_off.reset()
        if hold:  # first, so that the hold goes out before cancelled algorithm code resumes
            self._hold_in_background(f"gate closed: {detail}", cancel_running=False)
        self.gate.close(cause, detail)  # cancels the pending commands, with the gate's cause

    def safety_hold(self, event: str, detail: str) -> None:
        """Hold now on the SDK's own initiative (the fence guard), logged as ``event``."""
        self._emit("event", {"vehicle": self.id, "event": event, "detail": detail})
        self._hold_in_background(event)

    def _hold_in_background(self, why: str, cancel_running: bool = True) -> None:
        if "hold" not in self.driver.capabilities:
            self._emit("event", {"vehicle": self.id, "event": "hold_failed",
                                 "detail": f"{why}; driver '{self.driver.name}' cannot hold"})
            return
        # The ticket is taken now, so that a command the caller sends next (a land) comes after it.
        ticket = self._slot.take("hold", cancel_running=cancel_running)
        task = asyncio.get_running_loop().create_task(self._hold_quietly(ticket, why), name=f"hail-hold-{self.id}")
        self._background.add(task)
        task.add_done_callback(self._background.discard)
        task.add_done_callback(lambda _: self._slot.release(ticket))  # if it ended before its turn

    async def _hold_quietly(self, ticket: int, why: str) -> None:
        try:
            await self._dispatch("operator", self.orders.hold(), ticket)
        except CommandCancelled:
            pass  # a newer command took over: it decides what the vehicle does
        except HailError as exc:
            self._emit("event", {"vehicle": self.id, "event": "hold_failed", "detail": f"{why}; {exc}"})

    # -- dispatch ------------------------------------------------------------------
    def _log_command(self, path: str, command: str, accepted: bool, reason: Reason | None, detail: str,
                     args: dict | None = None) -> None:
        self.counts["accepted" if accepted else "cancelled" if reason is Reason.CANCELLED else "rejected"] += 1
        if self._listening():  # the record only for someone to see
            self._emit("command", {"vehicle": self.id, "path": path, "command": command, "accepted": accepted,
                                   "reason": reason.value if reason else None, "detail": detail, **(args or {})})

    def _reject(self, path: str, exc: CommandRejected, args: dict | None = None) -> CommandRejected:
        if not getattr(exc, "_logged", False):  # once, whichever layer sees it first
            self._log_command(path, exc.command, False, exc.reason, exc.detail, args)
            exc._logged = True
        return exc

    async def _dispatch(self, path: str, order: Order, ticket: int | None = None, guarded: bool = False) -> None:
        """Carry out one order in its turn; translate failures at this boundary. (``guarded``: the
        caller turns our cancellations into ``CommandCancelled`` already.)"""
        command = order.command
        if ticket is None:
            ticket = self._slot.take(command, order.motion)
        slot = self._slot
        try:
            if slot.enter_now(ticket, command, order.motion):  # its turn already: no coroutine for the wait
                try:
                    await (order.call if guarded else self._canceller.guard(command, order.call))
                finally:
                    slot.leave()
            else:
                turn = slot.run(ticket, command, order.call, order.motion)
                await (turn if guarded else self._canceller.guard(command, turn))
        except CommandRejected as exc:
            exc.command = exc.command or command
            raise self._reject(path, exc, order.args) from None
        except LinkError as exc:
            raise self._reject(path, CommandRejected(Reason.LINK_LOST, str(exc), command), order.args) from exc
        except DriverError as exc:
            raise self._reject(path, CommandRejected(Reason.VEHICLE_REJECTED, str(exc), command),
                               order.args) from exc
        except (HailError, asyncio.CancelledError):
            raise
        except Exception as exc:  # a driver bug: surface it, in our tree
            raise DriverError(f"{self.id}: driver '{self.driver.name}' failed in {command}: {exc!r}") from exc
        if order.motion:
            self.last_motion, self.last_motion_args = command, order.args
        self._log_command(path, command, True, None, "", order.args)

    async def run_algorithm(self, command: str, build: Callable[..., Order], *args) -> None:
        """The algorithm path: gate, checks and bounds, then the order ``build(*args)`` as a pending command."""
        try:
            if not self.gate.on:
                raise self.gate.refusal(command)
            reason, detail = self.readiness()
            if reason is not None:
                raise CommandRejected(reason, detail, command)
            order = build(*args)
        except CommandRejected as exc:
            raise self._reject("algorithm", exc) from None
        try:
            await self.gate.pending(command, self._dispatch("algorithm", order, guarded=True))
        except CommandCancelled as exc:
            raise self._reject("algorithm", exc, order.args) from None

    # -- operator path -------------------------------------------------------------
    async def _operator(self, build: Callable[[], Order], takeover: bool = True) -> None:
        try:
            order = build()
        except CommandRejected as exc:
            raise self._reject("operator", exc) from None
        took_over = takeover and self.gate.on
        if takeover and self.safety_monitor is not None:
            self.safety_monitor.operator_took_over()
        if takeover:
            # No hold of its own: the operator's command is what the vehicle does next.
            self._close_gate(Reason.NOT_AUTONOMOUS, f"operator command {order.command}", hold=False)
        try:
            await self._dispatch("operator", order)
        except CommandCancelled:
            raise  # superseded: the newer command decides
        except HailError:
            if took_over:  # the operator's command failed: leave the vehicle holding, as a closed gate does
                self._hold_in_background(f"operator command {order.command} failed")
            raise

    async def safety_command(self, build: Callable[[], Order]) -> None:
        """The safety monitor's path: ungated like the operator's, checked like every command, logged
        as ``safety``; the gate stays as the monitor left it."""
        try:
            order = build()
        except CommandRejected as exc:
            raise self._reject("safety", exc) from None
        await self._dispatch("safety", order)

    async def arm(self) -> None:
        await self._operator(self.orders.arm, takeover=False)

    async def takeoff(self, altitude_m: float) -> None:
        await self._operator(lambda: self.orders.takeoff(altitude_m))

    async def land(self) -> None:
        await self._operator(self.orders.land)

    async def goto(self, point, speed_m_s: float | None = None) -> Command:
        await self._operator(lambda: self.orders.goto(point, speed_m_s))
        return Command(self.agent, "goto", self.target, clock.now())

    async def set_velocity(self, velocity) -> None:
        await self._operator(lambda: self.orders.set_velocity(velocity))

    async def hold(self) -> None:
        await self._operator(self.orders.hold)

    # -- waiting -------------------------------------------------------------------
    async def wait_until(self, predicate: Callable[[State], bool], timeout_s: float | None = None) -> State:
        """The first state (current or future) for which ``predicate`` holds; ``WaitTimeout`` after
        ``timeout_s``, ``LinkError`` if telemetry ends first.

        One future and one deadline timer (this sits on every arrival): the predicate is tried on
        each state as it is published, and the waiting task wakes once, with the state that holds.
        The deadline is scheduled exactly as ``asyncio.timeout`` would (the same instant, call_soon
        when already due) and wins a tie with a matching state, as it would."""
        return await self._wait(predicate, as_timeout(timeout_s, "seconds", "timeout"), False)

    async def _wait(self, predicate: Callable, limit_s: float | None, on_position: bool,
                    too_late: Callable[[], WaitTimeout] | None = None) -> State:
        """``wait_until``; with ``on_position`` the predicate is tried on the position alone, and a State
        is built only for the sample that satisfies it (an arrival wait sees every sample). At the
        deadline it raises ``too_late()`` (default: ``WaitTimeout``)."""
        loop = running_loop()
        fut = loop.create_future()
        expired: list[bool] = []
        timer = arm_expiry(loop, limit_s, fut, expired)
        try:
            if on_position:
                if predicate(self.position):
                    return self.state
            else:
                s = self.state
                if predicate(s):
                    return s
            if self._states.closed:
                raise LinkError(f"{self.id}: telemetry ended")
            waiter = (predicate, fut, on_position)
            self._waiters.append(waiter)
            try:
                s = await fut
            finally:
                self._waiters.remove(waiter)
            if expired:
                raise too_late() if too_late is not None else WaitTimeout(f"timed out after {limit_s:g} s")
            if s is None:
                raise LinkError(f"{self.id}: telemetry ended")
            return s
        finally:
            if timer is not None and not expired:
                timer.cancel()

    def _wake_waiters(self, tel: Telemetry | None, now_s: float = 0.0, state: State | None = None) -> None:
        """Each waiter whose predicate the sample ``tel`` (its State: ``state``, built here if None and
        needed) satisfies wakes with that State; ``tel`` None: telemetry ended, every waiter wakes with None."""
        for predicate, fut, on_position in tuple(self._waiters):
            if fut.done():
                continue
            if tel is None:
                fut.set_result(None)
                continue
            try:
                if on_position:
                    if predicate(tel.position):
                        if state is None:
                            state = self._cached_state(tel, now_s)
                        fut.set_result(state)
                else:
                    if state is None:
                        state = self._cached_state(tel, now_s)
                    if predicate(state):
                        fut.set_result(state)
            except Exception as exc:  # the waiting task raises it, as if it had tried the state itself
                fut.set_exception(exc)

    async def arrived(self, target=None, tolerance_m: float | None = None, timeout_s: float | None = None, *,
                      horizontal_m: float | None = None, vertical_m: float | None = None) -> State:
        """Within ``horizontal_m`` of ``target`` horizontally and ``vertical_m`` vertically; ``tolerance_m``
        sets both. The defaults allow for a GPS altitude estimate that wanders by tenths of a metre."""
        goal = as_vec3(target, "target", "arrived") if target is not None else self.target
        return await self.arrival(goal, tolerance_m, timeout_s, horizontal_m, vertical_m)

    def arrival(self, goal: Vec3 | None, tolerance_m: float | None, timeout_s: float | None,
                horizontal_m: float | None, vertical_m: float | None) -> Awaitable[State]:
        """``arrived`` at a ``goal`` already checked (an accepted goto's target): the tolerances are
        checked now, and the wait is returned to be awaited (one coroutine less on every leg)."""
        if tolerance_m is not None:
            h_m = v_m = _tolerance(tolerance_m, "tolerance_m")
        else:
            h_m = v_m = None
        h_m = (ARRIVAL_HORIZONTAL_M if h_m is None else h_m) if horizontal_m is None \
            else _tolerance(horizontal_m, "horizontal_m")
        v_m = (ARRIVAL_VERTICAL_M if v_m is None else v_m) if vertical_m is None \
            else _tolerance(vertical_m, "vertical_m")
        timeout_s = as_timeout(timeout_s, "timeout_s", "arrived")
        if goal is None:
            raise CommandRejected(Reason.INVALID, "no target to arrive at", "arrived")
        h2_m2 = h_m * h_m
        gx, gy, gz = goal

        def there(p: Vec3) -> bool:
            dx, dy = p.x - gx, p.y - gy
            return dx * dx + dy * dy <= h2_m2 and abs(p.z - gz) <= v_m

        def too_late() -> ArrivalTimeout:
            return ArrivalTimeout(f"{self.id} did not reach {tuple(round(c, 2) for c in goal)} "
                                  f"within {timeout_s:g} s")

        return self._wait(there, timeout_s, True, too_late)


def _tolerance(value, name: str) -> float:
    return as_positive(value, name, "arrived", allow_zero=True)
