"""One command at a time per vehicle; the latest wins.

A command takes a ticket the moment it is issued (synchronously, in issue order,
even when it runs in a task started later, like the hold a closing gate sends).
Tickets run one after the other in ticket order. A *motion* command (goto,
velocity, hold, takeoff, land) supersedes the motion command in flight, which is
cancelled, and any motion command still waiting, which is dropped. It reaches the
driver only once the cancelled one has unwound, so a cancelled command's late
effect can never land after the command that replaced it. A non-motion command
(arm) waits its turn and supersedes nothing.
"""

from __future__ import annotations

import asyncio
from typing import Awaitable, TypeVar

from .cancellation import Canceller
from .errors import CommandCancelled, Reason
from .vloop import current_task

T = TypeVar("T")


class CommandSlot:
    def __init__(self, canceller: Canceller):
        self._canceller = canceller
        self._issued = 0
        self._latest_motion = 0  # ticket of the newest motion command
        self._waiting: set[int] = set()  # tickets issued, not yet run or dropped
        self._running: tuple[int, asyncio.Task, bool, str] | None = None  # ticket, task, motion, command
        self._turn: asyncio.Event | None = None  # set whenever the slot frees or a ticket is dropped

    @property
    def busy(self) -> bool:
        return self._running is not None or bool(self._waiting)

    def take(self, command: str, motion: bool = True, cancel_running: bool = True) -> int:
        """Issue a ticket now; a motion command cancels the motion command in flight (unless
        ``cancel_running`` is False: the caller cancels it with a cause of its own)."""
        self._issued += 1
        ticket = self._issued
        self._waiting.add(ticket)
        if motion:
            self._latest_motion = ticket
            running = self._running
            if cancel_running and running is not None and running[2] and running[1] is not current_task():
                self._canceller.cancel(running[1], Reason.CANCELLED, f"superseded by {command}")
            self._wake()
        return ticket

    def release(self, ticket: int) -> None:
        """Give up a ticket that will never run (its task ended before its turn)."""
        if ticket in self._waiting:
            self._waiting.discard(ticket)
            self._wake()

    def enter_now(self, ticket: int, command: str, motion: bool = True) -> bool:
        """Start ``ticket`` at once if its turn has come (nothing running, no earlier ticket waiting,
        not superseded): the common case, with no coroutine of its own. The caller awaits its call,
        then calls ``leave``. False: it must ``run`` instead."""
        if self._running is not None or (motion and ticket < self._latest_motion) or \
                (len(self._waiting) > 1 and min(self._waiting) != ticket):
            return False
        self._waiting.discard(ticket)
        self._running = (ticket, current_task(), motion, command)
        return True

    def leave(self) -> None:
        """The running command is done (whatever its outcome): the next may start."""
        self._running = None
        self._wake()

    async def run(self, ticket: int, command: str, call: Awaitable[T], motion: bool = True) -> T:
        """Carry out ``call`` when ``ticket``'s turn comes; ``CommandCancelled`` if superseded first."""
        if not self.enter_now(ticket, command, motion):
            try:
                while self._running is not None or (len(self._waiting) > 1 and min(self._waiting) != ticket):
                    if motion and ticket < self._latest_motion:
                        raise CommandCancelled("superseded before it was sent", command, Reason.CANCELLED)
                    if self._turn is None:
                        self._turn = asyncio.Event()
                    await self._turn.wait()
                if motion and ticket < self._latest_motion:
                    raise CommandCancelled("superseded before it was sent", command, Reason.CANCELLED)
            except BaseException:
                if asyncio.iscoroutine(call):
                    call.close()  # never started: no "never awaited" warning
                self.release(ticket)
                raise
            self._waiting.discard(ticket)
            self._running = (ticket, current_task(), motion, command)
        try:
            return await call
        finally:
            self.leave()

    def _wake(self) -> None:
        if self._turn is not None:
            self._turn.set()
            self._turn = None
