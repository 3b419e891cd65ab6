"""A virtual-time asyncio event loop.

Its clock does not follow the wall: whenever no callback is ready, it jumps
straight to the next scheduled timer. A 900 s experiment therefore takes as long
as its callbacks take to run. When nothing is ready and no timer is scheduled,
the run can never progress; the loop raises ``DeadlockError`` instead of hanging
(after a short real-time grace, so a thread finishing an executor job or a
signal can still wake it).
"""

from __future__ import annotations

import asyncio
import math
import selectors

from .errors import DeadlockError


_POLL_EVERY = 64  # busy iterations between real polls of the file descriptors


class _VirtualSelector(selectors.BaseSelector):
    """Wraps the real selector; turns waiting into advancing the loop's clock."""

    def __init__(self, loop_ref: "VirtualTimeLoop", deadlock_grace_s: float):
        self._real = selectors.DefaultSelector()
        self._zero_polls = 0
        self._loop = loop_ref
        self._grace_s = deadlock_grace_s

    def register(self, fileobj, events, data=None):
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj):
        return self._real.unregister(fileobj)

    def modify(self, fileobj, events, data=None):
        return self._real.modify(fileobj, events, data)

    def get_map(self):
        return self._real.get_map()

    def close(self):
        self._real.close()

    def select(self, timeout=None):
        if timeout is None:
            # Nothing ready, no timer: only another thread or a signal can help.
            events = self._real.select(self._grace_s)
            if not events:
                raise DeadlockError(
                    f"virtual-time run deadlocked at t={self._loop.time():.3f} s: "
                    "no callback is ready and no timer is scheduled"
                )
            return events
        if timeout > 0:
            self._loop._advance(timeout)
            return self._real.select(0)
        self._loop._unstick()
        # Callbacks are ready: poll the real selector (signals, other threads) only now and
        # then; this path runs once per loop iteration.
        self._zero_polls += 1
        if self._zero_polls >= _POLL_EVERY:
            self._zero_polls = 0
            return self._real.select(0)
        return []


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """``asyncio.SelectorEventLoop`` whose ``time()`` is virtual and starts at 0."""

    def __init__(self, deadlock_grace_s: float = 0.25):
        self._virtual_now_s = 0.0
        super().__init__(selector=_VirtualSelector(self, deadlock_grace_s))
        self.virtual = True

    def time(self) -> float:
        return self._virtual_now_s

    def _advance(self, dt_s: float) -> None:
        target_s = self._virtual_now_s + dt_s
        # Land exactly on the next timer's deadline so repeated sleeps do not drift.
        scheduled = self._scheduled
        if scheduled and abs(scheduled[0]._when - target_s) < 1e-6:
            target_s = max(target_s, scheduled[0]._when)
        self._virtual_now_s = target_s
        self._unstick()

    def _unstick(self) -> None:
        """asyncio runs a timer once ``when < time() + clock resolution``. Past ~2**24 s that sum rounds
        back to ``time()``, and a timer due exactly now would never run (a livelock): step one
        representable value past it."""
        scheduled = self._scheduled
        now_s = self._virtual_now_s
        if scheduled and scheduled[0]._when <= now_s and now_s + self._clock_resolution <= scheduled[0]._when:
            self._virtual_now_s = math.nextafter(now_s, math.inf)


def new_virtual_loop(deadlock_grace_s: float = 0.25) -> VirtualTimeLoop:
    return VirtualTimeLoop(deadlock_grace_s)


def run_virtual(coro, *, deadlock_grace_s: float = 0.25):
    """Run ``coro`` to completion on a fresh virtual-time loop (like ``asyncio.run``)."""
    with asyncio.Runner(loop_factory=lambda: VirtualTimeLoop(deadlock_grace_s)) as runner:
        return runner.run(coro)


def is_virtual(loop: asyncio.AbstractEventLoop | None = None) -> bool:
    loop = loop or asyncio.get_running_loop()
    return getattr(loop, "virtual", False)
