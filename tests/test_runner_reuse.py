"""The main thread's virtual loop is reset and reused between runs (hail.vloop.run_reusing): a
reused loop is, to a run, a new one; a loop a run left anything on is closed, not reused."""

from __future__ import annotations

import asyncio
import multiprocessing
import signal

import pytest

from hail import vloop


async def _now_and_a_timer():
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    await asyncio.sleep(2.5)
    return t0, loop.time(), loop


def test_a_loop_left_clean_is_reused_from_time_zero():
    _, _, first = vloop.run_reusing(_now_and_a_timer())
    t0, t1, second = vloop.run_reusing(_now_and_a_timer())
    assert second is first and not first.is_closed()
    assert (t0, t1) == (0.0, 2.5)
    assert next(second._timer_seq) == 0 and second._scheduled == []


def test_a_cancelled_timer_left_behind_does_not_stop_the_reuse():
    async def leaves_a_cancelled_timer():
        loop = asyncio.get_running_loop()
        loop.call_later(100.0, lambda: None).cancel()
        return loop

    loop = vloop.run_reusing(leaves_a_cancelled_timer())
    assert vloop._spare.loop is loop and loop._scheduled == [] and loop._timer_cancelled_count == 0


def test_a_loop_with_a_task_left_is_closed_and_its_task_cancelled():
    seen = {}

    async def forever():
        try:
            await asyncio.sleep(1e6)
        except asyncio.CancelledError:
            seen["cancelled"] = True
            raise

    async def leaves_a_task():
        loop = asyncio.get_running_loop()
        seen["task"] = loop.create_task(forever())
        await asyncio.sleep(0)
        return loop

    loop = vloop.run_reusing(leaves_a_task())
    assert loop.is_closed() and seen["cancelled"] and vloop._spare.loop is not loop
    _, _, fresh = vloop.run_reusing(_now_and_a_timer())
    assert fresh is not loop


def test_a_run_that_failed_leaving_nothing_behind_is_followed_by_one_from_time_zero():
    async def fails():
        await asyncio.sleep(1.0)
        raise ValueError("boom")

    with pytest.raises(ValueError, match="boom"):
        vloop.run_reusing(fails())
    assert vloop.run_reusing(_now_and_a_timer())[:2] == (0.0, 2.5)


def test_ctrl_c_cancels_the_main_task_then_raises_keyboard_interrupt():
    steps = []

    async def interrupted():
        signal.raise_signal(signal.SIGINT)
        try:
            await asyncio.sleep(10.0)
        except asyncio.CancelledError:
            steps.append("cancelled")
            raise

    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with pytest.raises(KeyboardInterrupt):
        vloop.run_reusing(interrupted())
    assert steps == ["cancelled"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_another_thread_runs_on_a_fresh_loop():
    import threading

    out = {}
    kept = vloop.run_reusing(_now_and_a_timer())[2]
    t = threading.Thread(target=lambda: out.setdefault("r", vloop.run_reusing(_now_and_a_timer())))
    t.start()
    t.join()
    assert out["r"][:2] == (0.0, 2.5) and out["r"][2] is not kept and out["r"][2].is_closed()
    assert vloop._spare.loop is kept


def _in_child(parent_loop_id, queue):
    _, _, loop = vloop.run_reusing(_now_and_a_timer())
    queue.put((id(loop) != parent_loop_id, [id(lp) for lp in vloop._Spare.inherited] == [parent_loop_id]))


def test_a_forked_child_neither_uses_nor_closes_its_parents_loop():
    parent = vloop.run_reusing(_now_and_a_timer())[2]
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_in_child, args=(id(parent), queue))
    child.start()
    got = queue.get(timeout=60)
    child.join(60)
    assert got == (True, True)
    assert vloop._spare.loop is parent and not parent.is_closed()
    assert vloop.run_reusing(_now_and_a_timer())[:2] == (0.0, 2.5)  # its self-pipe still registered


def test_a_run_inside_a_running_loop_is_refused():
    async def nested():
        coro = _now_and_a_timer()
        with pytest.raises(RuntimeError, match="running event loop"):
            vloop.run_reusing(coro)

    asyncio.run(nested())


def test_a_run_on_a_reused_loop_gives_what_it_gives_on_a_fresh_one():
    import threading

    from hail_algorithms.experiments.stigmergy import experiment

    settings, _, _ = experiment.resolve(experiment.build_parser().parse_args(["--preset", "table1-n2"]))
    settings["duration"] = 120.0

    def summary(seed):
        _, out, error = experiment.run_one(0, experiment.run_kwargs(settings, seed))
        assert error is None, error
        return out

    first = summary(3)
    assert vloop._spare.loop is not None
    summary(4)  # another run on the same loop in between
    again = summary(3)
    fresh = {}
    t = threading.Thread(target=lambda: fresh.setdefault("s", summary(3)))  # a new loop of its own
    t.start()
    t.join()
    assert first == again == fresh["s"]
