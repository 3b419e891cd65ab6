"""``Broadcast``: one upstream, a bounded stream per subscriber, slow readers drop the oldest."""

from __future__ import annotations

import asyncio

import pytest

from hail import clock
from hail.streams import Broadcast


async def drain(sub) -> list:
    return [x async for x in sub]


async def test_every_subscriber_gets_every_item_in_order():
    b: Broadcast[int] = Broadcast()
    subs = [b.subscribe() for _ in range(3)]
    assert b.subscribers == 3
    for i in range(100):
        b.publish(i)
    b.close()
    for sub in subs:
        assert await drain(sub) == list(range(100))
        assert sub.dropped == 0


async def test_a_late_subscriber_sees_only_what_follows():
    b: Broadcast[str] = Broadcast()
    early = b.subscribe()
    b.publish("a")
    late = b.subscribe()
    b.publish("b")
    b.close()
    assert await drain(early) == ["a", "b"]
    assert await drain(late) == ["b"]


async def test_a_slow_subscriber_drops_the_oldest_and_counts_them():
    b: Broadcast[int] = Broadcast(maxlen=10)
    slow, fast = b.subscribe(), b.subscribe()
    got_fast = []

    async def keep_up():
        async for x in fast:
            got_fast.append(x)

    reader = asyncio.ensure_future(keep_up())
    for i in range(25):
        b.publish(i)
        await asyncio.sleep(0)  # the fast reader runs between items
    b.close()
    await reader
    assert got_fast == list(range(25)) and fast.dropped == 0
    assert slow.dropped == 15
    assert await drain(slow) == list(range(15, 25))  # the newest ten, in order


async def test_closing_a_full_subscription_loses_nothing():
    b: Broadcast[int] = Broadcast(maxlen=3)
    sub = b.subscribe()
    for i in range(3):
        b.publish(i)
    b.close()
    assert await drain(sub) == [0, 1, 2]
    assert sub.dropped == 0


async def test_a_waiting_reader_wakes_on_publish_and_on_close():
    b: Broadcast[int] = Broadcast()
    sub = b.subscribe()
    got = []

    async def read():
        async for x in sub:
            got.append((clock.now(), x))

    reader = asyncio.ensure_future(read())
    loop = asyncio.get_running_loop()
    loop.call_later(2.0, b.publish, 1)
    loop.call_later(5.0, b.publish, 2)
    loop.call_later(7.0, b.close)
    await reader
    assert got == [(2.0, 1), (5.0, 2)]
    assert clock.now() == pytest.approx(7.0)


async def test_an_ended_stream_stays_ended():
    b: Broadcast[int] = Broadcast()
    sub = b.subscribe()
    b.publish(1)
    b.close()
    assert await drain(sub) == [1]
    assert await drain(sub) == []
    with pytest.raises(StopAsyncIteration):
        await sub.__anext__()
    b.publish(2)  # after close: nobody listens
    assert await drain(sub) == []


async def test_subscribing_to_a_closed_broadcast_ends_at_once():
    b: Broadcast[int] = Broadcast()
    b.close()
    sub = b.subscribe()
    assert b.subscribers == 0
    assert await asyncio.wait_for(drain(sub), 1) == []


async def test_closing_one_subscription_leaves_the_others():
    b: Broadcast[int] = Broadcast()
    a, c = b.subscribe(), b.subscribe()
    b.publish(1)
    a.close()
    assert b.subscribers == 1
    b.publish(2)
    b.close()
    assert await drain(a) == [1]  # what it had before closing, nothing after
    assert await drain(c) == [1, 2]


async def test_closing_a_subscription_ends_a_waiting_reader():
    b: Broadcast[int] = Broadcast()
    sub = b.subscribe()
    reader = asyncio.ensure_future(drain(sub))
    await clock.sleep(1)
    assert not reader.done()
    sub.close()
    assert await asyncio.wait_for(reader, 1) == []


async def test_async_with_unsubscribes():
    b: Broadcast[int] = Broadcast()
    async with b.subscribe() as sub:
        assert b.subscribers == 1
        b.publish(7)
        assert await sub.__anext__() == 7
    assert b.subscribers == 0
    sub2 = b.subscribe()
    await sub2.aclose()
    assert b.subscribers == 0


async def test_a_cancelled_reader_can_be_replaced():
    b: Broadcast[int] = Broadcast()
    sub = b.subscribe()
    first = asyncio.ensure_future(sub.__anext__())
    await clock.sleep(1)
    first.cancel()
    await asyncio.gather(first, return_exceptions=True)
    second = asyncio.ensure_future(sub.__anext__())
    await asyncio.sleep(0)
    b.publish(3)
    assert await asyncio.wait_for(second, 1) == 3
