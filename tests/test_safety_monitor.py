"""The safety monitor on telemetry (hail.safety_monitor), on virtual time: a driver fault carries a
vehicle out of the fence or too fast, the gate closes with the reason and the measured value, the
vehicle is brought back inside to its layer and Autonomy Mode resumes; no trip for a vehicle flying
normally near the edge; the persistence windows; the operator takes over."""

from __future__ import annotations

import asyncio
import csv
import json
import math

import pytest
from pydantic import Field

import hail
from hail import Algorithm, CommandRejected, Reason, build_run, clock, registry, run_virtual
from hail.bounds import Geofence
from hail.errors import CommandCancelled
from hail.safety_monitor import SafetySettings, outside_m, recovery_point
from hail.testing import MockDriver
from hail.types import Telemetry, Vec3
from hail.vehicle import Vehicle
from hail_drivers.sim.driver import SimDriver

FENCE = [[-10, -10], [20, -10], [20, 20], [-10, 20]]
X_MAX_M = 20.0
ALT_MAX_M = 30.0


class FaultySim(SimDriver):
    """The simulator with a faulty autopilot: its first ``fault_commands`` gotos fly ``overshoot_m``
    past the target and ``speed_factor`` times faster than commanded."""

    name = "sim-faulty"

    class Options(SimDriver.Options):
        overshoot_m: float = Field(0.0, ge=0)
        speed_factor: float = Field(1.0, gt=0)
        fault_commands: int = Field(1, ge=0)

    def __init__(self, spec, context):
        super().__init__(spec, context)
        self.faulty = 0

    async def goto(self, target, speed_m_s):
        o = self.opts
        if self.faulty < o.fault_commands:
            self.faulty += 1
            here = self.sample().position
            d = Vec3(*target) - here
            if d.norm() > 0:
                target = Vec3(*target) + d.scale(o.overshoot_m / d.norm())
            speed_m_s *= o.speed_factor
        await super().goto(target, speed_m_s)


class Legs(Algorithm):
    """Each vehicle flies out to x = params['x'] and back, forever (``dwell_s`` at each end), riding
    out a closed gate."""

    async def run(self, ctx):
        async def fly(agent):
            k = 0
            while True:
                try:
                    await agent.wait_autonomous()
                    z = getattr(agent, "layer_m", None) or agent.state.position.z
                    x = ctx.params["x"] if k % 2 == 0 else 0.0
                    cmd = await agent.goto((x, 0.0, z), ctx.params.get("speed_m_s", 2.0))
                    await cmd.arrived(timeout_s=120)
                    ctx.recorder.record("leg", k, agent.id)
                    await clock.sleep(ctx.params.get("dwell_s", 0.0))
                    k += 1
                except CommandRejected as exc:
                    if not isinstance(exc, CommandCancelled) and exc.reason is not Reason.NOT_AUTONOMOUS:
                        raise
                    await clock.sleep(0.5)

        async with asyncio.TaskGroup() as group:
            for agent in ctx.agents:
                group.create_task(fly(agent))


@pytest.fixture
def plugins():
    """Register test drivers and algorithms for one test."""
    local = {g: dict(v) for g, v in registry._local.items()}
    registry.register(registry.DRIVERS, "sim-faulty", FaultySim)
    registry.register(registry.ALGORITHMS, "t-legs", Legs)
    yield
    for g, v in local.items():
        registry._local[g].clear()
        registry._local[g].update(v)
        for key in [k for k in registry._loaded if k[0] == g and k[1] not in v]:
            del registry._loaded[key]


def config(driver="sim-faulty", options=None, x=15.0, safety=None, limits=None, duration_s=120.0,
           speed_m_s=2.0, log_dir=None, dwell_s=0.0) -> hail.Config:
    return hail.parse_config({
        "world": {"geofence": {"polygon": FENCE, "altitude_max_m": ALT_MAX_M},
                  "limits": limits or {"max_speed_m_s": 3.0, "max_vertical_speed_m_s": 3.0},
                  "safety": safety or {}},
        "defaults": {"driver": driver, "options": options or {}},
        "vehicles": [{"id": "a", "start": [0, 0, 0]}],
        "algorithm": {"name": "t-legs", "params": {"x": x, "speed_m_s": speed_m_s, "dwell_s": dwell_s}},
        "run": {"duration_s": duration_s, "launch": {"altitude_m": 10.0}, "log": {"dir": log_dir}},
    })


