"""Vehicles fly the layer the launch gave them, not the altitude they happen to be at when autonomy opens,
and a launch that fails part-way still stops every vehicle it launched as ``run.on_stop`` says."""

from __future__ import annotations

from pathlib import Path

import pytest

import hail
from hail import CommandRejected, Reason, clock, registry
from hail.config import errors_of
from hail_drivers.sim import SimDriver

ROOT = Path(__file__).resolve().parents[1]
SHORT_M = 0.25  # within the launch's tolerance (0.3 m)


class StopsShort(SimDriver):
    """A vehicle whose takeoff levels off a little below the altitude asked for, as a GPS vehicle may."""

    async def takeoff(self, altitude_m: float) -> None:
        await super().takeoff(altitude_m - SHORT_M)


class PreflightChecks(SimDriver):
    """Refuses to arm for its first 7 s, as PX4 does after boot, with PX4's words."""

    async def arm(self) -> None:
        if clock.now() < 7.0:
            raise CommandRejected(Reason.VEHICLE_REJECTED, "Preflight Fail: heading estimate not stable", "arm")
        await super().arm()


class RefusesSecondTakeoff(SimDriver):
    """The second vehicle of the launch order refuses its takeoff (an autopilot that says no)."""

    async def takeoff(self, altitude_m: float) -> None:
        if self.vehicle_id == "ferry2":
            raise CommandRejected(Reason.VEHICLE_REJECTED, "takeoff altitude is not above home", "takeoff")
        await super().takeoff(altitude_m)


@pytest.fixture(autouse=True)
def drivers():
    registry.register(registry.DRIVERS, "stops-short", StopsShort)
    registry.register(registry.DRIVERS, "refuses-second-takeoff", RefusesSecondTakeoff)
    registry.register(registry.DRIVERS, "preflight-checks", PreflightChecks)


@pytest.mark.parametrize("example, overrides", [
    ("patrol.yaml", {"run.duration_s": 200}),
    ("stigmergy.yaml", {"run.duration_s": 300}),
])
def test_algorithms_fly_the_launch_layer_not_the_altitude_they_find(example, overrides):
    cfg = hail.load_config(ROOT / "examples" / example, {"defaults.driver": "stops-short", **overrides})
    the_run = hail.build_run(cfg)
    layers = the_run.swarm.launch_altitudes(cfg.run.launch.altitude_m, cfg.run.launch.separation_m,
                                            cfg.run.launch.highest_first)
    result = hail.run(the_run)
    assert result.stopped_by == "duration" and result.error is None
    for v in the_run.swarm:
        assert v.layer_m == layers[v.id]
        # launched SHORT_M low; the algorithm's gotos brought it up to its layer
        assert v.telemetry.position.z == pytest.approx(layers[v.id], abs=1e-6)


@pytest.mark.parametrize("on_stop, in_air", [("land", False), ("hold", True)])
def test_a_launch_that_fails_part_way_stops_every_vehicle_it_launched(tmp_path, on_stop, in_air):
    cfg = hail.load_config(ROOT / "examples" / "patrol.yaml", {"defaults.driver": "refuses-second-takeoff",
                                                               "run.on_stop": on_stop})
    the_run = hail.build_run(cfg)
    result = hail.run(the_run, log_dir=tmp_path)
    assert result.stopped_by == "error" and "takeoff altitude is not above home" in result.error
    first = next(v for v in the_run.swarm if v.id == "ferry1")
    assert first.telemetry.in_air is in_air
    last = [line for line in (tmp_path / "commands.jsonl").read_text().splitlines() if '"ferry1"' in line][-1]
    assert f'"command": "{on_stop}"' in last and '"accepted": true' in last


def test_a_layer_below_the_drivers_minimum_height_is_a_config_error_naming_vehicle_and_minimum():
    px4 = hail.load_config(ROOT / "examples" / "stigmergy_px4.yaml")  # valid as shipped
    assert px4.run.launch.altitude_m >= 3.0
    with pytest.raises(hail.ConfigError) as info:
        hail.load_config(ROOT / "examples" / "stigmergy_px4.yaml",
                         {"run.launch.altitude_m": 1.0, "run.launch.separation_m": 1.0})
    text = "\n".join(str(e) for e in errors_of(info.value))
    assert "run.launch: ferry2 would fly its layer at 1 m, below the 3 m that driver 'mavsdk' needs" in text
    assert "ferry1 would fly its layer at 2 m" in text
    # the option lowers it, per vehicle or for all
    cfg = hail.load_config(ROOT / "examples" / "stigmergy_px4.yaml",
                           {"run.launch.altitude_m": 1.0, "run.launch.separation_m": 1.0,
                            "defaults.options": {"min_height_m": 0.5}})
    assert cfg.run.launch.altitude_m == 1.0
    # the simulator has no minimum
    assert hail.load_config(ROOT / "examples" / "stigmergy.yaml", {"run.launch.altitude_m": 0.1})


@pytest.mark.parametrize("arm_timeout_s, ok", [(30.0, True), (5.0, False)])
def test_the_launch_asks_again_while_a_vehicle_refuses_to_arm_for_a_while(tmp_path, arm_timeout_s, ok):
    cfg = hail.load_config(ROOT / "examples" / "patrol.yaml", {"defaults.driver": "preflight-checks",
                                                               "run.duration_s": 120,
                                                               "run.launch.arm_timeout_s": arm_timeout_s})
    result = hail.run(cfg, log_dir=tmp_path)
    if ok:
        assert result.stopped_by == "duration" and result.error is None
        assert result.recorder.series("waypoint")  # they patrolled
    else:
        assert result.stopped_by == "error" and "Preflight Fail: heading estimate not stable" in result.error
