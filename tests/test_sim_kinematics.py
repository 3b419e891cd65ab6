"""The sim driver's analytic kinematics and its event-driven behaviour in virtual time."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from hail_drivers.sim import SimDriver, SimWorld
from hail.model.kinematics import plan_goto, plan_hold, plan_velocity, plan_vertical
from hail import clock
from hail.driver import RunContext, VehicleSpec
from hail.errors import CommandRejected, ConfigError, Reason
from hail.types import Vec3
from hail.vloop import run_virtual

ZERO = Vec3()


def close(a, b, tol=1e-9):
    return all(abs(x - y) <= tol for x, y in zip(a, b))


def boundaries(motion):
    return [s.t0_s for s in motion.segments[1:]]


# -- kinematics ------------------------------------------------------------


def test_goto_without_accel_limit_is_exact():
    p0, target = Vec3(0, 0, 5), Vec3(30, 40, 5)  # 50 m
    m = plan_goto(2.0, p0, Vec3(9, 9, 9), target, 5.0)
    assert m.end_time_s == pytest.approx(12.0, abs=1e-12)
    assert m.position_at(m.end_time_s) == target  # exact, not approximately
    assert m.velocity_at(m.end_time_s) == ZERO
    assert m.velocity_at(2.0) == pytest.approx((3, 4, 0))  # instant start at cruise, v0 ignored
    assert close(m.position_at(7.0), (15, 20, 5))
    assert m.position_at(1000.0) == target


def test_goto_trapezoid_time_and_continuity():
    target, speed, acc = Vec3(100, 0, 0), 10.0, 2.0
    m = plan_goto(0.0, ZERO, ZERO, target, speed, acc)
    assert m.end_time_s == pytest.approx(100 / speed + speed / acc)  # d/v + v/a
    assert m.position_at(m.end_time_s) == target
    for t in boundaries(m):
        assert close(m.velocity_at(t, left=True), m.velocity_at(t))
        assert m.velocity_at(t).norm() <= speed + 1e-9
    assert m.velocity_at(10.0).norm() == pytest.approx(speed)  # cruising mid-way
    # Acceleration never exceeds the limit (finite differences over the whole run).
    dt = 0.01
    speeds = [m.velocity_at(i * dt).norm() for i in range(int(m.end_time_s / dt) + 1)]
    assert max(abs(b - a) / dt for a, b in zip(speeds, speeds[1:])) <= acc + 1e-6


def test_goto_triangular_when_too_short_for_cruise():
    m = plan_goto(0.0, ZERO, ZERO, Vec3(0, 4, 0), 10.0, 1.0)
    assert m.end_time_s == pytest.approx(2 * math.sqrt(4 / 1.0))
    assert m.velocity_at(2.0).norm() == pytest.approx(2.0)  # peak sqrt(a d), below cruise
    assert m.position_at(m.end_time_s) == Vec3(0, 4, 0)
    assert close(m.velocity_at(m.end_time_s, left=True), ZERO)
    moving = plan_goto(0.0, ZERO, Vec3(0, 1, 0), Vec3(0, 4, 0), 10.0, 1.0)  # starts at 1 m/s
    peak = math.sqrt(1.0 * 4 + 1**2 / 2)
    assert moving.end_time_s == pytest.approx((peak - 1) + peak)
    assert moving.position_at(moving.end_time_s) == Vec3(0, 4, 0)


def test_goto_initial_speed_above_cruise_and_cross_track_dropped():
    m = plan_goto(0.0, ZERO, Vec3(8, 3, 0), Vec3(100, 0, 0), 4.0, 2.0)
    assert m.velocity_at(0.0) == pytest.approx((8, 0, 0))  # along-line part only
    assert m.velocity_at(2.0) == pytest.approx((4, 0, 0))  # slowed to cruise in (8-4)/2 s
    assert m.position_at(m.end_time_s) == Vec3(100, 0, 0)
    backwards = plan_goto(0.0, ZERO, Vec3(-5, 0, 0), Vec3(10, 0, 0), 4.0, 2.0)
    assert backwards.velocity_at(0.0) == ZERO  # along-line speed clamped to >= 0


def test_goto_too_fast_to_stop_overshoots_and_returns():
    m = plan_goto(0.0, ZERO, Vec3(10, 0, 0), Vec3(1, 0, 0), 2.0, 1.0)
    assert m.position_at(10.0).x == pytest.approx(50.0)  # braked to rest 50 m out
    assert m.position_at(m.end_time_s) == Vec3(1, 0, 0)
    assert all(s.v0.norm() <= 10 + 1e-9 for s in m.segments)
    for t in boundaries(m):
        assert close(m.velocity_at(t, left=True), m.velocity_at(t))


def test_goto_without_stop_arrives_at_cruise_then_holds():
    m = plan_goto(0.0, ZERO, ZERO, Vec3(50, 0, 0), 5.0, 1.0, stop_at_target=False)
    assert m.end_time_s == pytest.approx(5.0 + (50 - 12.5) / 5.0)  # ramp 5 s / 12.5 m, then cruise
    assert m.velocity_at(m.end_time_s, left=True) == pytest.approx((5, 0, 0))
    assert m.velocity_at(m.end_time_s) == ZERO and m.position_at(m.end_time_s) == Vec3(50, 0, 0)


def test_goto_degenerate_cases():
    m = plan_goto(3.0, Vec3(1, 2, 3), Vec3(1, 0, 0), Vec3(1, 2, 3), 0.0, 1.0)
    assert m.end_time_s == 3.0 and m.position_at(5.0) == Vec3(1, 2, 3) and m.velocity_at(5.0) == ZERO
    with pytest.raises(ValueError):
        plan_goto(0.0, ZERO, ZERO, Vec3(1, 0, 0), 0.0)


def test_velocity_ramp():
    m = plan_velocity(0.0, ZERO, ZERO, Vec3(3, 4, 0), 1.0)  # |dv| = 5 -> 5 s ramp
    assert m.end_time_s == pytest.approx(5.0)
    assert m.velocity_at(2.5) == pytest.approx((1.5, 2, 0))
    assert close(m.position_at(5.0), (7.5, 10, 0))
    assert close(m.position_at(10.0), (22.5, 30, 0))  # constant velocity forever after
    instant = plan_velocity(1.0, ZERO, ZERO, Vec3(1, 0, 0))
    assert instant.end_time_s == 1.0 and close(instant.position_at(3.0), (2, 0, 0))


def test_hold_stops():
    m = plan_hold(0.0, ZERO, Vec3(4, 0, 0), 2.0)
    assert m.end_time_s == pytest.approx(2.0)
    assert close(m.position_at(100.0), (4, 0, 0)) and m.velocity_at(100.0) == ZERO
    instant = plan_hold(5.0, Vec3(1, 1, 1), Vec3(4, 0, 0))
    assert instant.end_time_s == 5.0 and instant.position_at(50.0) == Vec3(1, 1, 1)


def test_vertical():
    up = plan_vertical(0.0, Vec3(1, 2, 0), 10.0, 2.0)
    assert up.end_time_s == pytest.approx(5.0)
    assert up.velocity_at(1.0) == Vec3(0, 0, 2.0) and up.position_at(5.0) == Vec3(1, 2, 10)
    down = plan_vertical(0.0, Vec3(1, 2, 10), 4.0, 0.5)
    assert down.end_time_s == pytest.approx(12.0) and down.velocity_at(1.0).z == -0.5
    assert down.position_at(20.0) == Vec3(1, 2, 4)


# -- driver ----------------------------------------------------------------


def make(options=None, vehicle_id="v1", context=None, start=ZERO):
    context = context or RunContext(frame=None, seed=1)
    return SimDriver(VehicleSpec(vehicle_id, "sim", start=start, options=options or {}), context)


async def collect(driver):
    """Close the driver and return every sample it emitted (the stream ends on close)."""
    await driver.close()
    return [s async for s in driver.telemetry()]


async def airborne(driver, altitude_m=10.0):
    await driver.connect()
    await driver.arm()
    await driver.takeoff(altitude_m)
    await clock.sleep_until(altitude_m / driver.opts.climb_rate_m_s + 0.5)


def test_driver_class_contract():
    assert SimDriver.name == "sim" and SimDriver.virtual is True
    assert SimDriver.capabilities == frozenset({"arm", "takeoff", "land", "goto", "velocity", "hold"})
    with pytest.raises(ConfigError) as bad:
        make({"no_such_option": 1})
    assert "no_such_option" in str(bad.value)
    assert make({"dwell_s": 2}).opts.dwell_s == 2.0


def test_takeoff_goto_arrival_in_virtual_time():
    async def scenario():
        d = make()
        await d.connect()
        await d.arm()
        await d.takeoff(10.0)  # 1 m/s climb: reached at t = 10
        assert d.sample().in_air and d.sample().mode == "TAKEOFF"
        await clock.sleep_until(10.0)
        await d.goto(Vec3(30, 40, 10), 5.0)  # 50 m at 5 m/s: arrival at t = 20
        await clock.sleep_until(15.0)
        mid = d.sample()
        await clock.sleep(900.0)
        return mid, await collect(d)

    wall = time.perf_counter()
    mid, samples = run_virtual(scenario())
    assert time.perf_counter() - wall < 5.0  # 900 virtual seconds, not real ones
    assert close(mid.position, (15, 20, 10)) and mid.mode == "GOTO" and mid.target == Vec3(30, 40, 10)
    assert [s.mode for s in samples] == ["IDLE", "IDLE", "TAKEOFF", "HOLD", "GOTO", "HOLD"]
    reached, arrival = samples[3], samples[5]
    assert reached.time_s == pytest.approx(10.0) and reached.position == Vec3(0, 0, 10)
    assert arrival.time_s == pytest.approx(20.0)
    assert arrival.position == Vec3(30, 40, 10) and arrival.velocity == ZERO
    assert samples[1].armed and not samples[0].armed


def test_accel_limited_goto_arrival_matches_trapezoid():
    async def scenario():
        d = make({"max_accel_m_s2": 2.0})
        await airborne(d)
        t0 = clock.now()
        await d.goto(Vec3(100, 0, 10), 10.0)
        await clock.sleep(60.0)
        return t0, await collect(d)

    t0, samples = run_virtual(scenario())
    arrival = samples[-1]
    assert arrival.mode == "HOLD" and arrival.time_s - t0 == pytest.approx(100 / 10 + 10 / 2)
    assert arrival.position == Vec3(100, 0, 10) and arrival.velocity == ZERO


def test_refusals_are_vehicle_rejected():
    async def scenario():
        d = make()
        await d.connect()
        with pytest.raises(CommandRejected) as not_armed:
            await d.takeoff(5.0)
        with pytest.raises(CommandRejected) as not_in_air:
            await d.goto(Vec3(1, 0, 0), 1.0)
        with pytest.raises(CommandRejected) as no_velocity:
            await d.set_velocity(Vec3(1, 0, 0))
        await d.arm()
        with pytest.raises(CommandRejected) as not_above_ground:
            await d.takeoff(0.0)
        await d.close()
        return not_armed.value, not_in_air.value, no_velocity.value, not_above_ground.value

    not_armed, not_in_air, no_velocity, not_above_ground = run_virtual(scenario())
    assert all(e.reason is Reason.VEHICLE_REJECTED for e in (not_armed, not_in_air, no_velocity, not_above_ground))
    assert not_armed.detail == "not armed" and not_in_air.detail == "not in air"
    assert no_velocity.detail == "not in air"
    assert not_above_ground.detail == "takeoff altitude not above the ground"


def test_new_goto_cancels_previous_arrival():
    async def scenario():
        d = make()
        await airborne(d)
        await d.goto(Vec3(50, 0, 10), 5.0)  # would arrive 10 s later
        await clock.sleep(2.0)
        t_switch = clock.now()
        await d.goto(Vec3(10, 0, 10), 5.0)  # from x = 10: already there
        await d.goto(Vec3(10, 20, 10), 5.0)  # 20 m: arrival 4 s after the switch
        await clock.sleep(30.0)
        return t_switch, await collect(d)

    t_switch, samples = run_virtual(scenario())
    arrivals = [s for s in samples if s.mode == "HOLD" and s.target is not None]
    assert [a.target for a in arrivals] == [Vec3(10, 20, 10)]
    assert arrivals[0].time_s == pytest.approx(t_switch + 4.0)
    assert arrivals[0].position == Vec3(10, 20, 10)


def test_dwell_delays_arrival_while_sitting_at_target():
    async def scenario():
        d = make({"dwell_s": 3.0})
        await airborne(d)
        t0 = clock.now()
        await d.goto(Vec3(10, 0, 10), 5.0)  # reached after 2 s, reported after 5 s
        await clock.sleep(3.5)
        during = d.sample()
        await clock.sleep(10.0)
        return t0, during, await collect(d)

    t0, during, samples = run_virtual(scenario())
    assert during.mode == "GOTO" and during.position == Vec3(10, 0, 10) and during.velocity == ZERO
    assert samples[-1].mode == "HOLD" and samples[-1].time_s - t0 == pytest.approx(5.0)


def test_waypoint_chain_keeps_speed_without_stops():
    async def scenario():
        d = make({"max_accel_m_s2": 1.0, "stop_at_waypoints": False})
        await airborne(d)
        await d.goto(Vec3(50, 0, 10), 5.0)
        stream = d.telemetry()
        while (s := await anext(stream)).mode != "HOLD" or s.target != Vec3(50, 0, 10):
            pass
        await d.goto(Vec3(100, 0, 10), 5.0)  # at the arrival instant
        await clock.sleep(0.1)
        return d.sample()

    after = run_virtual(scenario())
    assert after.velocity.x == pytest.approx(5.0)  # cruising on, not restarting from rest


def test_land_disarms_and_drains_battery():
    async def scenario():
        d = make({"battery_drain_per_s": 0.001})
        await airborne(d, altitude_m=5.0)  # in the air from t = 0
        await clock.sleep_until(100.0)
        await d.land()  # 5 m at 0.5 m/s: touchdown at t = 110
        await clock.sleep(20.0)
        now = d.sample()
        return now, await collect(d)

    now, samples = run_virtual(scenario())
    touchdown = samples[-1]
    assert touchdown.time_s == pytest.approx(110.0) and touchdown.position == Vec3(0, 0, 0)
    assert not touchdown.in_air and not touchdown.armed and touchdown.mode == "IDLE"
    assert touchdown.battery_fraction == pytest.approx(1.0 - 0.001 * 110)
    assert now.battery_fraction == touchdown.battery_fraction  # no drain on the ground


def test_periodic_telemetry_count():
    async def scenario():
        d = make({"telemetry_period_s": 1.0})
        await d.connect()
        await clock.sleep(100.5)
        return await collect(d)

    samples = run_virtual(scenario())
    assert len(samples) == 1 + 100  # the connect sample, then one per second
    assert [s.time_s for s in samples[1:]] == pytest.approx([float(k) for k in range(1, 101)])


def test_two_vehicles_share_one_world():
    async def scenario():
        ctx = RunContext(frame=None, seed=7)
        a, b = make(vehicle_id="a", context=ctx), make(vehicle_id="b", context=ctx, start=Vec3(5, 0, 0))
        assert a.world is b.world and isinstance(a.world, SimWorld)
        changes = []
        a.world.on_motion_change(lambda vid, m: changes.append((vid, m is None)))
        for d in (a, b):
            await d.connect()
            await d.arm()
            await d.takeoff(10.0)
        await clock.sleep_until(10.5)
        await a.goto(Vec3(0, 10, 10), 2.0)
        await clock.sleep(5.0)
        world, t = a.world, clock.now()
        positions = world.position_of("a", t), world.position_of("b", t)
        events = world.events
        await a.close()
        ids_after_close = world.vehicle_ids
        await b.close()
        return positions, changes, events, ids_after_close, world.rng.random()

    (pa, pb), changes, events, ids_after_close, draw = run_virtual(scenario())
    assert close(pa, (0, 10, 10)) and close(pb, (5, 0, 10))
    # connect + takeoff each, a's goto, then each leaves the world (motion None)
    plans = [("a", False), ("a", False), ("b", False), ("b", False), ("a", False)]
    assert changes == plans + [("a", True), ("b", True)]
    assert events > 0 and ids_after_close == ("b",)
    assert draw == np.random.default_rng(7).random()  # world.rng is seeded from the run