def read_log(folder, name):
    with open(folder / f"{name}.jsonl") as f:
        return [json.loads(line) for line in f]


def events_of(folder, kind=None):
    return [e for e in read_log(folder, "events") if kind is None or e["event"] == kind]


def check_recovered(folder, reason, result):
    """The common essentials of a trip and its recovery, read from the run log."""
    events = events_of(folder)
    trips = [e for e in events if e["event"] == "safety_trip"]
    assert len(trips) == 1, trips
    trip = trips[0]
    assert trip["reason"] == reason
    off = [e for e in events if e["event"] == "autonomy_off" and e["t"] >= trip["t"]][0]
    assert off["detail"].startswith(f"{reason}: ")
    recovered = [e for e in events if e["event"] == "safety_recovered"]
    assert len(recovered) == 1 and recovered[0]["t"] >= trip["t"]
    resumed = [e for e in events if e["event"] == "autonomy_on" and e["t"] >= recovered[0]["t"]]
    assert resumed, "Autonomy Mode did not resume"
    commands = read_log(folder, "commands")
    safety = [c for c in commands if c["path"] == "safety"]
    assert safety and all(c["accepted"] for c in safety), safety
    assert safety[0]["command"] == "hold"
    legs_after = [t for t, _ in result.recorder.series("leg", "a") if t > resumed[0]["t"]]
    assert legs_after, "the algorithm did not carry on after the recovery"
    return trip, safety


def test_an_overshoot_out_of_the_fence_trips_and_the_vehicle_comes_back_to_its_layer(plugins, tmp_path):
    # The first goto (to x = 15) flies 8 m past its target: to x = 23, 3 m outside the fence.
    result = hail.run(config(options={"overshoot_m": 8.0}, log_dir=str(tmp_path)))
    assert result.stopped_by == "duration", result.error
    trip, safety = check_recovered(tmp_path, "OUT_OF_BOUNDS", result)
    assert trip["value"] == pytest.approx(3.0, abs=1e-6)
    assert trip["detail"].startswith("3.00 m outside the geofence at (23.0, 0.0, 10.0)")
    gotos = [c for c in safety if c["command"] == "goto"]
    # Back inside, inset by recovery_inset_m (1 m), at the launch layer, at the recovery speed.
    assert gotos[0]["target"] == pytest.approx([X_MAX_M - 1.0, 0.0, 10.0])
    assert all(c["speed_m_s"] <= 1.0 for c in gotos)
    recovered = events_of(tmp_path, "safety_recovered")[0]
    states = [s for s in read_log(tmp_path, "states") if s["t"] >= recovered["t"]]
    s = states[0]
    assert s["x"] <= X_MAX_M and abs(s["z"] - 10.0) <= 1.0


def test_a_vehicle_out_of_the_band_comes_back_to_its_layer(plugins, tmp_path):
    # A climb fault: the first goto (up to 28 m) overshoots 8 m, 6 m above the band.
    class Climb(Algorithm):
        async def run(self, ctx):
            agent = ctx.agents[0]
            await agent.wait_autonomous()
            with pytest.raises(CommandCancelled):
                cmd = await agent.goto((0.0, 0.0, 28.0), 2.0)
                await cmd.arrived(timeout_s=60)
            await agent.wait_autonomous(timeout_s=120)
            ctx.recorder.record("leg", 1, agent.id)

    registry.register(registry.ALGORITHMS, "t-climb", Climb)
    cfg = config(options={"overshoot_m": 8.0}, log_dir=str(tmp_path)).model_copy(
        update={"algorithm": hail.config.AlgorithmConfig(name="t-climb")})
    result = hail.run(cfg)
    assert result.stopped_by == "algorithm", result.error
    trip = events_of(tmp_path, "safety_trip")[0]
    assert trip["reason"] == "OUT_OF_BOUNDS" and trip["value"] == pytest.approx(6.0)
    gotos = [c for c in read_log(tmp_path, "commands") if c["path"] == "safety" and c["command"] == "goto"]
    # First into the band (inset 1 m below its top), then down to the layer the launch gave it.
    assert gotos[0]["target"] == pytest.approx([0.0, 0.0, ALT_MAX_M - 1.0])
    assert gotos[1]["target"] == pytest.approx([0.0, 0.0, 10.0])
    assert events_of(tmp_path, "safety_recovered")


