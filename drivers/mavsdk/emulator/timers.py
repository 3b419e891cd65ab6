"""Periodic timers on the running loop: bounded, drift-free, cancellable.

A ``Periodic`` calls ``fn()`` at ``t0 + k * interval`` (multiplied, not summed, so
it does not drift). When the loop falls behind it skips the missed instants
instead of firing a burst, so a slow machine lowers the rate and never queues up.
"""

from __future__ import annotations

import asyncio
import math
from typing import Callable


class Periodic:
    def __init__(self, fn: Callable[[], None], interval_s: float | None = None, phase_s: float = 0.0):
        self._fn = fn
        self._interval: float | None = None
        self._handle: asyncio.TimerHandle | None = None
        self._t0 = 0.0
        self._k = 0
        self._gen = 0  # bumped by start and cancel, so a restart from inside fn is not undone
        self._phase = phase_s
        if interval_s:
            self.start(interval_s)

    @property
    def interval_s(self) -> float | None:
        return self._interval

    def start(self, interval_s: float) -> None:
        """(Re)start at ``interval_s``; the first call comes one phase offset from now."""
        if not (interval_s > 0 and math.isfinite(interval_s)):
            raise ValueError(f"interval must be positive, got {interval_s}")
        self.cancel()
        loop = asyncio.get_running_loop()
        self._gen += 1
        self._interval = interval_s
        self._t0 = loop.time() + self._phase % interval_s
        self._k = 0
        self._handle = loop.call_at(self._t0, self._fire)

    def cancel(self) -> None:
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None
        self._interval = None
        self._gen += 1

    def _fire(self) -> None:
        loop = asyncio.get_running_loop()
        interval, gen = self._interval, self._gen
        try:
            self._fn()
        finally:
            if gen == self._gen:  # not cancelled or restarted by fn
                now = loop.time()
                self._k = max(self._k + 1, math.floor((now - self._t0) / interval) + 1)
                self._handle = loop.call_at(self._t0 + self._k * interval, self._fire)
