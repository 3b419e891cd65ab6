"""Virtual time: the loop jumps to timers, reports deadlocks, still hears other threads;
``hail.clock`` follows whichever loop runs."""

from __future__ import annotations

import asyncio
import threading
import time

import pytest

from hail import DeadlockError, HailError, clock
from hail.vloop import VirtualTimeLoop, is_virtual, new_virtual_loop, run_virtual


# -- the loop jumps ---------------------------------------------------------------------


async def test_long_sleep_takes_no_wall_time():
    loop = asyncio.get_running_loop()
    assert isinstance(loop, VirtualTimeLoop) and is_virtual()  # the bundled plugin's loop
    t0 = loop.time()
    wall0 = time.perf_counter()
    await asyncio.sleep(900)
    wall_s = time.perf_counter() - wall0
    print(f"asyncio.sleep(900) took {wall_s * 1e3:.2f} ms wall")
    assert loop.time() - t0 == 900.0
    assert wall_s < 5.0  # a real sleep would take 15 minutes


def test_run_virtual_starts_at_zero_and_returns_the_result():
    async def main():
        t0 = asyncio.get_running_loop().time()
        await asyncio.sleep(3600 * 24)  # longer than asyncio's maximum select timeout
        return t0, asyncio.get_running_loop().time()

    assert run_virtual(main()) == (0.0, 3600 * 24)


def run_in_thread(coro, timeout_s: float = 20.0):
    """run_virtual in a daemon thread, so a livelocked loop fails the test instead of hanging the suite."""
    out = {}

    def target():
        try:
            out["value"] = run_virtual(coro)
        except BaseException as exc:  # noqa: BLE001 - handed back to the test
            out["error"] = exc

    th = threading.Thread(target=target, daemon=True)
    th.start()
    th.join(timeout_s)
    assert not th.is_alive(), "the virtual-time loop is stuck"
    if "error" in out:
        raise out["error"]
    return out["value"]


@pytest.mark.parametrize("days", [100, 365, 3650])
def test_very_long_runs_do_not_livelock(days):
    """Past 2**24 s, ``time + clock resolution`` rounds to ``time``; timers must still fire."""

    async def main():
        ticks = 0
        for _ in range(3):
            await asyncio.sleep(86400 * days / 3)
            ticks += 1
        return ticks, asyncio.get_running_loop().time()

    ticks, t = run_in_thread(main())
    assert ticks == 3
    assert t == pytest.approx(86400 * days, rel=1e-12)


def test_a_timer_due_exactly_now_runs_late_in_a_long_run():
    async def main():
        loop = asyncio.get_running_loop()
        await asyncio.sleep(2.0 ** 25)
        fut = loop.create_future()
        loop.call_at(loop.time(), fut.set_result, "ran")  # what the simulator does for an instant event
        first = await fut
        loop.call_later(0, lambda: None)
        await asyncio.sleep(1.0)
        return first, loop.time()

    first, t = run_in_thread(main())
    assert first == "ran" and t == pytest.approx(2.0 ** 25 + 1.0, rel=1e-12)


async def test_timers_fire_in_order_at_their_exact_times():
    loop = asyncio.get_running_loop()
    fired = []
    for t in (5.0, 0.5, 2.0, 2.0, 1e-3):
        loop.call_later(t, lambda t=t: fired.append((t, loop.time())))
    await asyncio.sleep(10)
    assert [t for t, _ in fired] == [1e-3, 0.5, 2.0, 2.0, 5.0]
    assert all(at == pytest.approx(t, abs=1e-12) for t, at in fired)


async def test_concurrent_sleepers_wake_at_their_own_times():
    loop = asyncio.get_running_loop()
    woke = {}

    async def sleeper(name, s):
        await asyncio.sleep(s)
        woke[name] = loop.time()

    t0 = loop.time()
    await asyncio.gather(sleeper("a", 30), sleeper("b", 10), sleeper("c", 20))
    assert {k: v - t0 for k, v in woke.items()} == {"a": 30.0, "b": 10.0, "c": 20.0}
    assert loop.time() - t0 == 30.0  # gather ended with the last sleeper, not later


