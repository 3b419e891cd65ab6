"""A ferry rides out its gate closing: one vehicle's lost link, or an operator taking its Autonomy Mode
off for a while, pauses that ferry only; it resumes its leg when Autonomy Mode is on again, the other
ferry carries on, and the run ends at its duration. Another refusal ends that ferry's program alone.
All on the mock driver (virtual time); the example's square of side 6 m, T = 45 s, s in [0.1, 0.5]."""

from __future__ import annotations

import math
from pathlib import Path
from typing import ClassVar

import pytest
import yaml

import hail
from hail import clock, registry
from hail.testing import MockDriver
from hail_algorithms.stigmergy import Stigmergy
from stigmergy_expect import assert_legs_follow_the_speeds, assert_none_missing_at_the_end
from operator_script import Operator

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "stigmergy.yaml"
S_MAX = 0.5
EDGE_M = 6.0
DURATION_S = 900.0
TELEMETRY_S = 0.5  # the mock's default telemetry period: arrivals are seen to within one sample


def mock_slack_s(speed_m_s: float) -> float:
    """An arrival is seen up to the tolerance (0.2 m, the radio range) early and one telemetry sample late."""
    return 0.2 / speed_m_s + TELEMETRY_S


class KeptStigmergy(Stigmergy):
    instances: ClassVar[list] = []

    def __init__(self, params):
        super().__init__(params)
        KeptStigmergy.instances.append(self)


class KeptMock(MockDriver):
    instances: ClassVar[list] = []

    def __init__(self, spec, context=None):
        super().__init__(spec, context)
        KeptMock.instances.append(self)


def vehicle(swarm, vid):
    return next(v for v in swarm if v.id == vid)


def run_example(vehicle_options=None, console=None):
    registry.register(registry.ALGORITHMS, "test-gate-stigmergy", KeptStigmergy)
    registry.register(registry.DRIVERS, "test-gate-mock", KeptMock)
    KeptStigmergy.instances.clear()
    KeptMock.instances.clear()
    data = yaml.safe_load(EXAMPLE.read_text())
    data["defaults"] = {"driver": "test-gate-mock"}
    data["algorithm"]["name"] = "test-gate-stigmergy"
    for v in data["vehicles"]:
        v["options"] = dict((vehicle_options or {}).get(v["id"], {}))
    result = hail.run(hail.parse_config(data), console=console)
    (algo,) = KeptStigmergy.instances
    drivers = {d.vehicle_id: d for d in KeptMock.instances}
    ferries = {f.agent.id: f for f in algo.ferries}
    return result, algo, ferries, drivers


def holds_before_the_end(driver) -> list[float]:
    return [c.time_s for c in driver.commands("hold") if c.time_s < DURATION_S]


def assert_alone_at_s_max(ferry, after_s):
    """Alone on the route, a lap (4 x 6 m at <= 0.5 m/s, >= 48 s) outlasts T = 45 s: every trail the ferry
    finds has decayed to zero, so by eq. (1) it flies at s_max and meets a user every 6 m / 0.5 m/s = 12 s
    (to within one telemetry sample either side, the mock's arrival resolution)."""
    contacts = [(t, level) for t, _, level in ferry.contacts if t > after_s]
    assert all(level == 0.0 for _, level in contacts)
    gaps = [b - a for (a, _), (b, _) in zip(contacts, contacts[1:])]
    assert gaps and all(abs(g - EDGE_M / S_MAX) <= 2 * TELEMETRY_S for g in gaps), gaps
    expected = (DURATION_S - after_s) / (EDGE_M / S_MAX)
    assert abs(len(contacts) - expected) <= 1.5, (len(contacts), expected)
    assert ferry.speeds[-1][1] == S_MAX


# -- one vehicle's link lost -----------------------------------------------------------------------


def test_a_lost_link_pauses_that_ferry_only_and_the_run_ends_at_its_duration():
    drop_s = 300.0
    result, algo, ferries, drivers = run_example({"ferry1": {"drop_link_at_s": drop_s}})
    assert result.stopped_by == "duration" and result.error is None
    assert result.run_time_s == pytest.approx(DURATION_S)
    lost, healthy = ferries["ferry1"], ferries["ferry2"]
    # The ferry whose link went silent stopped where its gate closed (telemetry older than 1 s), waiting.
    assert [t for t, _, _ in lost.contacts if t > drop_s] == []
    (paused_at, resumed_at), = lost.pauses
    assert paused_at == pytest.approx(drop_s + 0.5, abs=TELEMETRY_S) and resumed_at is None
    assert lost.failure is None
    # The other carried on, was never put on hold, and went on exchanging data with the users.
    assert healthy.pauses == [] and healthy.failure is None
    assert holds_before_the_end(drivers["ferry2"]) == []
    assert_legs_follow_the_speeds(healthy, mock_slack_s)
    assert_none_missing_at_the_end(healthy, DURATION_S, mock_slack_s)
    assert_alone_at_s_max(healthy, after_s=drop_s + 100.0)
    assert min(healthy.store.hwm.tolist()) > drop_s  # it still carries data generated after the drop, from every user
    assert result.algorithm["pauses"] == {"ferry1": 1} and "stopped" not in result.algorithm