def test_a_speed_fault_trips_brakes_and_autonomy_resumes(plugins, tmp_path):
    # Commanded 1.5 m/s, flown at 4.5 m/s against a 3 m/s limit.
    result = hail.run(config(options={"speed_factor": 3.0}, speed_m_s=1.5, log_dir=str(tmp_path)))
    assert result.stopped_by == "duration", result.error
    trip, safety = check_recovered(tmp_path, "SPEED_LIMIT", result)
    assert trip["value"] == pytest.approx(4.5)
    assert trip["detail"] == "ground speed 4.50 m/s for 1.0 s, limit 3 m/s + margin 0.3"
    assert [c["command"] for c in safety] == ["hold"]  # it ended inside: brake, nothing more


def test_a_speed_fault_that_ends_outside_is_brought_back(plugins, tmp_path):
    # The first goto, to x = 15, flies towards x = 45 at 3.5 m/s (commanded 2, limit 3) with a gentle
    # acceleration (0.5 m/s^2): too fast for 1 s by x = 14.4, the brake stops it near x = 26.6.
    opts = {"speed_factor": 1.75, "overshoot_m": 30.0, "max_accel_m_s2": 0.5, "telemetry_period_s": 0.1}
    result = hail.run(config(options=opts, log_dir=str(tmp_path)))
    assert result.stopped_by == "duration", result.error
    trip, safety = check_recovered(tmp_path, "SPEED_LIMIT", result)
    assert trip["value"] == pytest.approx(3.5, abs=0.01)
    assert [c["command"] for c in safety][:2] == ["hold", "goto"]
    assert safety[1]["target"][:2] == pytest.approx([X_MAX_M - 1.0, 0.0])
    assert [c for c in safety if c["command"] == "goto"][-1]["target"][2] == pytest.approx(10.0)  # its layer
    held = [s for s in read_log(tmp_path, "states") if s["t"] <= safety[1]["t"]][-1]
    assert held["x"] > X_MAX_M + 5  # it did end outside


def test_no_trip_for_a_vehicle_flying_normally_up_to_the_fence_edge(plugins, tmp_path):
    # Legs that end exactly on the boundary, with braking and periodic telemetry.
    opts = {"max_accel_m_s2": 2.0, "telemetry_period_s": 0.1}
    result = hail.run(config(driver="sim", options=opts, x=X_MAX_M, log_dir=str(tmp_path)))
    assert result.stopped_by == "duration", result.error
    assert len(result.recorder.series("leg", "a")) >= 4
    assert events_of(tmp_path, "safety_trip") == []
    assert max(s["x"] for s in read_log(tmp_path, "states")) == pytest.approx(X_MAX_M, abs=0.5)


def test_a_trip_is_in_the_csv_run_log_with_its_measured_value_in_the_detail(plugins, tmp_path):
    cfg = config(options={"overshoot_m": 8.0}, log_dir=str(tmp_path))
    log = cfg.run.log.model_copy(update={"format": "csv"})
    cfg = cfg.model_copy(update={"run": cfg.run.model_copy(update={"log": log})})
    assert hail.run(cfg).stopped_by == "duration"
    with open(tmp_path / "events.csv") as f:
        rows = list(csv.DictReader(f))
    trip = [r for r in rows if r["event"] == "safety_trip"][0]
    assert trip["detail"].startswith("3.00 m outside the geofence at (23.0, 0.0, 10.0)")  # the CSV keeps the detail
    assert [r["event"] for r in rows if r["event"].startswith("safety")] == \
        ["safety_trip", "safety_recovery", "safety_recovered"]
    with open(tmp_path / "commands.csv") as f:
        assert [r["command"] for r in csv.DictReader(f) if r["path"] == "safety"] == ["hold", "goto", "hold"]


