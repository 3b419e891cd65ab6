"""A run's life: ``build_run`` and its event stream, structured ends (no task left after success,
failure, interrupt; a cancellation from outside propagates), and the final hold or landing."""

from __future__ import annotations

import asyncio
import os
import signal

import pytest

import hail
from hail import Algorithm, build_run, clock, registry, run_virtual

FENCE = [[-10, -10], [50, -10], [50, 40], [-10, 40]]


@pytest.fixture
def algorithms():
    """Register test algorithms by name for the duration of one test."""
    local = {g: dict(v) for g, v in registry._local.items()}
    yield lambda name, cls: registry.register(registry.ALGORITHMS, name, cls)
    for g, v in local.items():
        registry._local[g].clear()
        registry._local[g].update(v)
        for key in [k for k in registry._loaded if k[0] == g and k[1] not in v]:
            del registry._loaded[key]


def config(algorithm: str, driver: str = "sim", params: dict | None = None, options: dict | None = None,
           **run) -> hail.Config:
    return hail.parse_config({
        "world": {"geofence": {"polygon": FENCE, "altitude_max_m": 30}},
        "defaults": {"driver": driver, "options": options or {}},
        "vehicles": [{"id": "a", "start": [0, 0, 0]}, {"id": "b", "start": [3, 0, 0]}],
        "algorithm": {"name": algorithm, "params": params or {}},
        "run": {"duration_s": 60, **run},
    })


class Wander(Algorithm):
    """Each vehicle flies out and back until the run ends; a helper task per vehicle."""

    async def run(self, ctx):
        async def legs(agent, k):
            await agent.wait_autonomous()
            while True:
                for x in (20.0, 0.0):
                    cmd = await agent.goto((x, 3.0 * k, agent.state.position.z), 2.0)
                    await cmd.arrived(timeout_s=60)
                    ctx.recorder.record("leg", x, agent.id)

        async with asyncio.TaskGroup() as group:
            for k, agent in enumerate(ctx.agents):
                group.create_task(legs(agent, k))


class Crash(Algorithm):
    async def run(self, ctx):
        await clock.sleep(5)
        raise RuntimeError("algorithm bug")


class Interrupt(Algorithm):
    async def run(self, ctx):
        await clock.sleep(5)
        os.kill(os.getpid(), signal.SIGINT)  # as Ctrl-C would
        await clock.sleep(1000)


async def _run_and_count_tasks_left(cfg, **kwargs):
    before = asyncio.all_tasks()
    result = await hail.run_async(cfg, **kwargs)
    left = [t for t in asyncio.all_tasks() - before if not t.done()]
    return result, left


@pytest.mark.parametrize("name, cls, stopped_by", [("t-wander", Wander, "duration"), ("t-crash", Crash, "error"),
                                                   ("t-interrupt", Interrupt, "interrupt")])
@pytest.mark.parametrize("driver", ["sim", "mock"])
def test_no_task_of_the_run_is_left_when_it_returns(algorithms, name, cls, stopped_by, driver):
    algorithms(name, cls)
    result, left = run_virtual(_run_and_count_tasks_left(config(name, driver)))
    assert result.stopped_by == stopped_by, result.error
    assert left == []


def test_an_interrupt_stops_the_run_with_every_vehicle_holding(algorithms):
    algorithms("t-interrupt", Interrupt)
    result = hail.run(config("t-interrupt", "mock"))
    assert result.stopped_by == "interrupt" and result.run_time_s < 60
    assert all(v["in_air"] for v in result.vehicles.values())


@pytest.mark.parametrize("how", ["timeout", "cancel"])
def test_a_cancellation_from_outside_propagates_after_a_clean_stop(algorithms, how):
    algorithms("t-wander", Wander)
    cfg = config("t-wander", "mock", duration_s=600)
    built = build_run(cfg)
    mocks = [v.driver for v in built.swarm]

    async def main():
        before = asyncio.all_tasks()
        if how == "timeout":
            with pytest.raises(TimeoutError):
                async with asyncio.timeout(40):
                    await hail.run_async(built)
        else:
            task = asyncio.get_running_loop().create_task(hail.run_async(built))
            await clock.sleep(40)
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task
        assert clock.now() < 600
        return [t for t in asyncio.all_tasks() - before if not t.done()]

    assert run_virtual(main()) == []
    for mock in mocks:  # every vehicle was brought to hold, then its driver closed
        assert mock.commands()[-1].command == "hold" and mock._closed


