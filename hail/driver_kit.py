"""What drivers share instead of copying: the telemetry queue that ends at close, the guard that
turns commands outside the connected state into ``LinkError``, timers on the run's clock, and
``make_telemetry``, a sample built at half the cost of the frozen dataclass's own constructor.

    class MyDriver(Driver):
        def __init__(self, spec, context):
            super().__init__(spec, context)
            self._link = LinkGuard(spec.vehicle_id)
            self._samples = TelemetryQueue()

        async def connect(self, timeout_s=10.0):
            if not self._link.should_connect():  # LinkError once closed
                return  # connected already
            ...  # open the link; LinkError if the vehicle does not answer within timeout_s
            self._link.connected = True

        async def close(self):
            if not self._link.should_close():
                return  # closed already
            ...  # release what connect took (``self._link.connected`` says whether it succeeded)
            self._link.connected = False
            self._samples.end()  # every telemetry() iterator ends, and any started later

        def telemetry(self):
            return self._samples.stream()

        async def arm(self):
            self._link.require_connected("arm")  # LinkError before connect and after close
            ...
"""

from __future__ import annotations

import asyncio
from dataclasses import fields
from typing import AsyncIterator, Callable

from . import clock
from .errors import LinkError
from .types import Telemetry, fast_constructor
from .vloop import running_loop

_END = object()  # the queue's end sentinel: no sample is ever this object


class TelemetryQueue:
    """Samples on their way from a driver to its ``telemetry()`` iterators.

    ``put`` queues a sample (dropped once ended); ``end`` ends the iterator that is reading and
    every iterator started later. Iterators running at the same time share the samples.
    """

    __slots__ = ("_queue", "_ended")

    def __init__(self) -> None:
        self._queue: asyncio.Queue = asyncio.Queue()
        self._ended = False

    @property
    def ended(self) -> bool:
        return self._ended

    def put(self, sample: Telemetry) -> None:
        if not self._ended:
            self._queue.put_nowait(sample)

    def end(self) -> None:
        """The stream is over (the driver closed); safe to call twice."""
        if not self._ended:
            self._ended = True
            self._queue.put_nowait(_END)

    async def stream(self) -> AsyncIterator[Telemetry]:
        """Every sample put, until ``end``; started after ``end``, it ends at once."""
        queue = self._queue
        while (sample := await queue.get()) is not _END:
            yield sample
        queue.put_nowait(_END)  # for the next iterator

    def drain(self) -> list[Telemetry]:
        """Take out the samples queued and not yet read (a driver switching to push delivery)."""
        out = []
        while not self._queue.empty():
            sample = self._queue.get_nowait()
            if sample is _END:
                self._queue.put_nowait(_END)  # keep the end for later iterators
                break
            out.append(sample)
        return out


class LinkGuard:
    """A driver's lifecycle (not connected yet, connected, closed for good) and the ``LinkError``
    a command raises outside the connected state."""

    __slots__ = ("vehicle_id", "connected", "closed")

    def __init__(self, vehicle_id: str) -> None:
        self.vehicle_id = vehicle_id
        self.connected = False  # the driver sets it when its link is up, and clears it at close
        self.closed = False

    def should_connect(self) -> bool:
        """For ``connect()``: True when there is a link to open, False when connected already;
        ``LinkError`` once the driver is closed (a closed driver stays closed)."""
        if self.closed:
            raise LinkError(f"{self.vehicle_id}: driver is closed")
        return not self.connected

    def should_close(self) -> bool:
        """For ``close()``: True the first time (marks the driver closed), False after."""
        if self.closed:
            return False
        self.closed = True
        return True

    def require_connected(self, command: str) -> None:
        """``LinkError`` naming ``command`` unless connected (before connect, and after close)."""
        if self.closed:
            raise LinkError(f"{self.vehicle_id}: {command}: driver is closed")
        if not self.connected:
            raise LinkError(f"{self.vehicle_id}: {command} while not connected")


def call_at_run_time(t_s: float, callback: Callable[..., object], *args) -> asyncio.TimerHandle:
    """Call ``callback(*args)`` when ``clock.now()`` reaches ``t_s`` (``loop.call_at`` takes loop
    time, which differs from the run's clock by the run's epoch)."""
    loop = running_loop()
    return loop.call_at(loop.time() + (t_s - clock.now()), callback, *args)


#: ``Telemetry``'s fields in order: ``make_telemetry`` takes them all, positionally
TELEMETRY_FIELDS = tuple(f.name for f in fields(Telemetry))

#: ``Telemetry(*fields)`` for a driver that builds a sample per event, at about half the cost
make_telemetry = fast_constructor(Telemetry)
