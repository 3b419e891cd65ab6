"""The run's one event stream: every state, command and its result, gate change, safety
action, comms contact and recorded variable, as ``(kind, record)``.

Two ways to follow it. ``listen(callback)`` calls back inline, in order, losing nothing:
for the run log, which must be complete and only appends to a buffer. ``subscribe()`` gives
an async stream with a bounded queue of its own: for the GUI, a bus, anything that may be
slow. Such a subscriber never slows the run: when it lags, the oldest items are dropped
(``dropped`` counts them) and, if asked, states coalesce to the newest per vehicle.
"""

from __future__ import annotations

import functools
from typing import Callable, Iterable, NamedTuple

from .streams import Subscription

KINDS = ("state", "command", "event", "contact", "variable")
Listener = Callable[[str, dict], None]
_PLACEHOLDER = "_coalesced"  # a queued state stands for the newest of its vehicle


class Event(NamedTuple):
    kind: str  # one of KINDS
    record: dict  # a "state" record holds the State under "state"; the others carry "t" (run seconds)


class EventSubscription(Subscription[Event]):
    """One subscriber's stream (``async for event in sub``); ``close()`` ends it."""

    def __init__(self, stream: "EventStream", kinds: frozenset[str] | None, maxlen: int, coalesce_states: bool):
        super().__init__(stream, maxlen)
        self.kinds = kinds
        self._coalesce = coalesce_states
        self._latest_state: dict[str, Event] = {}  # vehicle -> newest state not yet read (coalescing)
        self.coalesced = 0

    def _push(self, event: Event) -> None:
        if self._coalesce and event.kind == "state":
            vehicle = event.record["vehicle"]
            if vehicle in self._latest_state:  # one already waits in the queue: replace it
                self._latest_state[vehicle] = event
                self.coalesced += 1
                return
            self._latest_state[vehicle] = event
            event = Event("state", {"vehicle": vehicle, _PLACEHOLDER: True})
        if len(self._items) == self._items.maxlen and self._items[0].record.get(_PLACEHOLDER):
            self._latest_state.pop(self._items[0].record["vehicle"], None)  # about to be dropped
        super()._push(event)

    def _take(self) -> Event:
        event = self._items.popleft()
        if event.record.get(_PLACEHOLDER):
            return self._latest_state.pop(event.record["vehicle"])
        return event


class EventStream:
    """Publish with ``stream(kind, record)`` (it is the vehicles' and recorder's event sink)."""

    def __init__(self):
        self._listeners: list[Listener] = []
        self._subs: set[EventSubscription] = set()
        self.followed = False  # anyone listening or subscribed: kept up to date by every change of either
        # listening(): is anyone following? Producers ask before building each record (several times a
        # ferry leg), so it is a C-level read of ``followed``, not a Python method.
        self.listening = functools.partial(getattr, self, "followed")

    def _changed(self) -> None:
        self.followed = bool(self._listeners or self._subs)

    def __call__(self, kind: str, record: dict) -> None:
        for listener in self._listeners:
            listener(kind, record)
        if self._subs:
            event = Event(kind, record)
            for sub in tuple(self._subs):
                if sub.kinds is None or kind in sub.kinds:
                    sub._push(event)

    publish = __call__

    def listen(self, callback: Listener) -> Callable[[], None]:
        """Call ``callback(kind, record)`` inline for every event; returns the function that stops it."""
        self._listeners.append(callback)
        self._changed()

        def stop() -> None:
            if callback in self._listeners:
                self._listeners.remove(callback)
                self._changed()

        return stop

    def subscribe(self, kinds: Iterable[str] | None = None, maxlen: int = 1024,
                  coalesce_states: bool = False) -> EventSubscription:
        """An async stream of the events of ``kinds`` (all by default), bounded to ``maxlen`` queued."""
        wanted = None if kinds is None else frozenset(kinds)
        if wanted is not None and not wanted <= set(KINDS):
            raise ValueError(f"unknown event kinds {sorted(wanted - set(KINDS))} (expected some of {KINDS})")
        sub = EventSubscription(self, wanted, maxlen, coalesce_states)
        self._subs.add(sub)
        self._changed()
        return sub

    def _drop(self, sub: EventSubscription) -> None:
        self._subs.discard(sub)
        self._changed()

    def close(self) -> None:
        """End every subscription (what was queued is still delivered)."""
        for sub in tuple(self._subs):
            sub.close()
        self._listeners.clear()
        self._changed()
