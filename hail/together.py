"""Running coroutines together with one owner: ``await together(...)`` returns when all have
ended; the first failure cancels the others (each awaited) and is raised as itself, not wrapped
in an ``ExceptionGroup``, so a caller sees the real error. Algorithms use it for their per-vehicle
programs, the swarm for its per-vehicle calls."""

from __future__ import annotations

import asyncio
from typing import Awaitable, Iterable


async def together(coros: Iterable[Awaitable | tuple[str, Awaitable]]) -> list:
    """Await ``coros`` (each a coroutine, or ``(task name, coroutine)``) concurrently in a task
    group; their results in order."""
    try:
        async with asyncio.TaskGroup() as group:
            tasks = [group.create_task(c[1], name=c[0]) if isinstance(c, tuple) else group.create_task(c)
                     for c in coros]
    except BaseExceptionGroup as eg:
        first = next((e for e in _leaves(eg) if not isinstance(e, asyncio.CancelledError)), eg)
        raise first from (eg if len(eg.exceptions) > 1 else None)
    return [t.result() for t in tasks]


def _leaves(eg: BaseExceptionGroup):
    for e in eg.exceptions:
        if isinstance(e, BaseExceptionGroup):
            yield from _leaves(e)
        else:
            yield e
