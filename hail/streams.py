"""Fan-out of one upstream to many subscribers, each with its own bounded stream."""

from __future__ import annotations

import asyncio
from collections import deque
from typing import Generic, TypeVar

from .vloop import running_loop

T = TypeVar("T")


class Subscription(Generic[T]):
    """One subscriber's stream. When it lags more than ``maxlen`` items behind, the
    oldest are dropped (``dropped`` counts them): a slow reader never grows memory."""

    def __init__(self, owner: "Broadcast[T]", maxlen: int):
        self._owner = owner
        self._items: deque = deque(maxlen=maxlen)
        self._wakeup: asyncio.Future | None = None
        self._ended = False  # out of band: ending must not push out an item of a full queue
        self.dropped = 0

    def _push(self, item) -> None:
        if len(self._items) == self._items.maxlen:
            self.dropped += 1
        self._items.append(item)
        self._wake()

    def _wake(self) -> None:
        w = self._wakeup
        if w is not None and not w.done():
            w.set_result(None)

    def __aiter__(self):
        return self

    async def __anext__(self) -> T:
        while not self._items:
            if self._ended:  # what was queued before the end is still delivered
                raise StopAsyncIteration
            self._wakeup = running_loop().create_future()
            try:
                await self._wakeup
            finally:
                self._wakeup = None
        return self._take()

    def _take(self) -> T:
        return self._items.popleft()

    def get_nowait(self) -> T | None:
        """The next item if one is queued, else None (for pollers)."""
        return self._take() if self._items else None

    def close(self) -> None:
        self._owner._drop(self)
        self._ended = True
        self._wake()

    # ``async with agent.states() as s`` or ``async for`` both work
    async def __aenter__(self):
        return self

    async def __aexit__(self, *exc):
        self.close()

    async def aclose(self) -> None:
        self.close()


class Broadcast(Generic[T]):
    def __init__(self, maxlen: int = 1024):
        self._subs: set[Subscription[T]] = set()
        self._maxlen = maxlen
        self.closed = False

    def subscribe(self) -> Subscription[T]:
        sub: Subscription[T] = Subscription(self, self._maxlen)
        if self.closed:
            sub._ended = True
        else:
            self._subs.add(sub)
        return sub

    def _drop(self, sub: Subscription[T]) -> None:
        self._subs.discard(sub)

    def publish(self, item: T) -> None:
        for sub in self._subs:
            sub._push(item)

    def close(self) -> None:
        self.closed = True
        for sub in list(self._subs):
            sub.close()

    @property
    def subscribers(self) -> int:
        return len(self._subs)
