"""A watched simulated run is paced to the wall clock (``VirtualTimeLoop(rate=...)``): virtual time
never runs ahead of rate x wall time, timers still land exactly on their deadlines, and the loop
waits really on its sockets meanwhile (a server on it answers during a long virtual sleep)."""

from __future__ import annotations

import asyncio
import socket
import threading
import time

import pytest

from hail.vloop import VirtualTimeLoop

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("rate", [2.0, 20.0])
def test_virtual_time_never_runs_ahead_of_rate_times_the_wall(rate):
    loop = VirtualTimeLoop(rate=rate)
    seen = []

    async def main():
        wall0 = time.monotonic()
        for dt in (0.05, 0.3, 0.01, 0.4):
            await asyncio.sleep(dt)
            seen.append((loop.time(), time.monotonic() - wall0))

    try:
        loop.run_until_complete(main())
    finally:
        loop.close()
    assert seen[-1][0] == pytest.approx(0.76, abs=1e-9)  # the timers' own deadlines, not the wall's
    for virtual_s, wall_s in seen:
        assert virtual_s <= rate * wall_s + 1e-3


def test_unpaced_loops_do_not_wait():
    loop = VirtualTimeLoop()
    try:
        wall0 = time.monotonic()
        loop.run_until_complete(asyncio.sleep(3600))
        assert loop.time() == 3600 and time.monotonic() - wall0 < 60  # an hour of virtual time: no real hour
    finally:
        loop.close()


def test_rate_must_be_positive():
    for bad in (0, -1, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            VirtualTimeLoop(rate=bad)


def test_a_server_on_a_paced_loop_answers_during_a_long_sleep():
    loop = VirtualTimeLoop(rate=1.0)
    events = []

    async def handle(reader, writer):
        await reader.readline()
        events.append(("answered", loop.time()))
        writer.write(b"pong\n")
        await writer.drain()
        writer.close()

    def client(port):
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            s.sendall(b"ping\n")
            events.append(("client got", s.recv(16)))

    async def main():
        server = await asyncio.start_server(handle, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        t = threading.Thread(target=client, args=(port,))
        t.start()
        await asyncio.sleep(1.5)  # the client is answered while the virtual clock waits on the wall
        events.append(("slept", loop.time()))
        server.close()
        await server.wait_closed()
        await loop.run_in_executor(None, t.join)

    try:
        loop.run_until_complete(main())
    finally:
        loop.close()
    kinds = [e[0] for e in events]
    assert kinds.index("answered") < kinds.index("slept")
    assert dict(events)["answered"] < 1.5 and ("client got", b"pong\n") in events
