"""Convergence metrics on crafted sequences and on real runs, and the example configuration end to end on
the simulator and on the mock driver."""

from __future__ import annotations

import asyncio
import json
from collections import defaultdict
from pathlib import Path
from typing import ClassVar

import pytest

import hail
from hail_algorithms.experiments.stigmergy.scenarios import scenario_config, square
from hail_algorithms.stigmergy import Stigmergy
from hail_algorithms.stigmergy.analysis import final_speed, predict
from hail_algorithms.stigmergy.metrics import service_convergence_time, speed_convergence_time
from hail import cli, registry
from stigmergy_expect import assert_contacts_follow_the_route

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "stigmergy.yaml"


def visits_with_intervals(intervals, t0=0.0, ferry="f"):
    """A user's visit list whose successive service intervals are ``intervals``."""
    out, t = [(t0, ferry)], t0
    for iv in intervals:
        t += iv
        out.append((t, ferry))
    return out


# -- service convergence (the flights' rule) --------------------------------------------------------


def test_service_convergence_on_a_converging_sequence():
    # Intervals 50, 40, 33, 31, 31.5, 30.75: the first three successive ones within 1 s are
    # 31, 31.5, 30.75, i.e. the window ending with the 6th interval, at t = 216.25.
    visits = visits_with_intervals([50, 40, 33, 31, 31.5, 30.75, 31, 31])
    assert service_convergence_time([visits], 1, 1.0) == 216.25


def test_service_convergence_never():
    oscillating = visits_with_intervals([20, 40] * 20)
    assert service_convergence_time([oscillating], 1, 1.0) is None
    assert service_convergence_time([visits_with_intervals([30, 30])], 1, 1.0) is None  # too few laps
    assert service_convergence_time([[]], 1, 1.0) is None


def test_service_convergence_tolerance_boundary():
    at = visits_with_intervals([30.0, 31.0, 30.0])  # range exactly 1 s: converged
    assert service_convergence_time([at], 1, 1.0) == 91.0
    beyond = visits_with_intervals([30.0, 31.0 + 1e-9, 30.0])
    assert service_convergence_time([beyond], 1, 1.0) is None


def test_service_convergence_window_counts_laps_of_all_ferries():
    # With two ferries a lap is two intervals at a user: three laps are six intervals.
    visits = visits_with_intervals([10, 10, 10, 14, 10, 10, 10, 10, 10, 10])
    assert service_convergence_time([visits], 1, 1.0) == 30.0  # three intervals: the first three
    assert service_convergence_time([visits], 2, 1.0) == 104.0  # six: only after the 14 s one
    assert service_convergence_time([visits], 2, 1.0, laps=2) == 84.0


def test_service_convergence_is_the_latest_over_users():
    early = visits_with_intervals([30, 30, 30, 30])
    late = visits_with_intervals([50, 30, 30, 30], t0=5.0)
    assert service_convergence_time([early, late], 1, 1.0) == 145.0
    assert service_convergence_time([early, visits_with_intervals([10, 50] * 4)], 1, 1.0) is None


# -- speed convergence -------------------------------------------------------------------------------


def test_speed_convergence_on_a_converging_sequence():
    speeds = [(0.0, 0.5), (10.0, 0.3), (20.0, 0.401), (30.0, 0.3995), (40.0, 0.4)]
    assert speed_convergence_time([speeds], 0.002) == 20.0
    assert speed_convergence_time([speeds], 0.0001) == 40.0  # only the last one is that close
    assert speed_convergence_time([speeds], 0.2) == 0.0  # within the band all along


def test_speed_convergence_leaves_and_reenters_the_band():
    speeds = [(0.0, 0.4), (10.0, 0.4), (20.0, 0.45), (30.0, 0.4), (40.0, 0.4)]
    assert speed_convergence_time([speeds], 0.01) == 30.0  # the excursion at 20 restarts the clock


def test_speed_convergence_of_an_oscillation_is_only_its_last_sample():
    # Never settles: the only time after which it stays near its final value is the final sample.
    speeds = [(10.0 * i, 0.1 if i % 2 else 0.5) for i in range(20)]
    assert speed_convergence_time([speeds], 0.01) == 190.0
    assert speed_convergence_time([speeds, []], 0.01) is None  # a ferry without speeds: unknown