def test_the_monitor_can_be_turned_off(plugins, tmp_path):
    result = hail.run(config(options={"overshoot_m": 8.0}, safety={"enabled": False}, log_dir=str(tmp_path)))
    assert result.stopped_by == "duration", result.error
    assert events_of(tmp_path, "safety_trip") == []
    assert result.vehicles["a"]["position"][0] == pytest.approx(23.0)  # left outside


def test_the_operator_switching_autonomy_off_takes_over(plugins, tmp_path):
    # A slow recovery (0.2 m/s over 4 m): the operator switches Autonomy Mode off during it.
    cfg = config(options={"overshoot_m": 8.0}, safety={"recovery_speed_m_s": 0.2}, log_dir=str(tmp_path))
    run = build_run(cfg)
    vehicle = run.swarm["a"]

    def follow(kind, record):
        if kind == "event" and record.get("event") == "safety_recovery":
            asyncio.get_running_loop().call_later(2.0, vehicle.set_autonomy, False)

    run.events.listen(follow)
    result = hail.run(run)
    assert result.stopped_by == "duration", result.error
    assert [e["event"] for e in events_of(tmp_path) if e["event"].startswith("safety")] == \
        ["safety_trip", "safety_recovery", "safety_takeover"]
    takeover = events_of(tmp_path, "safety_takeover")[0]
    assert not [e for e in events_of(tmp_path, "autonomy_on") if e["t"] > takeover["t"]]
    # The recovery's goto was superseded by the gate's hold: the vehicle stopped on its way back.
    assert result.vehicles["a"]["position"][0] > X_MAX_M


def test_the_operator_switching_autonomy_on_takes_over(plugins, tmp_path):
    # During the slow recovery the operator hands the vehicle back to the algorithm, still outside:
    # its goto from outside to a point inside is accepted, and it flies back in.
    cfg = config(options={"overshoot_m": 8.0}, safety={"recovery_speed_m_s": 0.2}, log_dir=str(tmp_path))
    run = build_run(cfg)
    vehicle = run.swarm["a"]
    switched = []

    def follow(kind, record):
        if kind == "event" and record.get("event") == "safety_recovery":
            def on():
                switched.append(vehicle.position)
                vehicle.set_autonomy(True)
            asyncio.get_running_loop().call_later(2.0, on)

    run.events.listen(follow)
    result = hail.run(run)
    assert result.stopped_by == "duration", result.error
    assert switched and switched[0].x > X_MAX_M  # outside when the operator switched
    assert events_of(tmp_path, "safety_takeover") and not events_of(tmp_path, "safety_recovered")
    takeover = events_of(tmp_path, "safety_takeover")[0]
    assert [e for e in events_of(tmp_path, "autonomy_on") if e["t"] >= takeover["t"]]
    after = [c for c in read_log(tmp_path, "commands") if c["t"] >= takeover["t"] and c["path"] == "algorithm"]
    assert after and after[0]["accepted"] and after[0]["command"] == "goto"
    assert len(events_of(tmp_path, "safety_trip")) == 1
    assert len(result.recorder.series("leg", "a")) >= 2  # it carried on inside


def test_an_operator_command_takes_over(plugins, tmp_path):
    cfg = config(options={"overshoot_m": 8.0}, safety={"recovery_speed_m_s": 0.2}, log_dir=str(tmp_path))
    run = build_run(cfg)
    vehicle = run.swarm["a"]
    tasks = []

    def follow(kind, record):
        if kind == "event" and record.get("event") == "safety_recovery":
            loop = asyncio.get_running_loop()
            loop.call_later(2.0, lambda: tasks.append(loop.create_task(vehicle.goto((5.0, 5.0, 12.0), 2.0))))

    run.events.listen(follow)
    result = hail.run(run)
    assert result.stopped_by == "duration", result.error
    assert tasks and tasks[0].done() and tasks[0].exception() is None
    assert events_of(tmp_path, "safety_takeover") and not events_of(tmp_path, "safety_recovered")
    assert result.vehicles["a"]["position"] == pytest.approx([5.0, 5.0, 12.0])
    assert len(events_of(tmp_path, "safety_trip")) == 1  # back inside by the operator: no second trip


