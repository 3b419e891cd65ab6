"""The only clock algorithms may use: the running event loop's.

On the virtual-time loop these calls follow virtual time; on the ordinary loop
they follow the monotonic wall clock. Algorithms never call ``time.*``.
A duration that is not a number, or NaN, is ``CommandRejected(INVALID)``: on a
virtual-time loop a NaN timer would corrupt the order of every timer after it. A
negative sleep returns at once; a timeout of None or infinity waits forever.
``now()`` counts seconds from the run's epoch (set by the runner; 0 otherwise
for virtual loops, the loop's raw time for real ones).
"""

from __future__ import annotations

import asyncio
import functools
import math
from asyncio.futures import _set_result_unless_cancelled

from .commands import as_number, as_timeout
from .errors import CommandRejected, Reason, WaitTimeout
from .vloop import VirtualTimeLoop, running

_EPOCH_ATTR = "_hail_epoch_s"  # kept on the loop object itself (a virtual loop publishes now() from it)


def set_epoch(loop: asyncio.AbstractEventLoop | None = None) -> None:
    """Make ``now()`` read 0 at this instant on ``loop`` (the running loop by default)."""
    loop = loop or asyncio.get_running_loop()
    if isinstance(loop, VirtualTimeLoop):
        loop.set_epoch()  # which also rewrites the now() its thread reads
    else:
        setattr(loop, _EPOCH_ATTR, loop.time())


# now(): seconds since the run's epoch, on the running loop's clock. A C-level callable with no
# Python frame: where a virtual loop runs, the value that loop keeps up to date in its thread's
# ``running.now_s``; elsewhere ``running.now_s`` computes ``loop.time() - epoch`` of the running loop
# (RuntimeError without one). It is read far more often than the clock moves.
now = functools.partial(getattr, running, "now_s")
now.__doc__ = "Seconds since the run's epoch, on the running loop's clock."


def _finite(value, name: str, command: str) -> float:
    if type(value) is float and -1e300 < value < 1e300:  # the common case, checked cheaply
        return value
    v = as_number(value, name, command)
    if not math.isfinite(v):
        raise CommandRejected(Reason.INVALID, f"{name} must be a finite number, got {v!r}", command)
    return v


async def sleep(seconds: float) -> None:
    """``asyncio.sleep(seconds)``, step for step (the same timer, the same wake-up), but for the loop
    lookup, which is cheap here on a virtual loop; a negative sleep is ``sleep(0)``."""
    delay_s = _finite(seconds, "seconds", "sleep")
    if delay_s <= 0:
        await asyncio.sleep(0)
        return
    loop = running.loop or asyncio.get_running_loop()
    future = loop.create_future()
    handle = loop.call_later(delay_s, _set_result_unless_cancelled, future, None)
    try:
        await future
    finally:
        handle.cancel()


async def sleep_until(t_s: float) -> None:
    """Sleep until ``now()`` reaches ``t_s``."""
    await sleep(max(0.0, _finite(t_s, "t_s", "sleep_until") - now()))  # finite: sleep's check passes


class timeout:
    """``async with clock.timeout(5): ...`` raises ``hail.WaitTimeout`` (a ``TimeoutError``) after 5 s
    of loop time; ``None`` waits forever."""

    __slots__ = ("_seconds", "_cm")

    def __init__(self, seconds: float | None):
        self._seconds = seconds = as_timeout(seconds, "seconds", "timeout")
        self._cm = asyncio.timeout(seconds)

    async def __aenter__(self):
        return await self._cm.__aenter__()

    async def __aexit__(self, exc_type, exc, tb):
        try:
            return await self._cm.__aexit__(exc_type, exc, tb)
        except TimeoutError as expired:
            raise WaitTimeout(f"timed out after {self._seconds:g} s") from expired


async def wait_for(awaitable, seconds: float | None):
    try:
        limit = timeout(seconds)
    except CommandRejected:
        if asyncio.iscoroutine(awaitable):
            awaitable.close()  # never to run: no "never awaited" warning
        raise
    async with limit:
        return await awaitable
