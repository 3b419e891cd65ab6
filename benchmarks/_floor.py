"""The floor the simulator benchmarks are read against: the bare asyncio skeleton of one ferry leg.

One leg of a ferry on the simulator needs, at the least, what this does with plain asyncio and no
SDK: a task waits on a future under a long timeout timer (the leg's), an arrival timer resolves it,
then a request goes to another task through a future, answered at once, under a short timeout (the
reply's); both timeout timers are cancelled. Three timers, two cancelled, three task wake-ups.
Timed on an ordinary event loop with zero delays (no clock to advance), in the calling process,
so that a figure divided by it is a ratio measured on the same CPU at the same moment.
"""

from __future__ import annotations

import asyncio
import time


async def _legs(n: int) -> None:
    loop = asyncio.get_running_loop()
    inbox: asyncio.Future | None = None
    ready = loop.create_future()

    async def user() -> None:
        nonlocal inbox, ready
        while True:
            inbox = loop.create_future()
            ready.set_result(None)
            reply = await inbox
            if reply is None:
                return
            reply.set_result(1.0)

    server = loop.create_task(user())
    for _ in range(n):
        await ready
        ready = loop.create_future()
        arrived = loop.create_future()
        leg_timeout = loop.call_later(3600.0, arrived.cancel)
        loop.call_later(0.0, arrived.set_result, None)
        await arrived
        leg_timeout.cancel()
        answer = loop.create_future()
        reply_timeout = loop.call_later(1.0, answer.cancel)
        inbox.set_result(answer)
        await answer
        reply_timeout.cancel()
    await ready
    inbox.set_result(None)
    await server


def floor_us_per_leg(n: int = 20000, repeats: int = 3) -> float:
    """CPU microseconds of one bare leg (the best of ``repeats``)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        asyncio.run(_legs(n))
        best = min(best, (time.process_time() - t0) / n * 1e6)
    return best


if __name__ == "__main__":
    print(f"bare asyncio leg: {floor_us_per_leg():.2f} us CPU")