def test_a_restored_link_and_autonomy_on_again_resume_the_ferry():
    drop_s, restore_s = 300.0, 400.0

    async def script(swarm):
        v = vehicle(swarm, "ferry1")
        await clock.sleep_until(drop_s)
        v.driver.drop_link()
        await clock.sleep_until(restore_s)
        v.driver.restore_link()
        while not v.ready:  # until fresh telemetry arrives
            await clock.sleep(TELEMETRY_S)
        v.set_autonomy(True)

    result, algo, ferries, drivers = run_example(console=Operator(script))
    assert result.stopped_by == "duration" and result.error is None
    lost = ferries["ferry1"]
    (paused_at, resumed_at), = lost.pauses
    assert drop_s < paused_at < drop_s + 2.0 and restore_s <= resumed_at <= restore_s + 2 * TELEMETRY_S
    # Back at work: from its first contact after resuming, one leg after another at the speeds it set, to the end.
    first = next(k for k, c in enumerate(lost.contacts) if c[0] > resumed_at)
    assert len(lost.contacts) - first >= 10
    assert_legs_follow_the_speeds(lost, mock_slack_s, first)
    assert_none_missing_at_the_end(lost, DURATION_S, mock_slack_s)
    assert holds_before_the_end(drivers["ferry2"]) == []


# -- the operator takes one vehicle's Autonomy Mode off for a while -----------------------------------


def test_autonomy_off_for_60_s_pauses_one_ferry_which_then_resumes_its_leg():
    off_s, on_s = 300.0, 360.0

    async def script(swarm):
        v = vehicle(swarm, "ferry1")
        await clock.sleep_until(off_s)
        v.set_autonomy(False)
        await clock.sleep_until(on_s)
        v.set_autonomy(True)

    result, algo, ferries, drivers = run_example(console=Operator(script))
    assert result.stopped_by == "duration" and result.error is None
    ferry, other = ferries["ferry1"], ferries["ferry2"]
    assert ferry.pauses == [(off_s, on_s)] and ferry.failure is None
    assert result.algorithm["pauses"] == {"ferry1": 1}
    # No contact while paused; the other ferry kept visiting users meanwhile, never held.
    assert [t for t, _, _ in ferry.contacts if off_s < t < on_s] == []
    assert_legs_follow_the_speeds(other, mock_slack_s)  # undisturbed: every leg in the time its speed implies
    assert_none_missing_at_the_end(other, DURATION_S, mock_slack_s)
    assert len([t for t, _, _ in other.contacts if off_s < t < on_s]) >= 60 / (EDGE_M / S_MAX)
    assert other.pauses == [] and holds_before_the_end(drivers["ferry2"]) == []
    # The leg it was flying is re-issued at the same speed, from where the gate left it holding.
    gotos = drivers["ferry1"].commands("goto")
    before = [c for c in gotos if c.time_s < off_s][-1]
    resumed = [c for c in gotos if c.time_s >= on_s][0]
    assert resumed.time_s == on_s
    assert resumed.args == before.args
    hold = [c for c in drivers["ferry1"].commands("hold") if c.time_s >= off_s][0]
    assert hold.time_s == off_s
    target, speed_m_s = before.args
    start = before.time_s
    # Where it held: along the leg from its start at the commanded speed, for off_s - start seconds.
    leg_from = [c for c in ferry.contacts if c[0] <= start][-1]  # the contact the leg started from
    travelled_m = speed_m_s * (off_s - start)
    remaining_m = math.dist(algo.polygon[leg_from[1]], target[:2]) - travelled_m
    assert 0 < remaining_m < EDGE_M
    first_after = [c for c in ferry.contacts if c[0] > on_s][0]
    assert algo.polygon[first_after[1]] == pytest.approx(target[:2])  # the user it was heading for
    arrival_s = on_s + remaining_m / speed_m_s
    # Within the arrival tolerance (0.2 m, the radio range) either end of the leg, and one telemetry sample.
    assert first_after[0] == pytest.approx(arrival_s, abs=TELEMETRY_S + 2 * 0.2 / speed_m_s)
    # Then it visits user after user to the end, in route order, one leg after another at the speeds it set.
    first = ferry.contacts.index(first_after)
    assert_legs_follow_the_speeds(ferry, mock_slack_s, first)
    assert_none_missing_at_the_end(ferry, DURATION_S, mock_slack_s)
    assert len(ferry.contacts) - first >= (DURATION_S - on_s) / (EDGE_M / 0.1)


# -- other refusals --------------------------------------------------------------------------------


def test_a_refusal_of_another_kind_ends_that_ferry_alone_with_its_reason():
    refused = {"reject": {"goto": "offboard refused"}}
    result, algo, ferries, drivers = run_example({"ferry1": refused})
    assert result.stopped_by == "duration" and result.error is None
    assert result.algorithm["stopped"] == {"ferry1": "goto: VEHICLE_REJECTED: offboard refused"}
    assert ferries["ferry1"].contacts == [] and ferries["ferry1"].pauses == []
    assert result.recorder.series("ferry_stopped", "ferry1") == [(pytest.approx(ferries["ferry1"].speeds[0][0]),
                                                                 "goto: VEHICLE_REJECTED: offboard refused")]
    assert_alone_at_s_max(ferries["ferry2"], after_s=100.0)


def test_when_every_ferry_is_refused_the_run_ends_with_the_reason():
    refused = {"reject": {"goto": "offboard refused"}}
    result, algo, ferries, drivers = run_example({"ferry1": refused, "ferry2": refused})
    assert result.stopped_by == "error"
    assert result.error == "goto: VEHICLE_REJECTED: offboard refused"
    assert result.run_time_s < 10.0
    assert sorted(result.algorithm["stopped"]) == ["ferry1", "ferry2"]
