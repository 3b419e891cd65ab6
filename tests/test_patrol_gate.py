"""Patrol rides out one vehicle's gate closing: the others' patrols are exactly those of an undisturbed
run, the paused vehicle resumes the waypoint it was flying to, and the run ends at its duration. Another
refusal ends that vehicle's patrol alone. The patrol example (three vehicles, a 40 m x 30 m rectangle,
2 m/s) on the simulator and on the mock driver, virtual time."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

import hail
from hail import clock
from operator_script import Operator

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "patrol.yaml"
SPEED_M_S = 2.0
TOLERANCE_M = 0.2  # PatrolParams' default arrival tolerance


def autonomy_off_between(vid, off_s, on_s):
    async def script(swarm):
        v = next(v for v in swarm if v.id == vid)
        await clock.sleep_until(off_s)
        v.set_autonomy(False)
        await clock.sleep_until(on_s)
        v.set_autonomy(True)
    return Operator(script)


def run(overrides=None, console=None):
    return hail.run(hail.load_config(EXAMPLE, overrides or {}), console=console)


def waypoints(result, vid):
    return result.recorder.series("waypoint", vid)


@pytest.mark.parametrize("driver", ["sim", "mock"])
def test_autonomy_off_for_a_minute_pauses_one_patrol_and_leaves_the_others_untouched(driver):
    off_s, on_s = 300.0, 360.0
    base = run({"defaults.driver": driver})
    result = run({"defaults.driver": driver}, console=autonomy_off_between("ferry1", off_s, on_s))
    assert result.stopped_by == "duration" and result.error is None
    for vid in ("ferry2", "ferry3"):
        assert waypoints(result, vid) == waypoints(base, vid)  # not one arrival moved
    before = [w for w in waypoints(result, "ferry1") if w[0] < off_s]
    assert before == [w for w in waypoints(base, "ferry1") if w[0] < off_s]
    assert [w for w in waypoints(result, "ferry1") if off_s <= w[0] < on_s] == []
    # It resumes the waypoint it was flying to; then every leg of the rectangle in turn, at 2 m/s.
    after = [w for w in waypoints(result, "ferry1") if w[0] >= on_s]
    heading = [w for w in waypoints(base, "ferry1") if w[0] >= off_s][0]
    assert after[0][1] == heading[1]
    remaining_m = (heading[0] - off_s) * SPEED_M_S  # what the undisturbed run still had to fly at off_s
    assert after[0][0] == pytest.approx(on_s + remaining_m / SPEED_M_S, abs=TOLERANCE_M / SPEED_M_S + 0.5)
    legs_m = [40.0, 30.0, 40.0, 30.0]
    for (t0, i0), (t1, i1) in zip(after, after[1:]):
        assert i1 == (i0 + 1) % 4
        assert t1 - t0 == pytest.approx(legs_m[i0] / SPEED_M_S, abs=0.5)
    assert result.algorithm["rejections"] == {"CANCELLED": 1}
    assert "stopped" not in result.algorithm


def test_a_lost_link_pauses_one_patrol_and_the_others_carry_on():
    drop = {"defaults.driver": "mock"}
    base = run(drop)
    result = hail.run(_with_options(hail.load_config(EXAMPLE, drop), "ferry1", {"drop_link_at_s": 300.0}))
    assert result.stopped_by == "duration" and result.error is None
    for vid in ("ferry2", "ferry3"):
        assert waypoints(result, vid) == waypoints(base, vid)
    assert [t for t, _ in waypoints(result, "ferry1") if t > 300.0] == []
    assert result.algorithm["rejections"] == {"CANCELLED": 1}


def test_a_refused_waypoint_ends_that_patrol_alone():
    cfg = _with_options(hail.load_config(EXAMPLE, {"defaults.driver": "mock"}), "ferry1",
                        {"reject": {"goto": "offboard refused"}})
    base = run({"defaults.driver": "mock"})
    result = hail.run(cfg)
    assert result.stopped_by == "duration" and result.error is None
    assert result.algorithm["stopped"] == {"ferry1": "goto: VEHICLE_REJECTED: offboard refused"}
    assert waypoints(result, "ferry1") == []
    for vid in ("ferry2", "ferry3"):
        assert waypoints(result, vid) == waypoints(base, vid)
    assert result.algorithm["total_arrivals"] == sum(len(waypoints(base, v)) for v in ("ferry2", "ferry3"))
    assert math.isclose(result.run_time_s, 900.0)


def _with_options(cfg: hail.Config, vid: str, options: dict) -> hail.Config:
    data = cfg.model_dump()
    for v in data["vehicles"]:
        if v["id"] == vid:
            v["options"] = {**v.get("options", {}), **options}
    return hail.parse_config(data)
