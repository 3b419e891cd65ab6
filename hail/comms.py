"""The comms API: ground nodes and vehicles exchange messages over a radio medium.

A *link model* decides who can hear whom from positions: ``DiskLink`` (a fixed
range) or ``LogNormalShadowing`` (802.11-like fading, seeded). The in-process
``Medium`` delivers messages between the ``Radio`` of each node on the running
loop's clock, after an optional link-association delay. A node program only
uses its ``Radio`` (send, request, receive, reply), so the same program can
later run as its own process over a real transport.
"""

from __future__ import annotations

import asyncio
import itertools
import math
from dataclasses import dataclass
from typing import Any, Callable, Protocol

import numpy as np

from . import clock
from .errors import ConfigError, LinkError
from .types import Vec3

PositionFn = Callable[[], Vec3]


@dataclass(frozen=True, slots=True)
class Message:
    msg_id: int
    sender: str
    receiver: str
    kind: str
    payload: Any
    sent_at_s: float
    reply_to: int | None = None


class LinkModel(Protocol):
    def hears(self, a: Vec3, b: Vec3, rng: np.random.Generator) -> bool: ...


def _distance(a: Vec3, b: Vec3, horizontal: bool) -> float:
    if horizontal:
        return math.hypot(a[0] - b[0], a[1] - b[1])
    return math.dist(a, b)


@dataclass(frozen=True)
class DiskLink:
    """Heard exactly when within ``range_m`` (horizontal distance by default, as in the
    paper's flights, where ferries flew above ground nodes)."""

    range_m: float
    horizontal: bool = True

    def hears(self, a: Vec3, b: Vec3, rng: np.random.Generator) -> bool:
        return _distance(a, b, self.horizontal) <= self.range_m * (1 + 1e-9)


@dataclass(frozen=True)
class LogNormalShadowing:
    """Log-distance path loss with Gaussian shadowing in dB (the paper's emulation model).

    Received power relative to the threshold at distance d:
    ``margin = -10 n log10(d / range_m) + X``, X ~ N(0, sigma_db); heard when margin >= 0.
    At ``range_m`` half the packets get through; the drop-off steepens with ``n``.
    """

    range_m: float
    path_loss_exponent: float = 3.0
    sigma_db: float = 4.0
    horizontal: bool = True

    def hears(self, a: Vec3, b: Vec3, rng: np.random.Generator) -> bool:
        d = max(_distance(a, b, self.horizontal), 1e-6)
        margin_db = -10.0 * self.path_loss_exponent * math.log10(d / self.range_m)
        return margin_db + rng.normal(0.0, self.sigma_db) >= 0.0


def link_model(model: str, range_m: float, **kw) -> LinkModel:
    if model == "disk":
        return DiskLink(range_m, kw.get("horizontal", True))
    if model == "lognormal":
        return LogNormalShadowing(range_m, kw.get("path_loss_exponent", 3.0), kw.get("sigma_db", 4.0),
                                  kw.get("horizontal", True))
    raise ConfigError("world.comms.model", f"unknown link model '{model}'", model, "disk or lognormal")


