"""One Crazyflie's UDP endpoint on loopback, with fault injection (loss, latency, a dropped link).

The socket is bound to 127.0.0.1:PORT, where cflib's UDP driver (``udp://127.0.0.1:PORT``)
sends its CRTP datagrams, and answers whichever address last sent to it, as the firmware's
SITL socket does. Nothing leaves the loopback interface: a datagram from elsewhere is
ignored.

Faults apply to both directions: each datagram is dropped with probability ``loss``
(seeded), delayed by ``latency_s`` (one way), and from ``drop_after_s`` seconds of link
time everything is dropped in silence. The counters say what happened.
"""

from __future__ import annotations

import asyncio
import ipaddress
import random
from collections.abc import Callable
from dataclasses import dataclass, field

LOOPBACK = "127.0.0.1"


@dataclass(frozen=True)
class Faults:
    loss: float = 0.0  # fraction of datagrams dropped, each direction
    latency_s: float = 0.0  # added one-way delay, each direction
    drop_after_s: float | None = None  # silent from this link time on

    def __post_init__(self):
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"loss must be in [0, 1), got {self.loss}")
        if self.latency_s < 0:
            raise ValueError(f"latency must be >= 0, got {self.latency_s}")
        if self.drop_after_s is not None and self.drop_after_s < 0:
            raise ValueError(f"drop-link-after must be >= 0, got {self.drop_after_s}")


@dataclass
class LinkStats:
    sent: int = 0
    dropped_out: int = 0
    received: int = 0
    dropped_in: int = 0


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass
class UdpLink(asyncio.DatagramProtocol):
    """The datagram protocol of one vehicle; ``on_datagram(data)`` gets what survives the faults."""

    on_datagram: Callable[[bytes], None]
    faults: Faults = field(default_factory=Faults)
    seed: int = 0
    clock: Callable[[], float] = lambda: 0.0  # link time (s), for drop_after_s
    stats: LinkStats = field(default_factory=LinkStats)

    def __post_init__(self):
        self.remote: tuple[str, int] | None = None  # nobody to answer until someone sends
        self._rng = random.Random(self.seed)
        self._transport: asyncio.DatagramTransport | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._pending: set[asyncio.TimerHandle] = set()

    async def open(self, port: int) -> tuple[str, int]:
        self._loop = asyncio.get_running_loop()
        await self._loop.create_datagram_endpoint(lambda: self, local_addr=(LOOPBACK, port))
        return self.local_address

    @property
    def local_address(self) -> tuple[str, int]:
        return self._transport.get_extra_info("sockname")[:2] if self._transport else (LOOPBACK, 0)

    def connection_made(self, transport) -> None:
        self._transport = transport

    def close(self) -> None:
        for handle in self._pending:
            handle.cancel()
        self._pending.clear()
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    @property
    def closed(self) -> bool:
        return self._transport is None

    @property
    def silent(self) -> bool:
        after = self.faults.drop_after_s
        return after is not None and self.clock() >= after

    def _lost(self) -> bool:
        return self.silent or (self.faults.loss > 0 and self._rng.random() < self.faults.loss)

    def _later(self, fn: Callable, *args) -> None:
        handle: asyncio.TimerHandle | None = None

        def run():
            self._pending.discard(handle)
            fn(*args)

        handle = self._loop.call_later(self.faults.latency_s, run)
        self._pending.add(handle)

    def send(self, data: bytes) -> None:
        if self._transport is None or self.remote is None:
            return
        if self._lost():
            self.stats.dropped_out += 1
            return
        self.stats.sent += 1
        if self.faults.latency_s > 0:
            self._later(self._transmit, data, self.remote)
        else:
            self._transmit(data, self.remote)

    def _transmit(self, data: bytes, addr: tuple[str, int]) -> None:
        if self._transport is not None:
            self._transport.sendto(data, addr)

    def datagram_received(self, data: bytes, addr) -> None:
        if not _is_loopback(addr[0]):
            return  # never talk to anything off this machine
        if self._lost():
            self.stats.dropped_in += 1
            return
        if self.faults.latency_s > 0:
            self._later(self._deliver, data, addr)
        else:
            self._deliver(data, addr)

    def _deliver(self, data: bytes, addr) -> None:
        if self._transport is None or self.silent:
            return
        self.stats.received += 1
        self.remote = (addr[0], addr[1])
        self.on_datagram(data)

    def error_received(self, exc) -> None:  # ECONNREFUSED once the client has gone
        pass