def test_speed_convergence_tolerance_boundary():
    speeds = [(0.0, 0.25), (5.0, 0.5)]  # exactly 0.25 from the final value: inside the band
    assert speed_convergence_time([speeds], 0.25) == 0.0
    assert speed_convergence_time([[(0.0, 0.25 - 1e-9), (5.0, 0.5)]], 0.25) == 5.0


def test_speed_convergence_is_the_latest_over_ferries():
    a = [(0.0, 0.3), (10.0, 0.38), (20.0, 0.38)]
    b = [(0.0, 0.5), (15.0, 0.45), (25.0, 0.38), (35.0, 0.38)]
    assert speed_convergence_time([a, b], 0.005) == 25.0
    assert speed_convergence_time([a], 0.005) == 10.0


# -- convergence on real runs: Table I, two ferries ---------------------------------------------------

SEEDS = list(range(10))


@pytest.fixture(scope="module")
def table1_n2_runs():
    out = {}
    for seed in SEEDS:
        data = scenario_config(polygon=square(6.0), ferries=2, s_min=0.1, s_max=0.5, decay_s=45.0,
                               duration_s=900.0, seed=seed, contact_range_m=0.2)
        out[seed] = hail.run(hail.parse_config(data))
    return out


@pytest.mark.parametrize("seed", SEEDS)
def test_table1_n2_run_converges_to_the_prediction(table1_n2_runs, seed):
    result = table1_n2_runs[seed]
    s = result.algorithm
    assert result.stopped_by == "duration" and result.error is None
    predicted = final_speed(24.0, 2, 0.1, 0.5, 45.0)
    assert s["predicted"]["final_speed"] == pytest.approx(predicted)
    for v in s["final_speeds"]:
        assert v == pytest.approx(predicted, abs=1e-3)
    assert s["speed_convergence_time"] is not None and s["speed_convergence_time"] < 600.0
    assert s["separation"] == pytest.approx(12.0, abs=0.05)
    assert s["convergence_time"] is not None and s["convergence_time"] < 900.0
    assert s["service_time"] == pytest.approx(24.0 / 2 / predicted, rel=0.01)


@pytest.mark.parametrize("seed", SEEDS[:3])
def test_speeds_stay_in_the_band_after_the_reported_convergence(table1_n2_runs, seed):
    result = table1_n2_runs[seed]
    t_conv = result.algorithm["speed_convergence_time"]
    band = 0.02 * (0.5 - 0.1)  # the default band
    outside_before = False
    for vid in ("ferry1", "ferry2"):
        series = result.recorder.series("requested_speed_m_s", vid)
        final = series[-1][1]
        after = [v for t, v in series if t >= t_conv]
        assert len(after) >= 10
        assert all(abs(v - final) <= band for v in after)
        outside_before |= any(abs(v - final) > band for t, v in series if t < t_conv)
    # The reported time is when the last ferry settled: someone was outside the band before it.
    assert outside_before


def test_single_ferry_runs_at_s_max():
    # Table I, N = 1: P / (N T) = 1 > s_max, so the ferry always finds a decayed trail.
    data = scenario_config(polygon=square(6.0), ferries=1, s_min=0.1, s_max=0.5, decay_s=24.0,
                           duration_s=900.0, seed=3, contact_range_m=0.2)
    s = hail.run(hail.parse_config(data)).algorithm
    assert s["final_speeds"] == [pytest.approx(0.5)]
    assert s["service_time"] == pytest.approx(48.0, rel=1e-3)
    assert s["separation"] is None
    assert s["dissemination_time"] == pytest.approx(60.0, rel=0.1)


# -- the example configuration -----------------------------------------------------------------------


class KeptStigmergy(Stigmergy):
    instances: ClassVar[list] = []

    def __init__(self, params):
        super().__init__(params)
        KeptStigmergy.instances.append(self)


