"""The comms API: ground nodes and vehicles exchange messages over a radio medium.

A *link model* decides who can hear whom from positions: ``DiskLink`` (a fixed
range) or ``LogNormalShadowing`` (802.11-like fading, seeded). A ``Medium`` is
the interface a node program sees: it attaches radios, hands a node its
``Radio`` and answers whether two nodes can reach each other now.
``InProcessMedium`` implements it on the running loop's clock, after an
optional link-association delay; a message bus between processes can
implement it the same way. A node program only uses its ``Radio`` (send,
request, receive, reply), so the same program runs over either.

Observing is not transmitting: ``can_reach`` and ``neighbours`` evaluate the
link model's median link (``LinkModel.in_range``: no fading drawn), so
watching a run (a GUI, a log) never consumes the random numbers that decide
deliveries, and cannot change the run's results. Only a transmission draws.
"""

from __future__ import annotations

import asyncio
import itertools
import math
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass
from typing import Any, Awaitable, Callable, Protocol

import numpy as np

from . import clock
from .errors import ConfigError, LinkError
from .types import Vec3, fast_constructor
from .vloop import arm_expiry, running_loop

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


#: ``Message(...)`` as the medium builds one per transmission, slots filled without ``object.__setattr__``
_new_message = fast_constructor(Message)


class LinkModel(Protocol):
    range_m: float

    def hears(self, a: Vec3, b: Vec3, rng: np.random.Generator) -> bool:
        """Whether one transmission from ``a`` reaches ``b`` (may draw from ``rng``)."""
        ...

    def in_range(self, a: Vec3, b: Vec3) -> bool:
        """Whether the median link is up: a transmission would get through at least half the time.
        Never draws: this is what observers see."""
        ...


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

    def __post_init__(self):
        # the inclusive limit, computed once (the same float as computing it at every check)
        object.__setattr__(self, "_limit_m", self.range_m * (1 + 1e-9))

    def hears(self, a: Vec3, b: Vec3, rng: np.random.Generator) -> bool:
        # in_range inlined: this runs on every transmission
        if self.horizontal:
            return math.hypot(a[0] - b[0], a[1] - b[1]) <= self._limit_m
        return math.dist(a, b) <= self._limit_m

    def in_range(self, a: Vec3, b: Vec3) -> bool:
        return _distance(a, b, self.horizontal) <= self._limit_m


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

    def margin_db(self, a: Vec3, b: Vec3) -> float:
        """The median margin over the threshold (no shadowing)."""
        d = max(_distance(a, b, self.horizontal), 1e-6)
        return -10.0 * self.path_loss_exponent * math.log10(d / self.range_m)

    def hears(self, a: Vec3, b: Vec3, rng: np.random.Generator) -> bool:
        return self.margin_db(a, b) + rng.normal(0.0, self.sigma_db) >= 0.0

    def in_range(self, a: Vec3, b: Vec3) -> bool:
        return self.margin_db(a, b) >= 0.0  # the median of the shadowing is 0 dB: heard half the time at range_m


def link_model(model: str, range_m: float, **kw) -> LinkModel:
    if model == "disk":
        return DiskLink(range_m, kw.get("horizontal", True))
    if model == "lognormal":
        return LogNormalShadowing(range_m, kw.get("path_loss_exponent", 3.0), kw.get("sigma_db", 4.0),
                                  kw.get("horizontal", True))
    raise ConfigError("world.comms.model", f"unknown link model '{model}'", model, "disk or lognormal")


