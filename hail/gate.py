"""The autonomy gate of one vehicle: may the algorithm's commands reach it right now?

Autonomy Mode is on or off, with the cause of its last closing (the operator, a
lost link, readiness lost). It opens only when the vehicle is ready. Closing it
bumps its epoch and cancels every pending algorithm command (a command in flight,
an arrival wait) with ``CommandCancelled`` naming the cause; what the vehicle does
next (hold) is the vehicle's business, not the gate's.
"""

from __future__ import annotations

import asyncio
from typing import Awaitable, Callable, TypeVar

from . import clock
from .cancellation import Canceller
from .commands import as_timeout
from .errors import AutonomyTimeout, CommandCancelled, CommandRejected, Reason
from .types import Telemetry
from .vloop import current_task

T = TypeVar("T")


def readiness(tel: Telemetry | None, age_s: float, max_age_s: float) -> tuple[Reason | None, str]:
    """``(None, "")`` when ready, else the reason code and a human-readable detail.

    Ready means connected, armed, airborne, position known and telemetry fresher
    than ``max_age_s``. Link problems come first: they make the rest unknowable.
    """
    if tel is None:
        return Reason.LINK_LOST, "no telemetry received"
    if not tel.connected:
        return Reason.LINK_LOST, "vehicle disconnected"
    if age_s > max_age_s:
        return Reason.LINK_LOST, f"telemetry {age_s:.2f} s old (limit {max_age_s:g} s)"
    if not tel.position_known:
        return Reason.NOT_READY, "position unknown"
    if not tel.armed:
        return Reason.NOT_READY, "not armed"
    if not tel.in_air:
        return Reason.NOT_READY, "not airborne"
    return None, ""


class HoldOff:
    """Debounce of the NOT_READY flags: a flag must stay bad for ``hold_off_s`` before it counts.

    A link problem counts at once (the staleness rule has its own age limit); a flag that
    flips back to good within the hold-off changes nothing.
    """

    __slots__ = ("hold_off_s", "_since_s")

    def __init__(self, hold_off_s: float):
        self.hold_off_s = hold_off_s
        self._since_s: float | None = None  # when the current run of NOT_READY samples began

    def verdict(self, reason: Reason | None, now_s: float) -> float | None:
        """None: act on ``reason`` now (ready, or a link problem, or bad long enough);
        else the seconds left before a NOT_READY ``reason`` counts."""
        if reason is not Reason.NOT_READY:
            self._since_s = None
            return None
        if self._since_s is None:
            self._since_s = now_s
        left_s = self._since_s + self.hold_off_s - now_s
        return left_s if left_s > 0 else None

    def reset(self) -> None:
        self._since_s = None


class Gate:
    def __init__(self, canceller: Canceller, on_change: Callable[[bool, Reason | None, str], None]):
        self._canceller = canceller
        self._on_change = on_change  # (on, cause, detail): for the event stream
        self.on = False
        self.epoch = 0  # bumped whenever the gate closes
        self.cause: tuple[Reason, str] = (Reason.NOT_AUTONOMOUS, "")
        self._pending: set[asyncio.Task] = set()  # tasks awaiting an algorithm command or an arrival
        self._changed: asyncio.Event | None = None

    def open(self) -> None:
        """Switch Autonomy Mode on (the caller has checked readiness)."""
        if not self.on:
            self.on = True
            self._on_change(True, None, "")
            self._signal()

    def close(self, cause: Reason, detail: str) -> bool:
        """Switch Autonomy Mode off and cancel what is pending; False if it was already off."""
        if not self.on:
            return False
        self.on = False
        self.epoch += 1
        self.cause = (cause, detail)
        self._on_change(False, cause, detail)
        self.cancel_pending()
        self._signal()
        return True

    def shut(self, cause: Reason, detail: str) -> None:
        """Closed for good (the vehicle is closing): pending commands end with ``cause`` even if it was off."""
        self.on = False
        self.epoch += 1
        self.cause = (cause, detail)
        self.cancel_pending()
        self._signal()

    def refusal(self, command: str) -> CommandRejected | None:
        """Why an algorithm command may not pass while the gate is off (None when it is on)."""
        if self.on:
            return None
        cause, why = self.cause  # what closed the gate last: says why an algorithm is shut out
        detail = "Autonomy Mode is off" + (f" ({cause.value}: {why})" if cause is not Reason.NOT_AUTONOMOUS
                                           else f" ({why})" if why else "")
        return CommandRejected(Reason.NOT_AUTONOMOUS, detail, command)

    def cancel_pending(self) -> None:
        current = current_task()
        cause, detail = self.cause
        for task in self._pending:
            if task is not current:  # the current one notices the epoch change itself
                self._canceller.cancel(task, cause, detail)
        self._pending.clear()

    async def pending(self, command: str, awaitable: Awaitable[T]) -> T:
        """Await ``awaitable`` in the calling task as a pending algorithm command: closing the
        gate cancels it with ``CommandCancelled``. (No extra task per command: this sits on
        every algorithm command's path.)"""
        task = current_task()
        assert task is not None
        epoch = self.epoch
        self._pending.add(task)
        canceller = self._canceller
        try:
            # ``Canceller.guard`` inline (one coroutine less on every algorithm command)
            try:
                result = await awaitable
            except asyncio.CancelledError:
                why = canceller.claim(task)
                if why is None:
                    raise
                raise CommandCancelled(why[1], command, why[0]) from None
            if canceller._why and task in canceller._why:  # cancelled, but the awaitable swallowed it
                del canceller._why[task]
                task.uncancel()
        finally:
            self._pending.discard(task)
        if self.epoch != epoch:  # the gate closed while the call ran without suspending
            cause, detail = self.cause
            raise CommandCancelled(detail, command, cause)
        return result

    def _signal(self) -> None:
        if self._changed is not None:
            self._changed.set()
            self._changed = None

    async def wait(self, on: bool = True, timeout_s: float | None = None) -> None:
        """Return once Autonomy Mode is ``on``; ``AutonomyTimeout`` after ``timeout_s``."""
        timeout_s = as_timeout(timeout_s, "timeout_s", "wait_autonomous")
        try:
            async with clock.timeout(timeout_s):
                while self.on != on:
                    if self._changed is None:
                        self._changed = asyncio.Event()
                    await self._changed.wait()
        except TimeoutError:
            state = "on" if on else "off"
            raise AutonomyTimeout(f"Autonomy Mode not {state} within {timeout_s:g} s") from None
