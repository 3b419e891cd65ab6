"""Drift-free periodic callbacks on the running loop, skipping (not bursting) missed instants."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable


class Periodic:
    def __init__(self, fn: Callable[[], None], interval_s: float):
        if not (interval_s > 0 and math.isfinite(interval_s)):
            raise ValueError(f"interval must be positive, got {interval_s}")
        self._fn = fn
        self.interval_s = interval_s
        self._loop = asyncio.get_running_loop()
        self._t0 = self._loop.time() + interval_s
        self._k = 0
        self._handle: asyncio.TimerHandle | None = self._loop.call_at(self._t0, self._fire)

    def cancel(self) -> None:
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None

    @property
    def active(self) -> bool:
        return self._handle is not None

    def _fire(self) -> None:
        try:
            self._fn()
        finally:
            if self._handle is not None:
                now = self._loop.time()
                self._k = max(self._k + 1, math.floor((now - self._t0) / self.interval_s) + 1)
                self._handle = self._loop.call_at(self._t0 + self._k * self.interval_s, self._fire)