async def test_repeated_short_sleeps_do_not_drift():
    t0 = clock.now()
    for _ in range(3000):
        await clock.sleep(0.1)
    assert clock.now() - t0 == pytest.approx(300.0, abs=1e-6)


async def test_ready_callbacks_run_before_time_advances():
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    for _ in range(100):
        await asyncio.sleep(0)
    assert loop.time() == t0
    loop.call_later(1.0, lambda: None)
    fut = loop.create_future()
    loop.call_soon(fut.set_result, "soon")
    assert await fut == "soon" and loop.time() == t0


# -- deadlock --------------------------------------------------------------------------


def test_waiting_for_a_future_nobody_resolves_raises_deadlock():
    async def stuck():
        await asyncio.sleep(42)
        await asyncio.get_running_loop().create_future()

    wall0 = time.perf_counter()
    with pytest.raises(DeadlockError) as info:
        run_virtual(stuck(), deadlock_grace_s=0.05)
    assert isinstance(info.value, HailError)
    assert "t=42.000" in str(info.value)
    assert time.perf_counter() - wall0 < 10.0  # it did not hang


def test_deadlock_between_two_tasks_is_reported():
    async def main():
        a, b = asyncio.Event(), asyncio.Event()

        async def first():
            await b.wait()
            a.set()

        async def second():
            await a.wait()
            b.set()

        await asyncio.gather(first(), second())

    with pytest.raises(DeadlockError, match="deadlocked"):
        run_virtual(main(), deadlock_grace_s=0.05)


def test_deadlock_error_inside_a_test_loop_fixture(virtual_run):
    async def stuck():
        await asyncio.Event().wait()

    with pytest.raises(DeadlockError):
        virtual_run(stuck())


# -- other threads -----------------------------------------------------------------------


def test_call_soon_threadsafe_from_a_thread_wakes_the_loop():
    async def main():
        loop = asyncio.get_running_loop()
        fut = loop.create_future()

        def worker():
            time.sleep(0.05)  # real time, while the loop has nothing else to do
            loop.call_soon_threadsafe(fut.set_result, 42)

        threading.Thread(target=worker, daemon=True).start()
        value = await fut
        return value, loop.time()

    # A grace far longer than the worker needs, so only a missing wake-up could fail this.
    value, t = run_virtual(main(), deadlock_grace_s=2.0)
    assert value == 42
    assert t == 0.0  # waiting on another thread does not advance virtual time


def test_executor_jobs_complete():
    async def main():
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(None, lambda: (time.sleep(0.02), "done")[1])

    assert run_virtual(main(), deadlock_grace_s=2.0) == "done"


def test_a_thread_slower_than_the_grace_is_reported_as_deadlock():
    timers = []

    async def main():
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        timer = threading.Timer(1.0, lambda: None if loop.is_closed() else loop.call_soon_threadsafe(fut.cancel))
        timer.daemon = True
        timers.append(timer)
        timer.start()
        await fut

    try:
        with pytest.raises(DeadlockError):
            run_virtual(main(), deadlock_grace_s=0.05)
    finally:
        for t in timers:
            t.cancel()


def test_new_virtual_loop_can_be_driven_by_hand():
    loop = new_virtual_loop()
    try:
        assert loop.virtual and loop.time() == 0.0
        loop.run_until_complete(asyncio.sleep(7.5))
        assert loop.time() == 7.5
    finally:
        loop.close()


# -- hail.clock ------------------------------------------------------------------------


async def test_clock_now_follows_the_loop_from_its_epoch():
    assert clock.now() == asyncio.get_running_loop().time()  # no epoch set: the loop's own zero
    await clock.sleep(12.5)
    clock.set_epoch()
    assert clock.now() == 0.0
    await clock.sleep(2.5)
    assert clock.now() == 2.5


async def test_sleep_until():
    clock.set_epoch()
    await clock.sleep_until(10.0)
    assert clock.now() == 10.0
    await clock.sleep_until(4.0)  # already past: returns at once
    assert clock.now() == 10.0
    await clock.sleep(-3)  # negative: no error, no wait
    assert clock.now() == 10.0