@pytest.mark.parametrize("driver", ["sim-faulty", "mock"])
def test_a_run_ending_during_a_recovery_leaves_no_task_and_ends_holding(plugins, tmp_path, driver):
    # A recovery at 0.1 m/s over 4 m outlasts the run (it ends 15 s after the trip).
    opts = {"overshoot_m": 8.0, "fault_commands": 1}
    cfg = config(driver=driver, options=opts, safety={"recovery_speed_m_s": 0.1}, duration_s=30.0,
                 log_dir=str(tmp_path), dwell_s=10.0)

    async def main():
        before = asyncio.all_tasks()
        result = await hail.run_async(cfg)
        return result, [t for t in asyncio.all_tasks() - before if not t.done()]

    result, left = run_virtual(main())
    assert result.stopped_by == "duration", result.error
    assert left == []
    assert events_of(tmp_path, "safety_recovery") and not events_of(tmp_path, "safety_recovered")
    commands = read_log(tmp_path, "commands")
    assert commands[-1]["path"] == "operator" and commands[-1]["command"] == "hold"  # the run's own stop
    assert not [c for c in commands if c["path"] == "safety" and c["t"] > commands[-1]["t"]]


# -- the same essentials on the mock driver -------------------------------------------------------

def test_mock_overshoot_trips_and_recovers(plugins, tmp_path):
    # The algorithm sees its arrival as the vehicle passes x = 15, and waits there (dwell_s) while the
    # vehicle flies on to x = 23.
    opts = {"overshoot_m": 8.0, "fault_commands": 1, "telemetry_period_s": 0.1}
    result = hail.run(config(driver="mock", options=opts, log_dir=str(tmp_path), dwell_s=10.0))
    assert result.stopped_by == "duration", result.error
    trip, safety = check_recovered(tmp_path, "OUT_OF_BOUNDS", result)
    # Tripped fence_for_s (0.3 s) after crossing at 2 m/s: 0.6 m out, where it brakes.
    assert trip["value"] == pytest.approx(0.6, abs=0.11)
    assert [c["command"] for c in safety][:2] == ["hold", "goto"]


def test_mock_speed_fault_trips_and_recovers(plugins, tmp_path):
    opts = {"speed_factor": 3.0, "fault_commands": 1, "telemetry_period_s": 0.1}
    result = hail.run(config(driver="mock", options=opts, speed_m_s=1.5, log_dir=str(tmp_path)))
    assert result.stopped_by == "duration", result.error
    trip, _ = check_recovered(tmp_path, "SPEED_LIMIT", result)
    assert trip["value"] == pytest.approx(4.5)
    assert "for 1.0 s" in trip["detail"]


def test_mock_fault_options_fly_past_and_faster():
    async def main():
        mock = MockDriver.create(start=(0, 0, 5), overshoot_m=2.0, speed_factor=2.0, fault_commands=1)
        await mock.connect()
        await mock.goto(Vec3(4, 0, 5), 1.0)
        s = mock._snapshot()
        assert s.velocity.x == pytest.approx(2.0)
        await clock.sleep(10)
        assert mock._snapshot().position.x == pytest.approx(6.0)
        await mock.goto(Vec3(0, 0, 5), 1.0)  # the fault is spent: as commanded
        assert mock._snapshot().velocity.x == pytest.approx(-1.0)
        await clock.sleep(10)
        assert mock._snapshot().position.x == pytest.approx(0.0)
        await mock.close()

    run_virtual(main())


# -- the windows, sample by sample ------------------------------------------------------------------

def _watched(events: list, **settings) -> Vehicle:
    bounds = hail.Bounds(hail.bounds.Limits(2.0, 1.0), Geofence(tuple(map(tuple, FENCE)), 0.0, ALT_MAX_M))
    v = Vehicle(MockDriver.create(start=(0, 0, 5)), None, bounds,
                on_event=lambda kind, rec: events.append((kind, rec)),
                safety=SafetySettings(**settings))
    v.safety_monitor.start()
    return v


def _feed(v: Vehicle, position, velocity=(0, 0, 0)) -> None:
    v._on_telemetry(Telemetry(clock.now(), Vec3(*position), Vec3(*velocity), armed=True, in_air=True))


