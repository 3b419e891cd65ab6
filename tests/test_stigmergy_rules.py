"""The stigmergy rules (eqs. 1 and 2) and the analytical predictions (eqs. 3 and 4) against the paper's
calculated columns; then the rules as the running algorithm applies them, seen from what reached a
mock driver."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import ClassVar

import pytest
import yaml

import hail
from hail_algorithms.experiments.stigmergy.scenarios import square
from hail_algorithms.stigmergy import Stigmergy, rules
from hail_algorithms.stigmergy.analysis import dissemination_time, edge_lengths, final_speed, predict
from hail_algorithms.stigmergy.datastore import DeliveryLog
from hail_algorithms.stigmergy.nodes import UserNode
from hail import registry
from hail.testing import MockDriver
from stigmergy_expect import assert_contacts_follow_the_route

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "stigmergy.yaml"


# -- eq. (2): pheromone decay ----------------------------------------------------------------


@pytest.mark.parametrize("t, level", [(0.0, 1.0), (11.25, 0.75), (22.5, 0.5), (40.5, 0.1), (45.0, 0.0),
                                      (45.001, 0.0), (1e6, 0.0), (math.inf, 0.0)])
def test_pheromone_decays_linearly_to_zero_at_T(t, level):
    assert rules.pheromone(t, 45.0) == pytest.approx(level, abs=1e-12)


def test_pheromone_is_never_negative_and_never_rises():
    ts = [i * 0.37 for i in range(400)]
    levels = [rules.pheromone(t, 24.0) for t in ts]
    assert all(0.0 <= p <= 1.0 for p in levels)
    assert all(a >= b for a, b in zip(levels, levels[1:]))
    assert levels[-1] == 0.0 and levels[0] == 1.0


def test_a_user_node_starts_at_zero_and_resets_to_the_maximum_on_a_visit():
    user = UserNode(0, 4, decay_s=40.0, packet_period_s=1.0, log=DeliveryLog())
    assert user.pheromone(0.0) == 0.0 and user.pheromone(1000.0) == 0.0  # never visited: zero
    level, _ = user.visit(100.0, "ferry1", [0, 0, 0, 0])
    assert level == 0.0  # what the ferry read: the level before the reset
    assert user.pheromone(100.0) == 1.0  # reset to the maximum
    assert user.pheromone(110.0) == pytest.approx(0.75)
    level, _ = user.visit(130.0, "ferry2", [0, 0, 0, 0])
    assert level == pytest.approx(0.25)  # 30 s since ferry1's visit: 1 - 30/40
    assert user.pheromone(130.0) == 1.0
    level, _ = user.visit(200.0, "ferry1", [0, 0, 0, 0])
    assert level == 0.0  # 70 s > T
    assert user.visits == [(100.0, "ferry1"), (130.0, "ferry2"), (200.0, "ferry1")]


# -- eq. (1): the speed rule ---------------------------------------------------------------


@pytest.mark.parametrize("level, speed", [(1.0, 0.1), (0.0, 0.5), (0.5, 0.3), (0.25, 0.4), (0.9, 0.14)])
def test_speed_rule(level, speed):
    assert rules.speed_for(level, 0.1, 0.5) == pytest.approx(speed, abs=1e-12)


def test_speed_rule_is_linear_and_decreasing_in_the_pheromone():
    speeds = [rules.speed_for(i / 100, 57.7, 97.5) for i in range(101)]
    assert speeds[0] == pytest.approx(97.5) and speeds[-1] == pytest.approx(57.7)
    steps = [a - b for a, b in zip(speeds, speeds[1:])]
    assert all(s == pytest.approx((97.5 - 57.7) / 100) for s in steps)


# -- eq. (3): final speed, against Tables I and II -------------------------------------------


def uncapped(perimeter, n, s_min, s_max, decay_s):
    return (s_min + math.sqrt(s_min**2 + 4 * perimeter * (s_max - s_min) / (n * decay_s))) / 2


def test_eq3_table1_single_ferry_is_capped_at_s_max():
    s = final_speed(24.0, 1, 0.1, 0.5, 24.0)
    assert s == 0.5
    # Without the cap the formula would give the paper's 0.68 units/step, above s_max.
    assert round(uncapped(24.0, 1, 0.1, 0.5, 24.0), 2) == 0.68
    assert 24.0 / (1 * 24.0) > 0.5  # the paper's condition for the cap


def test_eq3_table1_two_ferries():
    s = final_speed(24.0, 2, 0.1, 0.5, 45.0)
    assert round(s, 2) == 0.38
    assert s == pytest.approx(uncapped(24.0, 2, 0.1, 0.5, 45.0))
    # The fixed point of the rules: one service interval P/(N s) of decay gives back speed s.
    interval = 24.0 / 2 / s
    assert rules.speed_for(rules.pheromone(interval, 45.0), 0.1, 0.5) == pytest.approx(s, abs=1e-12)


@pytest.mark.parametrize("n, s_min, s_max, decay_s, printed", [(2, 57.7, 97.5, 130.0, 91.3),
                                                               (3, 47.3, 91.5, 271.0, 64.2)])
def test_eq3_table2(n, s_min, s_max, decay_s, printed):
    s = final_speed(20000.0, n, s_min, s_max, decay_s)
    assert round(s, 1) == printed
    assert s_min < s < s_max
    interval = 20000.0 / n / s
    assert rules.speed_for(rules.pheromone(interval, decay_s), s_min, s_max) == pytest.approx(s, rel=1e-12)


def test_eq3_cap_boundary_is_continuous():
    # P / (N T) == s_max exactly: the formula itself gives s_max, so the two branches meet.
    s_max = 0.5
    decay_s = 24.0 / (1 * s_max)
    assert final_speed(24.0, 1, 0.1, s_max, decay_s) == pytest.approx(s_max)
    assert uncapped(24.0, 1, 0.1, s_max, decay_s) == pytest.approx(s_max)
    assert final_speed(24.0, 1, 0.1, s_max, decay_s * 1.01) < s_max
    assert final_speed(24.0, 1, 0.1, s_max, decay_s * 0.99) == s_max


# -- eq. (4) and the service time ---------------------------------------------------------------


def test_eq4_on_the_square_matches_the_tables():
    sq6, sq5k = square(6.0), square(5000.0)
    assert round(dissemination_time(sq6, 1, final_speed(24, 1, 0.1, 0.5, 24)), 2) == 60.00
    assert round(dissemination_time(sq6, 2, final_speed(24, 2, 0.1, 0.5, 45)), 2) == 63.09
    assert round(dissemination_time(sq5k, 2, final_speed(20000, 2, 57.7, 97.5, 130)), 1) == 219.2
    assert round(dissemination_time(sq5k, 3, final_speed(20000, 3, 47.3, 91.5, 271)), 1) == 285.4


@pytest.mark.parametrize("side, n, speed", [(6.0, 1, 0.5), (6.0, 2, 0.38), (5000.0, 3, 64.2)])
def test_eq4_reduces_to_the_papers_square_formula(side, n, speed):
    perimeter = 4 * side
    assert dissemination_time(square(side), n, speed) == pytest.approx((3 * side + 0.5 * perimeter / n) / speed)


def test_service_time_table2():
    p2 = predict(square(5000.0), 2, 57.7, 97.5, 130.0)
    p3 = predict(square(5000.0), 3, 47.3, 91.5, 271.0)
    assert round(p2.service_time, 1) == 109.6 and round(p3.service_time, 1) == 103.8
    assert p2.perimeter == 20000.0 and p2.separation == 10000.0
    assert p3.separation == pytest.approx(20000.0 / 3)
    assert round(p2.final_speed, 1) == 91.3 and round(p2.dissemination_time, 1) == 219.2
    assert set(p2.as_dict()) == {"perimeter", "separation", "final_speed", "service_time", "dissemination_time"}


def test_dissemination_time_on_a_triangle_by_hand():
    # Users at (0,0) -> (3,0) -> (0,4): edges 3, 5, 4; P = 12.
    tri = [(0.0, 0.0), (3.0, 0.0), (0.0, 4.0)]
    assert edge_lengths(tri) == [3.0, 5.0, 4.0]
    # A packet of user 0 rides 0 -> 1 -> 2 (3 + 5 = 8); of user 1, 1 -> 2 -> 0 (5 + 4 = 9);
    # of user 2, 2 -> 0 -> 1 (4 + 3 = 7): mean ride 8. It first waits half a service interval:
    # P / (2 N) = 12 / 4 = 3 with two ferries. At 0.5 m/s: (8 + 3) / 0.5 = 22.
    assert dissemination_time(tri, 2, 0.5) == pytest.approx(22.0)
    assert dissemination_time(tri, 1, 2.0) == pytest.approx((8 + 6) / 2.0)
    # Not the square's formula with L = P / 4 (that would be (9 + 3) / 0.5 = 24).
    assert dissemination_time(tri, 2, 0.5) != pytest.approx((3 * 3 + 3) / 0.5)


def test_dissemination_time_on_a_rectangle_by_hand():
    # The flights' 6.0 x 5.4 m rectangle: each ride is P minus the origin's incoming edge.
    rect = [(0.0, 0.0), (6.0, 0.0), (6.0, 5.4), (0.0, 5.4)]
    rides = [22.8 - 5.4, 22.8 - 6.0, 22.8 - 5.4, 22.8 - 6.0]
    assert dissemination_time(rect, 2, 0.5) == pytest.approx((sum(rides) / 4 + 22.8 / 4) / 0.5)


# -- the rules in the running algorithm, on the mock driver ------------------------------------------

S_MIN, S_MAX = 0.1, 0.5
# Table I's two cases: two ferries with T = 45 s (readings inside the decay) and one ferry with
# T = 24 s (a lap takes longer than T: the trail has always decayed to zero).
SCENARIOS = {"two-ferries": {"decay_s": 45.0, "initial_speeds": [0.3, 0.2]},
             "one-ferry": {"decay_s": 24.0, "initial_speeds": [0.3]}}


ALGORITHM_OF: dict[int, Stigmergy] = {}  # id(result) -> the algorithm instance of that run


class KeptStigmergy(Stigmergy):
    instances: ClassVar[list] = []

    def __init__(self, params):
        super().__init__(params)
        KeptStigmergy.instances.append(self)


class RecordingMock(MockDriver):
    """The mock driver, keeping every instance so the test can read what reached each vehicle."""

    instances: ClassVar[list] = []

    def __init__(self, spec, context=None):
        super().__init__(spec, context)
        RecordingMock.instances.append(self)


@pytest.fixture(scope="module", params=sorted(SCENARIOS))
def mock_run(request):
    scenario = SCENARIOS[request.param]
    registry.register(registry.DRIVERS, "test-rules-recording-mock", RecordingMock)
    registry.register(registry.ALGORITHMS, "test-rules-kept-stigmergy", KeptStigmergy)
    RecordingMock.instances.clear()
    KeptStigmergy.instances.clear()
    data = yaml.safe_load(EXAMPLE.read_text())
    # The ferries start on the ground: the launch takes each to its layer.
    data["defaults"] = {"driver": "test-rules-recording-mock", "options": {"telemetry_period_s": 0.05}}
    data["vehicles"] = data["vehicles"][:len(scenario["initial_speeds"])]
    for v in data["vehicles"]:
        v["start"] = [v["start"][0], v["start"][1], 0.0]
    data["algorithm"]["params"].update(scenario)
    data["algorithm"]["name"] = "test-rules-kept-stigmergy"
    data["run"].update(duration_s=600, autonomy="when_ready")
    data["run"]["launch"] = {"altitude_m": 1.0, "separation_m": 1.0, "stagger_s": 2.0}
    cfg = hail.parse_config(data)
    result = hail.run(cfg)
    drivers = {d.vehicle_id: d for d in RecordingMock.instances}
    assert len(drivers) == len(cfg.vehicles)
    (algo,) = KeptStigmergy.instances
    ALGORITHM_OF[id(result)] = algo
    return cfg, result, drivers


def user_at(cfg, xy) -> str:
    for node in cfg.ground_nodes:
        if math.dist(node.position[:2], xy) < 1e-9:
            return node.id
    raise AssertionError(f"goto target {xy} is no user's position")


def contacts_of(cfg, result, drivers):
    """Per ferry: [(t, user, pheromone read)] from the recorder and the gotos the driver received
    (contact k happens at the target of goto k)."""
    out = {}
    for vid, drv in drivers.items():
        gotos = drv.commands("goto")
        readings = result.recorder.series("pheromone", vid)
        assert len(gotos) in (len(readings), len(readings) + 1)
        out[vid] = [(t, user_at(cfg, gotos[k].args[0][:2]), level) for k, (t, level) in enumerate(readings)]
    return out


def test_mock_run_completes_with_many_contacts(mock_run):
    cfg, result, drivers = mock_run
    assert result.stopped_by == "duration" and result.error is None
    assert sorted(drivers) == [v.id for v in cfg.vehicles]
    # Every contact one leg after the last at the speed set there, seen up to the arrival tolerance (0.2 m)
    # early and one telemetry sample (0.05 s) late: the count is what the route and the speeds imply.
    starts = {v.id: tuple(v.start[:2]) for v in cfg.vehicles}
    algo = ALGORITHM_OF[id(result)]
    assert_contacts_follow_the_route(algo, starts, result.run_time_s, lambda v: 0.2 / v + 0.05)
    assert result.algorithm["contacts"] == sum(len(f.contacts) for f in algo.ferries)
    for drv in drivers.values():
        assert drv.commands("takeoff"), "the mock starts on the ground: the launch took it off"


def test_every_goto_uses_eq1_speed_for_the_previous_contacts_pheromone(mock_run):
    cfg, result, drivers = mock_run
    for i, (vid, drv) in enumerate(sorted(drivers.items())):
        gotos = drv.commands("goto")
        readings = result.recorder.series("pheromone", vid)
        requested = result.recorder.series("requested_speed_m_s", vid)
        assert len(readings) >= 30
        assert len(requested) == len(readings) + 1
        # Before any contact: the configured initial speed.
        initial = cfg.algorithm.params["initial_speeds"][i]
        assert gotos[0].args[1] == pytest.approx(initial) and requested[0][1] == pytest.approx(initial)
        for k, call in enumerate(gotos[1:], start=1):
            t_read, level = readings[k - 1]
            expected = S_MIN + (S_MAX - S_MIN) * (1.0 - level)  # eq. (1), written out
            assert call.args[1] == pytest.approx(expected, abs=1e-12), (vid, k)
            assert requested[k][1] == pytest.approx(expected, abs=1e-12)
            assert call.time_s == pytest.approx(t_read, abs=1e-9)  # set at the contact, then sent
            assert S_MIN - 1e-12 <= call.args[1] <= S_MAX + 1e-12
        # The route: user after user, in the configured order, at the ferry's layer.
        order = [n.id for n in cfg.ground_nodes]
        users = [user_at(cfg, c.args[0][:2]) for c in gotos]
        for a, b in zip(users, users[1:]):
            assert order.index(b) == (order.index(a) + 1) % len(order)
        assert len({round(c.args[0][2], 9) for c in gotos}) == 1


def test_pheromone_read_is_eq2_of_the_interval_since_the_previous_visit(mock_run):
    cfg, result, drivers = mock_run
    decay_s = cfg.algorithm.params["decay_s"]
    visits = defaultdict(list)  # user -> [(t, ferry, level read)]
    for vid, contacts in contacts_of(cfg, result, drivers).items():
        for t, user, level in contacts:
            visits[user].append((t, vid, level))
    assert sorted(visits) == [n.id for n in cfg.ground_nodes]
    seen = {"zero after a visit": 0, "partial": 0, "first": 0, "other ferry": 0, "same ferry": 0}
    for user, vs in visits.items():
        vs.sort()
        for j, (t, vid, level) in enumerate(vs):
            if j == 0:
                assert level == 0.0, "users start with zero pheromone"
                seen["first"] += 1
                continue
            t_prev, prev_vid, _ = vs[j - 1]
            expected = max(0.0, 1.0 - (t - t_prev) / decay_s)
            assert level == pytest.approx(expected, abs=1e-9), (user, j, t)
            seen["zero after a visit" if expected == 0 else "partial"] += 1
            seen["other ferry" if prev_vid != vid else "same ferry"] += 1
    assert seen["first"] == 4
    if len(drivers) == 2:  # readings inside the decay, the trail reset by either ferry
        assert seen["partial"] > 20 and seen["other ferry"] > 20
    else:  # a lap (>= 48 s) outlasts T = 24 s: every later reading is on the zero branch
        assert seen["zero after a visit"] > 20 and seen["partial"] == 0 and seen["same ferry"] > 20


def test_mock_run_converges_to_eq3(mock_run):
    cfg, result, drivers = mock_run
    predicted = final_speed(24.0, len(drivers), S_MIN, S_MAX, cfg.algorithm.params["decay_s"])
    # The mock's periodic telemetry rounds each arrival up to the next sample: a little slower.
    for vid in drivers:
        last = result.recorder.series("requested_speed_m_s", vid)[-1][1]
        assert last == pytest.approx(predicted, abs=0.02)