async def test_timeout_fires_after_exactly_that_much_loop_time():
    clock.set_epoch()
    with pytest.raises(TimeoutError):
        async with clock.timeout(5):
            await clock.sleep(60)
    assert clock.now() == 5.0
    async with clock.timeout(5):  # finishing in time is fine
        await clock.sleep(4.999)
    assert clock.now() == pytest.approx(9.999)
    async with clock.timeout(None):  # no limit
        await clock.sleep(1000)


async def test_wait_for():
    clock.set_epoch()

    async def answer(after_s):
        await clock.sleep(after_s)
        return "yes"

    assert await clock.wait_for(answer(3), 10) == "yes"
    assert clock.now() == 3.0
    with pytest.raises(TimeoutError):
        await clock.wait_for(answer(30), 10)
    assert clock.now() == 13.0
    assert await clock.wait_for(answer(100), None) == "yes"


def test_clock_needs_a_running_loop():
    with pytest.raises(RuntimeError):
        clock.now()


@pytest.mark.realtime
async def test_clock_follows_the_wall_on_an_ordinary_loop():
    loop = asyncio.get_running_loop()
    assert not is_virtual(loop) and not isinstance(loop, VirtualTimeLoop)
    clock.set_epoch()
    wall0 = time.monotonic()
    await clock.sleep(0.05)
    assert clock.now() >= 0.04
    assert time.monotonic() - wall0 >= 0.04
    with pytest.raises(TimeoutError):
        async with clock.timeout(0.02):
            await asyncio.Event().wait()  # on a real loop this just waits; the timeout ends it


# -- livelock --------------------------------------------------------------------------


def test_a_loop_that_spins_without_the_clock_advancing_raises_livelock():
    from hail.errors import LivelockError

    async def spin():
        await asyncio.sleep(5)
        while True:
            await asyncio.sleep(0)  # yields, but time never moves

    with pytest.raises(LivelockError, match="t=5.000"):
        run_in_thread(spin_main(spin, livelock_after_s=0.3))


def spin_main(spin, livelock_after_s):
    """A coroutine that runs ``spin`` on a loop with a short livelock threshold."""
    async def main():
        asyncio.get_running_loop().livelock_after_s = livelock_after_s
        await spin()
    return main()


@pytest.mark.slow  # waits on the wall-clock watchdog
def test_a_coroutine_that_never_yields_is_interrupted_as_a_livelock():
    from hail.errors import LivelockError

    async def never_yields():
        await asyncio.sleep(1)
        n = 0
        while True:  # one callback that never returns
            n += 1

    with pytest.raises(LivelockError):
        run_in_thread(spin_main(never_yields, livelock_after_s=0.5))


@pytest.mark.slow  # waits on the wall-clock watchdog
def test_a_signal_interrupts_a_coroutine_that_never_yields():
    import os
    import signal
    from hail.errors import LivelockError

    heard = []

    async def main():
        loop = asyncio.get_running_loop()
        loop.livelock_after_s = 30.0  # the watchdog is only a backstop: the signal must do it
        loop.add_signal_handler(signal.SIGINT, heard.append, "SIGINT")
        threading.Timer(1.5, os.kill, (os.getpid(), signal.SIGINT)).start()
        try:
            while True:
                pass
        except LivelockError as exc:
            await asyncio.sleep(0.1)  # let the loop hand the signal to its handler
            return str(exc)

    message = run_virtual(main())
    assert "SIGINT" in message and heard == ["SIGINT"]


def test_a_run_whose_algorithm_spins_ends_with_a_livelock_error(monkeypatch, tmp_path):
    import hail
    from hail import Algorithm
    from hail.config import parse_config
    from hail import vloop

    class Spin(Algorithm):
        async def run(self, ctx):
            while True:
                pass

    monkeypatch.setattr(vloop, "LIVELOCK_AFTER_S", 0.5)
    monkeypatch.setattr(hail.registry, "load_algorithm", lambda name, *a: Spin)
    cfg = parse_config({"world": {"origin": {"lat_deg": 0, "lon_deg": 0, "alt_m": 0}},
                        "vehicles": [{"id": "a", "driver": "sim", "start": [0, 0, 0]}],
                        "algorithm": {"name": "spin"}, "run": {"duration_s": 60, "seed": 1}})
    result = hail.run(cfg, log_dir=tmp_path)
    assert result.stopped_by == "error" and "livelocked" in result.error