class Medium(ABC):
    """What a node program may use of the radio medium.

    An implementation owns the radios and carries their messages: ``InProcessMedium`` on the
    running loop; a bus between processes next. ``transmit`` is the radios' way in (node programs
    call ``Radio.send``/``request``); ``Radio._deliver`` is the way out.
    """

    @abstractmethod
    def attach(self, node_id: str, position: PositionFn, ground: bool = False) -> "Radio":
        """Give ``node_id`` a radio that hears at ``position()``; ground nodes may not hear each other."""

    @abstractmethod
    def radio(self, node_id: str) -> "Radio":
        """The radio attached for ``node_id`` (``ConfigError`` when there is none)."""

    @abstractmethod
    def nodes(self) -> list[str]:
        """Every attached node, in attachment order."""

    @abstractmethod
    def can_reach(self, a: str, b: str) -> bool:
        """Whether ``a`` can reach ``b`` now (the median link). An observation: never changes a run."""

    def neighbours(self, node_id: str) -> list[str]:
        """The nodes ``node_id`` can reach now, in attachment order (an observation, like ``can_reach``)."""
        return [n for n in self.nodes() if n != node_id and self.can_reach(node_id, n)]

    @property
    @abstractmethod
    def range_m(self) -> float:
        """The link's nominal range: always heard within it on a disk, half the time at it with fading."""

    @property
    @abstractmethod
    def association_delay_s(self) -> float:
        """Link set-up time before a request is delivered (replies are not delayed)."""

    @abstractmethod
    def transmit(self, sender: "Radio", to: str, kind: str, payload: Any, reply_to: int | None) -> "Message | None":
        """Carry one message from ``sender``; the message, or None when ``to`` did not hear it."""


class _Mailbox:
    """A radio's inbox: ``asyncio.Queue``'s order and wake-ups (the first waiting reader is woken by
    each message, on the loop's next iteration), without its task accounting and put-side waiting,
    which an unbounded inbox never needs."""

    __slots__ = ("_items", "_getters", "_loop")

    def __init__(self):
        self._items: deque = deque()
        self._getters: deque[asyncio.Future] = deque()
        self._loop: asyncio.AbstractEventLoop | None = None

    def empty(self) -> bool:
        return not self._items

    def qsize(self) -> int:
        return len(self._items)

    def put_nowait(self, item) -> None:
        self._items.append(item)
        getters = self._getters
        while getters:  # _wake_next, inlined: once per delivered message
            getter = getters.popleft()
            if not getter.done():
                getter.set_result(None)
                break

    def get_nowait(self):
        if not self._items:
            raise asyncio.QueueEmpty
        return self._items.popleft()

    async def get(self):
        while not self._items:
            loop = self._loop
            if loop is None:
                loop = self._loop = running_loop()
            getter = loop.create_future()
            self._getters.append(getter)
            try:
                await getter
            except BaseException:
                getter.cancel()
                try:
                    self._getters.remove(getter)
                except ValueError:
                    pass
                if self._items and not getter.cancelled():  # the message it was woken for goes to the next reader
                    self._wake_next()
                raise
        return self._items.popleft()

    def _wake_next(self) -> None:
        getters = self._getters
        while getters:
            getter = getters.popleft()
            if not getter.done():
                getter.set_result(None)
                break


class Radio:
    """One node's radio. Created by ``Medium.attach``; the only thing a node program holds."""

    def __init__(self, medium: Medium, node_id: str, position: PositionFn, ground: bool):
        self._medium = medium
        self.id = node_id
        self.position = position
        self.ground = ground
        self._inbox = _Mailbox()
        self._waiting: dict[int, asyncio.Future] = {}

    @property
    def range_m(self) -> float:
        return self._medium.range_m

    @property
    def association_delay_s(self) -> float:
        return self._medium.association_delay_s

    def can_reach(self, other: str) -> bool:
        return self._medium.can_reach(self.id, other)

    def neighbours(self) -> list[str]:
        return self._medium.neighbours(self.id)

    def send(self, to: str, kind: str, payload: Any = None, reply_to: int | None = None) -> Message | None:
        """Transmit one message; returns it, or None when ``to`` cannot hear us now."""
        return self._medium.transmit(self, to, kind, payload, reply_to)

    def reply(self, request: Message, kind: str, payload: Any = None) -> Message | None:
        return self._medium.transmit(self, request.sender, kind, payload, request.msg_id)  # send, one call fewer

    async def request(self, to: str, kind: str, payload: Any = None, timeout_s: float = 5.0) -> Message:
        """Send and wait for the reply; ``LinkError`` when out of range or unanswered."""
        msg = self._medium.transmit(self, to, kind, payload, None)  # what send does, one call fewer
        if msg is None:
            raise LinkError(f"{self.id}: {to} is out of radio range")
        loop = running_loop()
        fut = loop.create_future()
        msg_id = msg.msg_id
        waiting = self._waiting
        waiting[msg_id] = fut
        expired: list[bool] = []  # set by the reply timer when it fires
        timer = arm_expiry(loop, timeout_s, fut, expired)  # a timer on the reply future: on every exchange
        try:
            reply = await fut
        finally:
            if timer is not None and not expired:
                timer.cancel()
            waiting.pop(msg_id, None)
        if expired:  # even if the reply came in the instant the timer fired
            raise LinkError(f"{self.id}: no reply from {to} within {timeout_s:g} s")
        return reply

    def receive(self) -> Awaitable[Message]:
        """The next message (an awaitable: the inbox's own wait, without a coroutine around it)."""
        return self._inbox.get()

    def __aiter__(self):
        return self

    def __anext__(self) -> Awaitable[Message]:
        return self._inbox.get()  # as ``receive``: a node program's ``async for`` waits on the inbox directly

    def _deliver(self, msg: Message) -> None:
        reply_to = msg.reply_to
        if reply_to is not None:
            fut = self._waiting.get(reply_to)
            if fut is not None:
                if not fut.done():
                    fut.set_result(msg)
                return
        self._inbox.put_nowait(msg)


