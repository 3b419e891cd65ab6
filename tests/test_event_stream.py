"""The run's event stream says whether anyone follows it, through every way of joining and leaving."""

from __future__ import annotations

import hail
from hail.events import EventStream


def test_listening_follows_listeners_and_subscriptions():
    stream = EventStream()
    assert stream.listening() is False
    seen = []
    stop = stream.listen(lambda kind, record: seen.append(kind))
    assert stream.listening() is True
    sub = stream.subscribe(kinds=["event"])
    stop()
    assert stream.listening() is True  # the subscription still follows
    stop()  # twice: harmless
    sub.close()
    assert stream.listening() is False
    stream("event", {"t": 0.0})
    assert seen == []  # the listener had stopped


def test_closing_the_stream_ends_every_follower():
    stream = EventStream()
    stream.listen(lambda kind, record: None)
    sub = stream.subscribe()
    stream.close()
    assert stream.listening() is False

    async def read() -> list:
        return [e async for e in sub]

    assert hail.run_virtual(read()) == []


def test_a_subscription_leaving_by_context_exit_stops_the_following():
    stream = EventStream()

    async def follow_then_leave() -> bool:
        async with stream.subscribe() as sub:
            stream("event", {"t": 1.0})
            first = await sub.__anext__()
            during = stream.listening()
        return first.kind == "event" and during

    assert hail.run_virtual(follow_then_leave()) is True
    assert stream.listening() is False