# -- the lean paths match asyncio's ------------------------------------------------------


HANDLE_FIELDS = ("_callback", "_args", "_cancelled", "_loop", "_source_traceback", "_repr", "_context")


def _fields(handle):
    names = HANDLE_FIELDS + (("_when", "_scheduled") if isinstance(handle, asyncio.TimerHandle) else ())
    return {name: getattr(handle, name) for name in names}


def test_lean_handles_carry_the_fields_asyncio_would_give_them():
    import contextvars

    loop = new_virtual_loop()
    try:
        ctx = contextvars.copy_context()
        cb = print
        soon = loop.call_soon(cb, 1, 2, context=ctx)
        assert type(soon) is asyncio.Handle
        assert _fields(soon) == _fields(asyncio.Handle(cb, (1, 2), loop, ctx))
        timer = loop.call_at(3.0, cb, 1, context=ctx)
        assert isinstance(timer, asyncio.TimerHandle) and repr(timer).startswith("<TimerHandle when=3.0 ")
        reference = asyncio.TimerHandle(3.0, cb, (1,), loop, ctx)
        reference._scheduled = True
        assert _fields(timer) == _fields(reference)
        later = loop.call_later(2.5, cb)
        assert later.when() == 2.5 and isinstance(later._context, contextvars.Context)
        assert repr(soon) == repr(asyncio.Handle(cb, (1, 2), loop, ctx))
    finally:
        loop.close()


def test_lean_timer_cancel_keeps_the_cancelled_count_as_asyncio_does():
    loop = new_virtual_loop()
    try:
        timers = [loop.call_later(1.0 + i, print) for i in range(3)]
        timers[0].cancel()
        timers[0].cancel()  # twice: counted once
        assert loop._timer_cancelled_count == 1
        assert timers[0].cancelled() and timers[0]._callback is None and timers[0]._args is None
        loop.run_until_complete(asyncio.sleep(0))
        assert loop._timer_cancelled_count == 0 and len(loop._scheduled) == 2  # swept off the heap's top
        loop.run_until_complete(asyncio.sleep(2.5))  # timers[1] has run: off the heap
        assert not timers[1]._scheduled
        timers[1].cancel()
        assert loop._timer_cancelled_count == 0  # not counted: it was not in the heap
        timers[2].cancel()
        assert loop._timer_cancelled_count == 1
    finally:
        loop.close()


def test_the_loop_answers_get_debug_time_and_create_future_as_its_methods_would():
    loop = new_virtual_loop()
    try:
        assert loop.get_debug() is False
        loop.set_debug(True)
        assert loop.get_debug() is True
        loop.set_debug(False)
        loop.run_until_complete(asyncio.sleep(4.25))
        assert loop.time() == VirtualTimeLoop.time(loop) == 4.25
        fut = loop.create_future()
        assert type(fut) is asyncio.Future and fut.get_loop() is loop
    finally:
        loop.close()


def test_debug_mode_keeps_asyncio_checks_and_source_tracebacks():
    loop = new_virtual_loop()
    loop.set_debug(True)
    try:
        def here():
            return [loop.call_soon(print), loop.call_later(1, print), loop.call_at(2, print)]

        for handle in here():
            assert handle._source_traceback[-1].name == "here"  # it ends at the caller
            assert type(handle) in (asyncio.Handle, asyncio.TimerHandle)
        timer = loop.call_later(1, print)
        timer.cancel()
        assert timer._repr is not None  # debug mode keeps the cancelled handle's repr
        with pytest.raises(TypeError):
            loop.call_soon("not callable")
    finally:
        loop.close()
    with pytest.raises(RuntimeError, match="closed"):
        loop.call_soon(print)
    with pytest.raises(RuntimeError, match="closed"):
        loop.call_later(1, print)