class InProcessMedium(Medium):
    """In-process radio medium: positions in, deliveries out, on the loop's clock.

    ``association_delay_s`` models link set-up at each exchange (the paper blames
    Wi-Fi connection time for part of its emulation excess); ground nodes do not
    hear each other unless ``ground_to_ground``. Only ``transmit`` draws from
    ``rng`` (the delivery stream); observations evaluate the median link.
    """

    def __init__(self, link: LinkModel, rng: np.random.Generator | None = None, association_delay_s: float = 0.0,
                 ground_to_ground: bool = False, on_contact: Callable[[str, dict], None] | None = None):
        self.link = link
        # a run's event stream: each delivery is a "contact" record (built only while someone follows)
        self._on_contact = on_contact
        self._contacts_wanted = getattr(on_contact, "listening", lambda: on_contact is not None)
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._association_delay_s = float(association_delay_s)
        self.ground_to_ground = ground_to_ground
        self._radios: dict[str, Radio] = {}
        self._ids = itertools.count(1)
        self.sent = self.delivered = 0

    @property
    def range_m(self) -> float:
        return self.link.range_m

    @property
    def association_delay_s(self) -> float:
        return self._association_delay_s

    def attach(self, node_id: str, position: PositionFn, ground: bool = False) -> Radio:
        if node_id in self._radios:
            raise ValueError(f"radio '{node_id}' already attached")
        radio = Radio(self, node_id, position, ground)
        self._radios[node_id] = radio
        return radio

    def radio(self, node_id: str) -> Radio:
        try:
            return self._radios[node_id]
        except KeyError:
            raise ConfigError("", f"no radio is attached for '{node_id}'", node_id,
                              f"one of {', '.join(self._radios) or 'no nodes'}") from None

    def nodes(self) -> list[str]:
        return list(self._radios)

    def _pair(self, a: str, b: str) -> tuple[Radio, Radio] | None:
        ra, rb = self._radios.get(a), self._radios.get(b)
        if ra is None or rb is None or (ra.ground and rb.ground and not self.ground_to_ground):
            return None
        return ra, rb

    def can_reach(self, a: str, b: str) -> bool:
        pair = self._pair(a, b)
        return pair is not None and self.link.in_range(pair[0].position(), pair[1].position())

    def transmit(self, sender: Radio, to: str, kind: str, payload: Any, reply_to: int | None) -> Message | None:
        self.sent += 1
        radios = self._radios  # _pair, inlined: this runs on every transmission
        ra, receiver = radios.get(sender.id), radios.get(to)
        if (ra is None or receiver is None or (ra.ground and receiver.ground and not self.ground_to_ground)
                or not self.link.hears(ra.position(), receiver.position(), self._rng)):
            return None
        msg = _new_message(next(self._ids), sender.id, to, kind, payload, clock.now(), reply_to)
        self.delivered += 1
        if self._on_contact is not None and self._contacts_wanted():
            self._on_contact("contact", {"t": msg.sent_at_s, "sender": sender.id, "receiver": to, "kind": kind,
                                         "msg_id": msg.msg_id, "reply_to": reply_to})
        delay_s = self._association_delay_s if reply_to is None else 0.0
        if delay_s > 0:
            running_loop().call_later(delay_s, receiver._deliver, msg)
        else:
            receiver._deliver(msg)  # wakes the receiver on the next iteration, like any future
        return msg