class Radio:
    """One node's radio. Created by ``Medium.attach``."""

    def __init__(self, medium: "Medium", node_id: str, position: PositionFn, ground: bool):
        self.medium = medium
        self.id = node_id
        self.position = position
        self.ground = ground
        self._inbox: asyncio.Queue[Message] = asyncio.Queue()
        self._waiting: dict[int, asyncio.Future] = {}

    def can_reach(self, other: str) -> bool:
        return self.medium.link_up(self.id, other)

    def neighbours(self) -> list[str]:
        return [n for n in self.medium.radios if n != self.id and self.medium.link_up(self.id, n)]

    def send(self, to: str, kind: str, payload: Any = None, reply_to: int | None = None) -> Message | None:
        """Transmit one message; returns it, or None when ``to`` cannot hear us now."""
        return self.medium.transmit(self, to, kind, payload, reply_to)

    def reply(self, request: Message, kind: str, payload: Any = None) -> Message | None:
        return self.send(request.sender, kind, payload, reply_to=request.msg_id)

    async def request(self, to: str, kind: str, payload: Any = None, timeout_s: float = 5.0) -> Message:
        """Send and wait for the reply; ``LinkError`` when out of range or unanswered."""
        msg = self.send(to, kind, payload)
        if msg is None:
            raise LinkError(f"{self.id}: {to} is out of radio range")
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        self._waiting[msg.msg_id] = fut
        expired: list[bool] = []  # set by the reply timer when it fires
        timer = None if timeout_s is None else _reply_timer(loop, timeout_s, fut, expired)
        try:
            reply = await fut
        finally:
            if timer is not None and not expired:
                timer.cancel()
            self._waiting.pop(msg.msg_id, None)
        if expired:  # even if the reply came in the instant the timer fired
            raise LinkError(f"{self.id}: no reply from {to} within {timeout_s:g} s")
        return reply

    async def receive(self) -> Message:
        return await self._inbox.get()

    def __aiter__(self):
        return self

    async def __anext__(self) -> Message:
        return await self._inbox.get()

    def _deliver(self, msg: Message) -> None:
        fut = self._waiting.get(msg.reply_to) if msg.reply_to is not None else None
        if fut is not None:
            if not fut.done():
                fut.set_result(msg)
        else:
            self._inbox.put_nowait(msg)


def _reply_timer(loop: asyncio.AbstractEventLoop, timeout_s: float, fut: asyncio.Future, expired: list):
    """A request's deadline as a timer on its reply future. This sits on every exchange, so not
    asyncio.timeout, which cancels and uncancels the waiting task; but scheduled exactly as that
    would be (the same deadline, and call_soon when already due), so runs are unchanged."""
    when = loop.time() + timeout_s
    if when <= loop.time():
        return loop.call_soon(_expire, fut, expired)
    return loop.call_at(when, _expire, fut, expired)


def _expire(fut: asyncio.Future, expired: list) -> None:
    expired.append(True)
    if not fut.done():
        fut.set_result(None)


class Medium:
    """In-process radio medium: positions in, deliveries out, on the loop's clock.

    ``association_delay_s`` models link set-up at each exchange (the paper blames
    Wi-Fi connection time for part of its emulation excess); ground nodes do not
    hear each other unless ``ground_to_ground``.
    """

    def __init__(self, link: LinkModel, rng: np.random.Generator | None = None, association_delay_s: float = 0.0,
                 ground_to_ground: bool = False):
        self.link = link
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.association_delay_s = association_delay_s
        self.ground_to_ground = ground_to_ground
        self.radios: dict[str, Radio] = {}
        self._ids = itertools.count(1)
        self.sent = self.delivered = 0

    def attach(self, node_id: str, position: PositionFn, ground: bool = False) -> Radio:
        if node_id in self.radios:
            raise ValueError(f"radio '{node_id}' already attached")
        radio = Radio(self, node_id, position, ground)
        self.radios[node_id] = radio
        return radio

    def link_up(self, a: str, b: str) -> bool:
        ra, rb = self.radios.get(a), self.radios.get(b)
        if ra is None or rb is None or (ra.ground and rb.ground and not self.ground_to_ground):
            return False
        return self.link.hears(ra.position(), rb.position(), self.rng)

    def transmit(self, sender: Radio, to: str, kind: str, payload: Any, reply_to: int | None) -> Message | None:
        self.sent += 1
        if not self.link_up(sender.id, to):
            return None
        msg = Message(next(self._ids), sender.id, to, kind, payload, clock.now(), reply_to)
        receiver = self.radios[to]
        self.delivered += 1
        delay_s = self.association_delay_s if reply_to is None else 0.0
        if delay_s > 0:
            asyncio.get_running_loop().call_later(delay_s, receiver._deliver, msg)
        else:
            receiver._deliver(msg)  # wakes the receiver on the next iteration, like any future
        return msg