def test_a_failing_callback_is_reported_as_handle_run_reports_it():
    loop = new_virtual_loop()
    seen = []
    loop.set_exception_handler(lambda lp, context: seen.append(context))
    try:
        def boom(x):
            raise ValueError(x)

        handle = loop.call_soon(boom, 7)
        ran = []
        loop.call_soon(ran.append, "next")  # the iteration goes on after the failure
        loop.run_until_complete(asyncio.sleep(0))
        assert ran == ["next"] and len(seen) == 1
        context = seen[0]
        assert set(context) == {"message", "exception", "handle"} and context["handle"] is handle
        assert context["message"].startswith("Exception in callback ") and "boom" in context["message"]
        assert isinstance(context["exception"], ValueError) and context["exception"].args == (7,)

        def stop():
            raise KeyboardInterrupt

        loop.call_soon(stop)
        with pytest.raises(KeyboardInterrupt):  # not reported: it stops the loop
            loop.run_until_complete(loop.create_future())
        assert len(seen) == 1
    finally:
        loop.close()


# -- clock.now() reads what the loop publishes ------------------------------------------------


def test_clock_now_is_the_loops_time_from_its_epoch_at_every_step():
    async def main():
        loop = asyncio.get_running_loop()
        seen = []

        def look():
            seen.append(clock.now() == loop.time() - loop._hail_epoch_s)

        assert clock.now() == 0.0
        clock.set_epoch()  # at 0
        await asyncio.sleep(3.0)
        look()
        clock.set_epoch()
        assert clock.now() == 0.0
        for t in (0.5, 0.25, 2.0 ** 25):  # the last one past 2**24 s, where the loop nudges its clock
            loop.call_later(t, look)
            await asyncio.sleep(t)
            look()
        loop.call_at(loop.time(), look)  # due exactly now, late in a long run
        await asyncio.sleep(0)
        await asyncio.sleep(0)
        look()
        return seen, clock.now(), loop.time()

    seen, now_s, time_s = run_in_thread(main())
    assert seen and all(seen)
    assert now_s == time_s - 3.0


def test_clock_now_is_per_thread_and_ends_with_the_loop():
    import concurrent.futures

    async def main(sleep_s):
        clock.set_epoch()
        for _ in range(20):
            await asyncio.sleep(sleep_s)
            await asyncio.sleep(0)  # let the other thread run in between
        return clock.now()

    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        runs = [pool.submit(run_virtual, main(s)) for s in (1.0, 3.0)]
        assert [r.result(timeout=20) for r in runs] == [20.0, 60.0]
    assert run_virtual(main(0.5)) == 10.0  # and one in this thread
    with pytest.raises(RuntimeError):
        clock.now()  # no loop runs here any more

    async def on_a_real_loop():
        before_s = asyncio.get_running_loop().time()
        now_s = clock.now()
        return before_s <= now_s <= asyncio.get_running_loop().time()

    real = asyncio.SelectorEventLoop()
    try:  # after a virtual loop ran in this thread, a real loop's clock
        assert not is_virtual(real) and real.run_until_complete(on_a_real_loop())
    finally:
        real.close()


def test_set_epoch_of_a_running_virtual_loop_from_another_thread_is_refused():
    async def main():
        loop = asyncio.get_running_loop()
        await asyncio.sleep(5)
        errors = []

        def other():
            try:
                clock.set_epoch(loop)
            except RuntimeError as exc:
                errors.append(exc)

        th = threading.Thread(target=other)
        th.start()
        th.join()
        return errors, clock.now()

    errors, now_s = run_virtual(main())
    assert len(errors) == 1 and now_s == 5.0


def test_set_epoch_before_the_loop_runs():
    loop = new_virtual_loop()
    try:
        loop.run_until_complete(asyncio.sleep(2.0))
        clock.set_epoch(loop)

        async def read():
            await asyncio.sleep(1.0)
            return clock.now()

        assert loop.run_until_complete(read()) == 1.0
    finally:
        loop.close()
