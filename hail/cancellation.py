"""Cancelling a task on the SDK's behalf, and telling in that task that it was us.

The gate cancels the algorithm's pending commands when it closes, and a newer
command cancels the one in flight. The cancelled task must then see a
``CommandCancelled`` saying why, not a bare ``CancelledError``; a cancellation
that someone else asked for as well (the runner stopping the algorithm) stays a
``CancelledError``.
"""

from __future__ import annotations

import asyncio
from typing import Awaitable, TypeVar

from .errors import CommandCancelled, Reason

T = TypeVar("T")


class Canceller:
    def __init__(self):
        self._why: dict[asyncio.Task, tuple[Reason, str]] = {}

    def cancel(self, task: asyncio.Task, cause: Reason, detail: str) -> None:
        """Cancel ``task`` (once: a second request keeps the first cause)."""
        if task.done() or task in self._why:
            return
        self._why[task] = (cause, detail)
        task.cancel()

    def cancelled_by_us(self, task: asyncio.Task) -> bool:
        return task in self._why

    def claim(self, task: asyncio.Task) -> tuple[Reason, str] | None:
        """In ``task``, handling its ``CancelledError``: our cause, or None if the cancellation is
        not (only) ours and must propagate."""
        why = self._why.pop(task, None)
        if why is None:
            return None
        return why if task.uncancel() == 0 else None

    async def guard(self, command: str, awaitable: Awaitable[T]) -> T:
        """Await in the current task; a cancellation of ours becomes ``CommandCancelled``."""
        try:
            result = await awaitable
        except asyncio.CancelledError:
            task = asyncio.current_task()
            why = self.claim(task) if task is not None else None
            if why is None:
                raise
            raise CommandCancelled(why[1], command, why[0]) from None
        if self._why:  # (rarely anything to look at: keep the common path cheap)
            task = asyncio.current_task()
            if task in self._why:  # cancelled, but the awaitable swallowed it: forget ours
                del self._why[task]
                task.uncancel()
        return result
