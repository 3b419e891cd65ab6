"""One owner for an algorithm's concurrent programs (one per vehicle, one per ground node)."""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine, Iterable


async def run_programs(programs: Iterable[tuple[str, Coroutine]]) -> None:
    """Run named coroutines as one task group: when the caller is cancelled (the run's end) or one
    program fails, the others are cancelled, and every one has ended when this returns or raises.
    A single failure is raised as itself, not wrapped in an exception group, so the run reports it."""
    try:
        async with asyncio.TaskGroup() as group:
            for name, coro in programs:
                group.create_task(coro, name=name)
    except BaseExceptionGroup as failures:
        if len(failures.exceptions) == 1:
            raise failures.exceptions[0] from None
        raise