def test_build_run_gives_the_swarm_the_context_and_one_event_stream(algorithms):
    algorithms("t-wander", Wander)
    built = build_run(config("t-wander"))
    assert [v.id for v in built.swarm] == ["a", "b"]
    assert [a.id for a in built.context.agents] == ["a", "b"]
    assert built.context.recorder is built.recorder
    seen: list[tuple[str, dict]] = []
    built.events.listen(lambda kind, rec: seen.append((kind, rec)))
    result = hail.run(built)
    kinds = {k for k, _ in seen}
    assert {"state", "command", "event", "variable"} <= kinds
    legs = [r for k, r in seen if k == "variable" and r["name"] == "leg"]
    assert len(legs) == len(result.recorder.series("leg"))
    accepted_gotos = [r for k, r in seen if k == "command" and r["command"] == "goto" and r["accepted"]]
    assert len(accepted_gotos) == sum(v["accepted"] for v in result.vehicles.values()) - 2 * 3  # arm, takeoff, hold
    on = [r["vehicle"] for k, r in seen if k == "event" and r["event"] == "autonomy_on"]
    assert sorted(on) == ["a", "b"]


def test_a_slow_subscriber_drops_and_never_changes_the_run(algorithms):
    algorithms("t-wander", Wander)
    plain = hail.run(config("t-wander"))
    built = build_run(config("t-wander"))
    sub = built.events.subscribe(maxlen=5)  # never read during the run
    states = built.events.subscribe(["state"], maxlen=100, coalesce_states=True)
    watched = hail.run(built)
    assert watched.vehicles == plain.vehicles
    assert watched.recorder.series("leg") == plain.recorder.series("leg")
    assert sub.dropped > 0
    queued = []
    while (event := sub.get_nowait()) is not None:
        queued.append(event)
    assert len(queued) == 5
    latest = []
    while (event := states.get_nowait()) is not None:
        latest.append(event)
    # coalesced: at most one state per vehicle waits, the newest
    assert sorted(e.record["vehicle"] for e in latest) == ["a", "b"] and states.coalesced > 0
    for e in latest:
        assert e.record["state"].time_s == pytest.approx(watched.run_time_s)


def test_unknown_event_kinds_are_refused():
    with pytest.raises(ValueError, match="unknown event kinds"):
        hail.EventStream().subscribe(["states"])


class Hover(Algorithm):
    async def run(self, ctx):
        await clock.sleep(10_000)


@pytest.mark.parametrize("lag_s", [0.0, 0.5])
def test_on_stop_land_lands_even_when_the_gate_hold_is_slow(algorithms, lag_s):
    """The gate's closing hold must not override the land that follows it (a PX4 answers in ~0.1 s)."""
    algorithms("t-hover", Hover)
    result = hail.run(config("t-hover", "mock", options={"lag_s": lag_s}, on_stop="land", duration_s=30))
    assert result.stopped_by == "duration"
    assert all(not v["in_air"] for v in result.vehicles.values()), result.vehicles


def test_comms_contacts_are_in_the_event_stream_and_the_run_log(tmp_path):
    import json
    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "examples" / "stigmergy.yaml"
    built = build_run(hail.load_config(example, {"run.duration_s": 200}))
    seen = []
    built.events.listen(lambda kind, rec: seen.append(rec) if kind == "contact" else None)
    hail.run(built, log_dir=tmp_path)
    medium = built.context.comms
    assert medium.delivered > 0 and len(seen) == medium.delivered
    logged = [json.loads(line) for line in (tmp_path / "contacts.jsonl").read_text().splitlines()]
    assert logged == [{k: (v if k != "t" else pytest.approx(v)) for k, v in r.items()} for r in seen]
    nodes = set(medium.nodes())
    assert all(r["sender"] in nodes and r["receiver"] in nodes for r in logged)
    replies = [r for r in logged if r["reply_to"] is not None]
    assert replies and {r["reply_to"] for r in replies} <= {r["msg_id"] for r in logged}


def test_the_configured_readiness_hold_off_reaches_every_vehicle(algorithms):
    algorithms("t-hover", Hover)
    data = {"world": {"geofence": {"polygon": FENCE, "altitude_max_m": 30}, "readiness": {"hold_off_s": 2.5}},
            "vehicles": [{"id": "a", "start": [0, 0, 0]}, {"id": "b", "start": [3, 0, 0]}],
            "algorithm": {"name": "t-hover"}, "run": {"duration_s": 10}}
    built = build_run(hail.parse_config(data))
    assert [v._hold_off.hold_off_s for v in built.swarm] == [2.5, 2.5]
