"""Aggregation runs on the simulator: no coordination message, separation, bounds, dissemination, and the
shape of Table IV's results."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import pytest
import yaml

import hail
from hail_algorithms.aggregation import field
from hail_algorithms.aggregation.node import DATA, DATA_REPLY
from hail_algorithms.experiments.aggregation.scenarios import RUN_SECRET_ENV, run_secret, scenario_config

ROOT = Path(__file__).resolve().parents[1]
SIZES = [(1.25, 0.75), (2.5, 1.5), (3.75, 2.25), (5.0, 3.0)]


def fly(monkeypatch, size=(1.25, 0.75), seed=1, secret=None, params=None, comms=None, cycles=5):
    """One run; (run, result, events by kind)."""
    monkeypatch.setenv(RUN_SECRET_ENV, secret or run_secret(b"tests", seed))
    cfg = scenario_config(size_m=size, altitude_m=1.5, seed=seed, params=params, cycles=cycles)
    if comms:
        cfg["world"]["comms"].update(comms)
    run = hail.build_run(hail.parse_config(cfg))
    events = defaultdict(list)
    run.events.listen(lambda kind, record: events[kind].append(record))
    result = hail.run(run, stop_on_signals=False)
    assert result.stopped_by == "algorithm", result.error
    return run, result, events


def test_no_message_is_sent_for_coordination(monkeypatch):
    run, result, events = fly(monkeypatch)
    medium = run.context.comms
    contacts = events["contact"]
    assert {c["kind"] for c in contacts} == {DATA, DATA_REPLY}
    cycles = result.algorithm["cycles"]
    assert len(cycles) == 5
    # every message is a data exchange: one request and one reply per rendezvous, nothing else
    assert medium.sent == medium.delivered == len(contacts) == 2 * len(cycles)
    assert result.algorithm["messages"] == {"data": 5, "data_reply": 5, "medium_total": 10, "coordination": 0}
    # and each was sent at the tick the pair met, by a member of that pair
    ids = [a.id for a in run.context.agents]
    for row in cycles:
        sent = [c for c in contacts if c["t"] == row["met_s"]]
        pair = {ids[row["edge"]], ids[(row["edge"] + 1) % 4]}
        assert len(sent) == 2 and all({c["sender"], c["receiver"]} == pair for c in sent)


def test_the_rendezvous_happen_without_any_message_delivered(monkeypatch):
    """A medium that delivers nothing in time: no data moves, yet every vehicle still runs the same cycles,
    the pair flies to its meeting point and back: the schedule never needed a message."""
    run, result, events = fly(monkeypatch, comms={"association_delay_s": 1000.0},
                              params={"rendezvous_timeout_s": 8.0}, cycles=4)
    summary = result.algorithm
    assert summary["trackers_agree"]
    assert [r["timed_out"] for r in summary["cycles"]] == [True] * 4
    assert all(r["met_s"] is not None for r in summary["cycles"])  # they did meet
    assert all(c["kind"] == DATA for c in events["contact"])  # only data requests, never answered
    # the pair closed in to the repulsion's reach and no nearer than the safety distance
    near = field.near_cutoff_m(0.001, 0.0001)
    assert summary["safety_distance_m"] <= summary["min_separation_m"] < near


def _pairwise_min_from_states(events) -> float:
    at = defaultdict(dict)
    for rec in events["state"]:
        s = rec["state"]
        at[round(s.time_s, 6)][rec["vehicle"]] = s.position
    best = math.inf
    for positions in at.values():
        if len(positions) < 4:
            continue
        ps = list(positions.values())
        best = min(best, min(math.dist(ps[i], ps[j]) for i in range(4) for j in range(i + 1, 4)))
    return best


@pytest.mark.parametrize("size", SIZES)
def test_separation_holds_and_every_command_is_inside_the_fence_and_the_limits(monkeypatch, size):
    for seed in (1, 2):
        run, result, events = fly(monkeypatch, size=size, seed=seed)
        summary = result.algorithm
        safety = summary["safety_distance_m"]
        assert summary["min_separation_m"] >= safety
        assert _pairwise_min_from_states(events) >= summary["min_separation_m"] - 1e-9 >= safety
        limits = run.bounds.limits
        commands = [c for c in events["command"] if c["command"] == "set_velocity"]
        assert commands and all(c["accepted"] for c in commands)
        speeds = [math.hypot(*c["velocity"]) for c in commands]
        assert max(speeds) <= limits.max_speed_m_s
        assert max(abs(c["velocity"][2]) for c in commands) <= limits.max_vertical_speed_m_s
        fence = run.bounds.geofence
        assert all(fence.contains(rec["state"].position) for rec in events["state"])
        assert summary["outside_fence_samples"] == 0 and summary["rejected_commands"] == 0


def test_a_packet_reaches_all_four_vertices_long_short_long(monkeypatch):
    run, result, _ = fly(monkeypatch, seed=3)
    summary = result.algorithm
    algo = run.algorithm
    first_long = next(d for d in summary["disseminations"] if d["kind"] == "long")
    assert first_long["cycles"] == 3 and first_long["kinds"] == ["long", "short", "long"]
    origin, packet = first_long["origin"], first_long["packet"]
    assert packet >= 1
    assert all(node.store.hwm[origin] >= packet for node in algo.nodes)  # every vertex holds it
    rows = {r["index"]: r for r in summary["cycles"]}
    taken = [rows[first_long["first_cycle"] + k] for k in range(3)]
    # TotTD: the long-side cycle twice and the short-side cycle once
    assert summary["TotTD"] == pytest.approx(sum(r["end_s"] - r["start_s"] for r in taken))
    assert summary["TotTD"] == pytest.approx(sum(r["rendezvous_s"] + r["return_s"] for r in taken))
    # before the third cycle's meeting the last vertex did not hold it
    last = (origin + 3) % 4
    arrivals = [t for t, u, o, mark in algo.log.rows if u == last and o == origin and mark >= packet]
    assert min(arrivals) == taken[2]["met_s"]


def test_every_vehicle_derives_the_identical_schedule_and_another_secret_another(monkeypatch):
    run, result, _ = fly(monkeypatch, secret="one secret for every vehicle!")
    nodes = run.algorithm.nodes
    assert all(n.tracker.schedule is not nodes[0].tracker.schedule for n in nodes[1:])  # each its own
    assert all(n.tracker.schedule.first(20) == nodes[0].tracker.schedule.first(20) for n in nodes)
    assert result.algorithm["trackers_agree"]
    points = [r["meeting_point"] for r in result.algorithm["cycles"]]
    _, other, _ = fly(monkeypatch, secret="another secret for every one!")
    assert all(a != b for a, b in zip(points, [r["meeting_point"] for r in other.algorithm["cycles"]]))


def _means(monkeypatch, size, seeds=(1, 2, 3)):
    runs = [fly(monkeypatch, size=size, seed=s)[1].algorithm for s in seeds]
    return {k: sum(r[k] for r in runs) / len(runs) for k in ("RenTL", "RetTL", "RenTS", "RetTS", "TotTD")}


def test_the_results_have_the_shape_of_table_iv(monkeypatch):
    """Long-side rendezvous take longer than short-side ones, returns longer than rendezvous, and
    TotTD grows with the rectangle."""
    small, large = _means(monkeypatch, SIZES[0]), _means(monkeypatch, SIZES[3])
    for m in (small, large):
        assert m["RenTL"] > m["RenTS"]
        assert m["RetTL"] > m["RenTL"] and m["RetTS"] > m["RenTS"]
    assert large["TotTD"] > small["TotTD"]


def test_the_example_runs_and_validates(monkeypatch):
    data = yaml.safe_load((ROOT / "examples" / "aggregation.yaml").read_text())
    data["run"]["duration_s"] = 60
    data["run"]["progress"] = False
    monkeypatch.setenv("HAIL_AGGREGATION_SECRET", "the example's secret, 32 bytes..")
    result = hail.run(hail.parse_config(data), stop_on_signals=False)
    assert result.stopped_by == "duration"
    summary = result.algorithm
    assert len(summary["cycles"]) >= 4 and summary["messages"]["coordination"] == 0
    assert summary["min_separation_m"] >= summary["safety_distance_m"]
    assert summary["RenTL"] > summary["RenTS"] and summary["TotTD"] is not None


@pytest.mark.parametrize("mutate, fragment", [
    (lambda d: d["algorithm"]["params"].update(exchange_range_m=0.3), "repulsion's reach"),
    (lambda d: d["algorithm"]["params"].update(safety_distance_m=0.4), "repulsion's reach"),
    (lambda d: d["vehicles"].pop(), "one vehicle to each ground node"),
    (lambda d: d["world"]["geofence"].update(polygon=[[-0.1, -0.1], [2.6, -0.1], [2.6, 1.6], [-0.1, 1.6]]),
     "outside world.geofence"),
    (lambda d: d["world"]["comms"].update(range_m=0.2), "could not hear"),
    (lambda d: d["algorithm"]["params"].update(max_speed_m_s=3.0), "above world.limits.max_speed_m_s"),
    (lambda d: d["algorithm"]["params"].update(secret="x" * 20), "secret"),
])
def test_configurations_that_could_not_fly_are_refused(mutate, fragment):
    data = yaml.safe_load((ROOT / "examples" / "aggregation.yaml").read_text())
    mutate(data)
    with pytest.raises(hail.ConfigError, match=fragment):
        hail.parse_config(data)


def test_a_vehicle_whose_gate_closes_holds_and_its_tracker_stays_in_step(monkeypatch):
    """The operator takes uav2's Autonomy Mode off for 4 s in the middle of the run: uav2 holds, goes on
    observing, and resumes; every tracker still agrees, and the run does its five rendezvous."""
    from hail import clock
    from operator_script import Operator

    off_s, on_s = 6.0, 10.0
    seen = {}

    async def script(swarm):
        v = next(v for v in swarm if v.id == "uav2")
        await clock.sleep_until(off_s)
        v.set_autonomy(False)
        await clock.sleep(1.0)
        seen["speed"] = v.state.velocity.norm()
        await clock.sleep_until(on_s)
        v.set_autonomy(True)

    monkeypatch.setenv(RUN_SECRET_ENV, run_secret(b"tests", 1))
    cfg = hail.parse_config(scenario_config(size_m=(2.5, 1.5), altitude_m=1.5, seed=1))
    run = hail.build_run(cfg)
    result = hail.run(run, stop_on_signals=False, console=Operator(script))
    assert result.stopped_by == "algorithm", result.error
    summary = result.algorithm
    assert summary["pauses"] == {"uav2": 1} and "stopped" not in summary
    (paused, resumed), = next(n for n in run.algorithm.nodes if n.agent.id == "uav2").pauses
    assert off_s <= paused < off_s + 0.2 and on_s <= resumed < on_s + 0.2
    assert seen["speed"] == 0.0  # held while the gate was closed
    assert summary["trackers_agree"] and len(summary["cycles"]) == 5
    assert summary["min_separation_m"] >= summary["safety_distance_m"]
    assert summary["messages"]["coordination"] == 0
    (during,) = [r for r in summary["cycles"] if r["start_s"] <= off_s <= r["end_s"]]
    assert "uav2" in {f"uav{during['edge'] + 1}", f"uav{(during['edge'] + 1) % 4 + 1}"}  # its pair's cycle
    assert during["rendezvous_s"] > on_s - off_s  # it waited for uav2


def test_an_edge_beyond_the_attractions_reach_is_refused(monkeypatch):
    cfg = scenario_config(size_m=(100.0, 3.0), altitude_m=1.5, seed=1)
    with pytest.raises(hail.ConfigError, match="attraction's reach"):
        hail.parse_config(cfg)


def test_a_lossy_link_retries_the_exchange_and_still_sends_no_coordination(monkeypatch):
    """Log-normal fading at the meeting separation: requests and replies are lost and retried at the next
    ticks; every message the medium carried is still a data message, and every pair still swapped."""
    run, result, events = fly(monkeypatch, seed=4, comms={"model": "lognormal", "range_m": 0.5, "sigma_db": 8.0},
                              cycles=8)
    summary = result.algorithm
    medium = run.context.comms
    assert medium.sent > medium.delivered  # some were lost
    m = summary["messages"]
    assert m["medium_total"] == medium.sent == m["data"] + m["data_reply"] and m["coordination"] == 0
    assert m["data"] > len(summary["cycles"])  # retried
    assert all(not r["timed_out"] for r in summary["cycles"])
    assert {c["kind"] for c in events["contact"]} <= {DATA, DATA_REPLY}
    first_long = next(d for d in summary["disseminations"] if d["kind"] == "long")
    assert first_long["cycles"] == 3