def _trips(events):
    return [rec for kind, rec in events if kind == "event" and rec["event"] == "safety_trip"]


def test_an_excursion_shorter_than_the_window_does_not_trip():
    async def main():
        events = []
        v = _watched(events, fence_for_s=0.3, speed_for_s=1.0)
        _feed(v, (21, 0, 5))  # 1 m outside ...
        await clock.sleep(0.2)
        _feed(v, (19, 0, 5))  # ... back inside within 0.3 s
        _feed(v, (0, 0, 5), (2.5, 0, 0))  # too fast ...
        await clock.sleep(0.9)
        _feed(v, (1, 0, 5), (1.0, 0, 0))  # ... for 0.9 s only
        await clock.sleep(5)
        assert _trips(events) == []
        _feed(v, (21, 0, 5))  # outside, and no sample after: the window's end looks again
        await clock.sleep(0.31)
        trips = _trips(events)
        assert [t["reason"] for t in trips] == ["OUT_OF_BOUNDS"] and trips[0]["value"] == pytest.approx(1.0)
        await v.safety_monitor.stop()

    run_virtual(main())


def test_margins_absorb_estimate_noise_at_the_edge():
    async def main():
        events = []
        v = _watched(events, fence_margin_m=1.0, fence_for_s=0.3)
        for k in range(200):  # hovering on the edge, the estimate 0.5 m out every other sample
            _feed(v, (X_MAX_M + 0.5 * (k % 2), 0, 5))
            await clock.sleep(0.1)
        assert _trips(events) == []
        _feed(v, (X_MAX_M + 1.5, 0, 5))
        await clock.sleep(0.4)
        assert [t["value"] for t in _trips(events)] == [pytest.approx(1.5)]
        await v.safety_monitor.stop()

    run_virtual(main())


def test_vertical_speed_trips_but_not_in_a_takeoffs_climb():
    async def main():
        events = []
        v = _watched(events, speed_for_s=0.5)
        v.last_motion, v.last_motion_args = "takeoff", {"altitude_m": 6.0}
        for _ in range(20):
            _feed(v, (0, 0, 5), (0, 0, 1.5))
            await clock.sleep(0.1)
        assert _trips(events) == []
        for _ in range(20):  # near its takeoff altitude the climb is the vehicle's own no more
            _feed(v, (0, 0, 5.6), (0, 0, 1.5))
            await clock.sleep(0.1)
        trips = _trips(events)
        assert trips and trips[0]["reason"] == "SPEED_LIMIT"
        await v.safety_monitor.stop()
        events.clear()
        v = _watched(events, speed_for_s=0.5)
        v.last_motion = "goto"
        for _ in range(10):
            _feed(v, (0, 0, 5), (0, 0, 1.5))
            await clock.sleep(0.1)
        trips = _trips(events)
        assert trips and trips[0]["reason"] == "SPEED_LIMIT" and trips[0]["detail"].startswith("vertical speed 1.50")
        await v.safety_monitor.stop()

    run_virtual(main())


# -- the geometry of the recovery point ---------------------------------------------------------------

@pytest.mark.parametrize("p, expected", [
    ((25, 5, 5), (19, 5, 5)),  # beside an edge
    ((25, 25, 5), (19, 19, 5)),  # beyond a corner: inset from both edges
    ((19.5, 5, 40), (19, 5, 29)),  # inside but too near an edge, above the band
    ((5, 5, 5), (5, 5, 5)),  # deep inside: where it is
])
def test_recovery_point(p, expected):
    fence = Geofence(tuple(map(tuple, FENCE)), 0.0, ALT_MAX_M)
    q = recovery_point(fence, p, 1.0)
    assert q == pytest.approx(expected, abs=1e-3)
    assert outside_m(fence, q) == 0.0


def test_recovery_point_in_a_concave_fence():
    fence = Geofence(((0, 0), (10, 0), (10, 10), (5, 2), (0, 10)), 0.0, 10.0)  # a notch from the top
    for p in [(5, 5, 5), (5, -3, 5), (12, 12, 5), (-1, 11, 5)]:
        q = recovery_point(fence, p, 0.5)
        assert fence.contains(q)
        assert math.dist(q[:2], p[:2]) < 10