def run_example_kept(overrides=None):
    registry.register(registry.ALGORITHMS, "test-runs-kept-stigmergy", KeptStigmergy)
    KeptStigmergy.instances.clear()
    cfg = hail.load_config(EXAMPLE, {"algorithm.name": "test-runs-kept-stigmergy", **(overrides or {})})
    result = hail.run(cfg)
    (algo,) = KeptStigmergy.instances
    starts = {v.id: tuple(v.start[:2]) for v in cfg.vehicles}
    return cfg, result, algo, starts


def test_example_runs_on_the_simulator_and_converges():
    cfg, result, algo, starts = run_example_kept()
    s = result.algorithm
    assert result.clock == "virtual" and result.stopped_by == "duration" and result.error is None
    assert result.run_time_s == pytest.approx(900.0)
    polygon = [tuple(n.position[:2]) for n in cfg.ground_nodes]
    p = cfg.algorithm.params
    pred = predict(polygon, len(cfg.vehicles), p["s_min"], p["s_max"], p["decay_s"])
    assert s["predicted"] == pytest.approx(pred.as_dict())
    assert abs(s["final_speed"] - pred.final_speed) <= 0.005
    assert s["separation"] == pytest.approx(pred.separation, abs=0.05)
    assert s["dissemination_time"] == pytest.approx(pred.dissemination_time, rel=0.05)
    # The simulator's kinematics are exact: every contact comes one leg after the last at the speed set
    # there, so the count (57 each: ~900 s / (6 m / 0.38 m/s) after the transient) is exactly implied.
    assert_contacts_follow_the_route(algo, starts, result.run_time_s, lambda v: 1e-9)
    assert s["contacts"] == sum(len(f.contacts) for f in algo.ferries) == 114
    assert set(result.recorder.names) >= {"pheromone", "requested_speed_m_s"}
    json.dumps(s)  # the summary is plain data (it is printed and logged)


def test_example_on_the_mock_driver_completes():
    cfg, result, algo, starts = run_example_kept({"defaults.driver": "mock"})
    assert {cfg.driver_of(v) for v in cfg.vehicles} == {"mock"}
    assert result.clock == "virtual" and result.stopped_by == "duration" and result.error is None
    # The mock sees an arrival up to the tolerance (0.2 m, the radio range) early and up to one telemetry
    # sample (0.5 s) late: each contact within that of the exact leg time, and none missing or extra.
    assert_contacts_follow_the_route(algo, starts, result.run_time_s, lambda v: 0.2 / v + 0.5)
    assert result.algorithm["contacts"] == sum(len(f.contacts) for f in algo.ferries)
    # The mock's arrivals are rounded to its telemetry: near the prediction, not on it.
    assert result.algorithm["final_speed"] == pytest.approx(result.algorithm["predicted"]["final_speed"], abs=0.03)
    assert all(v["in_air"] for v in result.vehicles.values())


def test_example_through_the_command_line_on_the_mock(tmp_path, capsys):
    code = cli.main(["run", str(EXAMPLE), "--driver", "mock", "--duration", "300", "--log-dir", str(tmp_path),
                     "-q"])
    assert code == 0
    out = capsys.readouterr().out
    assert "stopped by duration" in out and "contacts:" in out and "final_speed:" in out
    variables = (tmp_path / "variables.jsonl").read_text().splitlines()
    rows = [json.loads(line) for line in variables]
    pheromone = [r for r in rows if r["name"] == "pheromone"]
    assert pheromone and all("user" in r and 0.0 <= r["value"] <= 1.0 for r in pheromone)


def test_example_with_lognormal_shadowing_on_the_mock_driver():
    """With fading, a ferry that arrives at the edge of the range (the mock's arrivals are its telemetry
    samples) loses some requests or replies: the visit is retried, and counted once."""
    registry.register(registry.ALGORITHMS, "test-runs-kept-stigmergy", KeptStigmergy)
    KeptStigmergy.instances.clear()
    cfg = hail.load_config(EXAMPLE, {"defaults.driver": "mock", "world.comms.model": "lognormal",
                                     "algorithm.name": "test-runs-kept-stigmergy"})
    result = hail.run(cfg)
    assert result.stopped_by == "duration", result.error
    (algo,) = KeptStigmergy.instances
    decay_s = algo.params.decay_s
    by_pair = defaultdict(list)  # (user, ferry) -> visit times at the user
    for u, user in enumerate(algo.users):
        for j, (t, fid) in enumerate(user.visits):
            prev = user.visits[j - 1][0] if j else None
            level = 0.0 if prev is None else max(0.0, 1.0 - (t - prev) / decay_s)
            by_pair[(u, fid)].append((t, level))
    retried = 0
    for f in algo.ferries:
        contacts = defaultdict(list)
        for t, u, level in f.contacts:
            contacts[u].append((t, level))
        for u, cs in contacts.items():
            visits = by_pair[(u, f.agent.id)]
            assert len(visits) in (len(cs), len(cs) + 1)  # + 1: a visit whose reply was still pending at the end
            for (t_contact, level), (t_visit, expected) in zip(cs, visits):
                assert level == pytest.approx(expected, abs=1e-9)
                assert t_contact >= t_visit
                retried += t_contact > t_visit
    assert retried > 0, "no exchange was retried: the test did not exercise a lossy link"
    assert result.algorithm["contacts"] > 50
    assert result.algorithm["final_speed"] == pytest.approx(result.algorithm["predicted"]["final_speed"], abs=0.03)


# -- watching the links does not change the run -------------------------------------------------------


class WatchedStigmergy(Stigmergy):
    """Stigmergy with an observer beside it, like a GUI drawing who hears whom: on every state of every
    vehicle it asks the medium ``neighbours`` of every node and ``can_reach`` for every pair."""

    instances: ClassVar[list] = []
    observe: ClassVar[bool] = True

    def __init__(self, params):
        super().__init__(params)
        self.answers = {True: 0, False: 0}
        WatchedStigmergy.instances.append(self)

    async def run(self, ctx):
        self.medium = ctx.comms
        async with asyncio.TaskGroup() as tg:
            for agent in ctx.agents:
                tg.create_task(self._watch(ctx, agent))
            await super().run(ctx)

    async def _watch(self, ctx, agent):
        nodes = ctx.comms.nodes()
        async for _ in agent.states():  # the same subscription with or without observing
            if not self.observe:
                continue
            for a in nodes:
                ctx.comms.neighbours(a)
                for b in nodes:
                    for _ in range(3):
                        self.answers[ctx.radio(a).can_reach(b)] += 1


class UnwatchedStigmergy(WatchedStigmergy):
    observe = False


def lognormal_run(name, cls):
    registry.register(registry.ALGORITHMS, name, cls)
    WatchedStigmergy.instances.clear()
    cfg = hail.load_config(EXAMPLE, {"defaults.driver": "mock", "world.comms.model": "lognormal",
                                     "world.comms.sigma_db": 6.0, "algorithm.name": name, "run.duration_s": 600})
    result = hail.run(cfg)
    (algo,) = WatchedStigmergy.instances
    return result, algo


def test_observing_the_links_leaves_a_lognormal_run_bit_identical():
    plain, quiet = lognormal_run("test-runs-unwatched", UnwatchedStigmergy)
    watched, seen = lognormal_run("test-runs-watched", WatchedStigmergy)
    assert plain.stopped_by == watched.stopped_by == "duration"
    assert quiet.answers == {True: 0, False: 0}
    assert seen.answers[True] > 1000 and seen.answers[False] > 1000  # it watched, and links came and went
    assert watched.algorithm == plain.algorithm  # the summary, dissemination times and all
    assert [f.contacts for f in seen.ferries] == [f.contacts for f in quiet.ferries]
    assert [u.visits for u in seen.users] == [u.visits for u in quiet.users]
    assert seen.log.rows == quiet.log.rows  # every delivery, when and to whom
    assert (seen.medium.sent, seen.medium.delivered) == (quiet.medium.sent, quiet.medium.delivered)
    assert seen.medium.delivered < seen.medium.sent  # the fading did lose transmissions
    for name in ("pheromone", "requested_speed_m_s"):
        assert watched.recorder.series(name) == plain.recorder.series(name)
