"""The mobility agent: command handles and arrival, state streams, frames, error
translation at the driver boundary, the geofence guard and clipping."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from hail_drivers.sim import SimDriver
from hail import (
    ArrivalTimeout,
    Bounds,
    Command,
    CommandCancelled,
    CommandRejected,
    DriverError,
    Frame,
    Geodetic,
    Geofence,
    HailError,
    Limits,
    LinkError,
    Reason,
    Vec3,
    Vehicle,
    clock,
)
from hail.driver import RunContext, VehicleSpec
from hail.testing import MockDriver

SQUARE = ((-50.0, -50.0), (50.0, -50.0), (50.0, 50.0), (-50.0, 50.0))
FENCE = Geofence(SQUARE, 0, 30)
BOUNDS = Bounds(Limits(max_speed_m_s=5), FENCE)


def mock_vehicle(bounds: Bounds = BOUNDS, frame=None, **options) -> tuple[MockDriver, Vehicle, list]:
    mock = MockDriver.create("a1", **options)
    events: list = []
    v = Vehicle(mock, frame=frame, bounds=bounds, max_telemetry_age_s=1.0,
                on_event=lambda kind, rec: events.append((clock.now(), kind, rec)))
    return mock, v, events


def sim_vehicle(start=(0.0, 0.0, 10.0), bounds: Bounds = BOUNDS, **options) -> Vehicle:
    drv = SimDriver(VehicleSpec("s1", "sim", start=Vec3(*start), options=options), RunContext(frame=None))
    return Vehicle(drv, bounds=bounds)


async def fly(v: Vehicle, altitude_m: float = 10.0) -> None:
    await v.connect()
    await v.arm()
    await v.takeoff(altitude_m)
    await v.wait_until(lambda s: s.position.z >= altitude_m - 1e-9, 60)
    v.set_autonomy(True)


# -- command handles and arrival -------------------------------------------------------------------

async def test_goto_handle_arrives_after_distance_over_speed_on_the_simulator():
    v = sim_vehicle()
    await v.connect()
    v.set_autonomy(True)
    await clock.sleep(3)
    t0 = clock.now()
    cmd = await v.agent.goto((30, 40, 10), 2.5)  # 50 m
    assert isinstance(cmd, Command)
    assert cmd.kind == "goto" and cmd.target == Vec3(30, 40, 10) and cmd.accepted_at_s == t0
    assert v.agent.state.target == Vec3(30, 40, 10)
    state = await cmd.arrived(tolerance_m=1e-6)
    assert clock.now() - t0 == pytest.approx(20.0, abs=1e-9)
    assert state.position.dist((30, 40, 10)) < 1e-6 and state.time_s == pytest.approx(t0 + 20)
    await v.close()


async def test_goto_handle_arrives_at_the_right_time_on_the_mock():
    mock, v, _ = mock_vehicle()
    await fly(v)
    t0 = clock.now()
    cmd = await v.agent.goto((20, 0, 10), 2)  # 10 s
    await cmd.arrived(tolerance_m=0.01, timeout_s=30)
    assert clock.now() - t0 == pytest.approx(10.0, abs=1e-6)
    # With a loose tolerance it is done as soon as a sample lands within it (samples every 0.5 s).
    cmd = await v.agent.goto((0, 0, 10), 2)
    t1 = clock.now()
    await cmd.arrived(tolerance_m=1.5, timeout_s=30)
    assert 10.0 - 1.5 / 2 - 1e-9 <= clock.now() - t1 <= 10.0 + 1e-9
    await v.close()


async def test_arrival_timeout():
    v = sim_vehicle()
    await v.connect()
    v.set_autonomy(True)
    cmd = await v.agent.goto((40, 0, 10), 2)  # 20 s away
    t0 = clock.now()
    with pytest.raises(ArrivalTimeout) as info:
        await cmd.arrived(timeout_s=5)
    assert isinstance(info.value, HailError) and isinstance(info.value, TimeoutError)
    assert clock.now() - t0 == pytest.approx(5.0)
    assert "within 5 s" in str(info.value)
    assert v.autonomy  # a timeout is the algorithm's business: the gate stays open
    assert 9.9 <= v.state.position.x <= 10.1  # still flying
    await v.close()


async def test_arrived_without_a_target_is_invalid():
    v = sim_vehicle()
    await v.connect()
    v.set_autonomy(True)
    with pytest.raises(CommandRejected) as info:
        await v.agent.arrived()
    assert info.value.reason is Reason.INVALID
    with pytest.raises(CommandRejected) as info:
        await v.agent.arrived(target=(1, 2))
    assert info.value.reason is Reason.INVALID
    await v.close()


async def test_agent_arrived_defaults_to_the_current_goto_target():
    v = sim_vehicle()
    await v.connect()
    v.set_autonomy(True)
    await v.agent.goto((0, 10, 10), 5)
    state = await v.agent.arrived(tolerance_m=1e-6, timeout_s=10)
    assert state.position.dist((0, 10, 10)) < 1e-6 and clock.now() == pytest.approx(2.0)
    await v.close()


# -- state streams ---------------------------------------------------------------------------------

async def test_every_subscriber_gets_every_state():
    mock, v, _ = mock_vehicle(telemetry_period_s=0.5)
    await v.connect()
    got: dict[str, list] = {"a": [], "b": []}

    async def read(name: str, sub, n: int) -> None:
        async for s in sub:
            got[name].append(s)
            if len(got[name]) == n:
                return

    sub_a, sub_b = v.agent.states(), v.agent.states()
    assert sub_a is not sub_b
    await v.arm()
    await v.takeoff(5)
    await asyncio.gather(read("a", sub_a, 20), read("b", sub_b, 20))
    assert got["a"] == got["b"]
    times = [s.time_s for s in got["a"]]
    assert times == sorted(times) and len(set(times)) >= 15
    assert any(s.in_air for s in got["a"]) and got["a"][-1].position.z == pytest.approx(5.0)
    assert all(sub.dropped == 0 for sub in (sub_a, sub_b))
    sub_a.close()
    sub_b.close()
    await v.close()


async def test_a_slow_subscriber_drops_the_oldest_states():
    mock, v, _ = mock_vehicle(telemetry_period_s=0.05)
    await v.connect()
    slow = v.agent.states()
    fast: list = []

    async def keep_up():
        async for s in v.agent.states():
            fast.append(s)

    reader = asyncio.ensure_future(keep_up())
    await clock.sleep(60)  # ~1200 samples; the slow one reads none of them
    reader.cancel()
    assert len(fast) > 1100
    assert slow.dropped == len(fast) - 1024
    kept = [await slow.__anext__() for _ in range(1024)]
    assert kept == fast[-1024:]  # the newest were kept, in order
    slow.close()
    await v.close()


async def test_states_stream_ends_when_the_vehicle_closes():
    mock, v, _ = mock_vehicle()
    await v.connect()
    seen = []

    async def read():
        async for s in v.agent.states():
            seen.append(s)

    reader = asyncio.ensure_future(read())
    await clock.sleep(2)
    await v.close()
    await asyncio.wait_for(reader, 1)  # finished, not stuck
    assert len(seen) >= 3


async def test_state_geodetic_with_a_frame():
    origin = Geodetic(47.3977, 8.5456, 488.0)
    frame = Frame(origin)
    mock, v, _ = mock_vehicle(frame=frame)
    await v.connect()
    g0 = v.agent.state.geodetic
    assert g0.lat_deg == pytest.approx(origin.lat_deg, abs=1e-9)
    assert g0.lon_deg == pytest.approx(origin.lon_deg, abs=1e-9)
    assert g0.alt_m == pytest.approx(origin.alt_m, abs=1e-6)
    await v.arm()
    await v.takeoff(20)
    await clock.sleep(10)
    v.set_autonomy(True)
    cmd = await v.agent.goto((30, 40, 20), 5)
    s = await cmd.arrived(tolerance_m=1e-6, timeout_s=60)
    g = s.geodetic
    assert g.lat_deg > origin.lat_deg and g.lon_deg > origin.lon_deg
    assert (g.lat_deg - origin.lat_deg) * 111_200 == pytest.approx(40, rel=0.01)  # ~111.2 km per degree
    assert g.alt_m == pytest.approx(origin.alt_m + 20, abs=0.01)
    back = frame.to_enu(g)
    assert back.dist(s.position) < 1e-6
    await v.close()


async def test_state_without_a_frame_has_no_geodetic():
    mock, v, _ = mock_vehicle()
    await v.connect()
    with pytest.raises(AttributeError):
        v.agent.state.geodetic
    await v.close()


# -- errors at the driver boundary -----------------------------------------------------------------

@pytest.mark.parametrize("path", ["algorithm", "operator"])
async def test_a_driver_bug_surfaces_as_driver_error_with_its_cause(path):
    mock, v, events = mock_vehicle(fail=["goto"])
    await fly(v)
    send = v.agent.goto if path == "algorithm" else v.goto
    with pytest.raises(DriverError) as info:
        await send((10, 0, 10), 2)
    assert isinstance(info.value, HailError) and not isinstance(info.value, CommandRejected)
    assert isinstance(info.value.__cause__, RuntimeError)
    assert "scripted failure in goto" in str(info.value.__cause__)
    assert "mock" in str(info.value) and "goto" in str(info.value)
    await v.close()


async def test_a_lost_link_during_a_command_surfaces_as_link_lost():
    mock, v, _ = mock_vehicle()
    await fly(v)
    mock.drop_link()  # the telemetry is still fresh, so the gate lets the command through
    with pytest.raises(CommandRejected) as info:
        await v.agent.goto((10, 0, 10), 2)
    assert info.value.reason is Reason.LINK_LOST and info.value.command == "goto"
    assert isinstance(info.value.__cause__, LinkError)
    assert mock.calls[-1].command == "goto"
    await v.close()


async def test_a_vehicle_refusal_surfaces_as_vehicle_rejected_with_its_words():
    mock, v, _ = mock_vehicle(reject={"set_velocity": "offboard not allowed"})
    await fly(v)
    with pytest.raises(CommandRejected) as info:
        await v.agent.set_velocity((1, 0, 0))
    assert info.value.reason is Reason.VEHICLE_REJECTED
    assert "offboard not allowed" in info.value.detail
    await v.close()


async def test_argument_errors_are_invalid_never_a_raw_exception():
    mock, v, _ = mock_vehicle()
    await fly(v)
    bad_points = [10**400, (10**400, 0, 0), (-10**400, 0, 0), np.array(1.0), np.array([1.0, 2.0]),
                  (np.nan, 0, 0), ("1", 0, 0), (True, 0, 0), None, "xyz", [1, 2, 3, 4], (1j, 0, 0)]
    for p in bad_points:
        with pytest.raises(CommandRejected) as info:
            await v.agent.goto(p, 2)
        assert info.value.reason is Reason.INVALID, p
    for speed in [10**400, -(10**400), np.nan, "2", True, 0, -1, [2]]:
        with pytest.raises(CommandRejected) as info:
            await v.agent.goto((1, 1, 10), speed)
        assert info.value.reason is Reason.INVALID, speed
    # numpy values are numbers too
    await v.agent.goto(np.array([1.0, 2.0, 10.0]), np.float64(2.0))
    assert mock.calls[-1].args == (Vec3(1, 2, 10), 2.0)
    assert [c.command for c in mock.calls] == ["arm", "takeoff", "goto"]
    await v.close()


BAD_VECTORS = [{0: 1, 1: 2, 2: 3}, {1.0, 2.0, 3.0}, "xyz", None, (1e200, 0, 10), (0, 0, 1e8), (math.inf, 0, 0)]


@pytest.mark.parametrize("path", ["algorithm", "operator"])
async def test_unusable_vectors_are_invalid_on_both_paths(path):
    """A dict or set is no 3-vector (its order is not x, y, z); beyond 1e7 m is no place."""
    mock, v, _ = mock_vehicle(bounds=Bounds())  # no fence, no speed limit
    await fly(v)
    goto = v.agent.goto if path == "algorithm" else v.goto
    for p in BAD_VECTORS:
        with pytest.raises(CommandRejected) as info:
            await goto(p, 1)
        assert info.value.reason is Reason.INVALID and info.value.detail, p
    assert [c.command for c in mock.calls] == ["arm", "takeoff"]
    await v.close()


@pytest.mark.parametrize("path", ["algorithm", "operator"])
async def test_absurd_speeds_are_invalid_without_a_speed_limit(path):
    mock, v, _ = mock_vehicle(bounds=Bounds())
    await fly(v)
    target = v.agent if path == "algorithm" else v
    for vel in [(1e308, 1e308, 0), (800, 800, 0), (0, 0, -1e4)]:
        with pytest.raises(CommandRejected) as info:
            await target.set_velocity(vel)
        assert info.value.reason is Reason.INVALID and "bound" in info.value.detail, vel
    with pytest.raises(CommandRejected) as info:
        await target.goto((10, 0, 10), 1e9)
    assert info.value.reason is Reason.INVALID
    with pytest.raises(CommandRejected) as info:
        await target.takeoff(1e200)
    assert info.value.reason is Reason.INVALID
    assert [c.command for c in mock.calls] == ["arm", "takeoff"]
    await target.set_velocity((600, 0, 0))  # within the bound
    assert v.state.position.is_finite()
    await v.close()


def test_norms_do_not_overflow():
    assert Vec3(1e200, 0, 0).norm() == 1e200
    assert Vec3(1e200, 0, 0).dist((0, 0, 0)) == 1e200
    assert Vec3(3e200, 4e200, 0).dist((0, 0, 0)) == pytest.approx(5e200)


@pytest.mark.parametrize("kwargs", [{"timeout_s": math.nan}, {"timeout_s": -1}, {"timeout_s": "3"},
                                    {"tolerance_m": math.nan}, {"tolerance_m": -0.5}, {"tolerance_m": "0.5"},
                                    {"tolerance_m": math.inf}, {"horizontal_m": -1}, {"vertical_m": math.nan}, {"target": {0: 1, 1: 2, 2: 3}}])
@pytest.mark.parametrize("path", ["algorithm", "operator"])
async def test_bad_arrival_arguments_are_invalid(path, kwargs):
    mock, v, _ = mock_vehicle()
    await fly(v)
    await v.agent.goto((5, 0, 10), 2)
    arrived = v.agent.arrived if path == "algorithm" else v.arrived
    with pytest.raises(CommandRejected) as info:
        await arrived(**kwargs)
    assert info.value.reason is Reason.INVALID and info.value.detail
    await v.close()


@pytest.mark.parametrize("bad", [math.nan, -1.0, "1", None])
async def test_bad_timeouts_and_sleeps_are_invalid(bad):
    mock, v, _ = mock_vehicle()
    await fly(v)
    async def timed():
        async with clock.timeout(bad):
            pass

    calls = [lambda: v.agent.wait_autonomous(bad), lambda: v.wait_autonomy(True, bad),
             lambda: clock.wait_for(asyncio.sleep(0), bad), timed]
    for call in calls if bad is not None else []:  # None is "forever" for a timeout, but no duration to sleep
        with pytest.raises(CommandRejected) as info:
            await call()
        assert info.value.reason is Reason.INVALID
    for sleep in (clock.sleep, clock.sleep_until):
        if bad == -1.0:
            await sleep(bad)  # in the past: returns at once
            continue
        with pytest.raises(CommandRejected) as info:
            await sleep(bad)
        assert info.value.reason is Reason.INVALID
    await v.close()


async def test_invalid_is_reported_before_unsupported():
    mock, v, _ = mock_vehicle(unsupported=["velocity", "goto"])
    await fly(v)
    with pytest.raises(CommandRejected) as info:
        await v.agent.set_velocity((math.nan, 0, 0))
    assert info.value.reason is Reason.INVALID
    with pytest.raises(CommandRejected) as info:
        await v.agent.set_velocity((1, 0, 0))
    assert info.value.reason is Reason.UNSUPPORTED
    with pytest.raises(CommandRejected) as info:
        await v.agent.goto((1, 0, 10), -2)
    assert info.value.reason is Reason.INVALID
    with pytest.raises(CommandRejected) as info:
        await v.agent.goto((100, 0, 10), 50)  # unsupported before the bounds
    assert info.value.reason is Reason.UNSUPPORTED
    await v.close()


# -- the geofence guard ----------------------------------------------------------------------------

async def test_fence_guard_holds_a_velocity_command_before_the_fence_on_the_mock():
    mock, v, events = mock_vehicle()
    await fly(v)
    await v.agent.set_velocity((4, 3, 0))  # 5 m/s towards the east edge
    await clock.sleep(30)
    holds = mock.commands("hold")
    assert len(holds) == 1
    s = v.state
    assert s.velocity == Vec3() and FENCE.contains(s.position)
    assert 49.0 - 1e-6 <= s.position.x < 50.0  # held 0.2 s (here 0.8 m east) before the fence
    assert any(rec["event"] == "fence_guard_hold" for _, kind, rec in events if kind == "event")
    await v.close()


async def test_fence_guard_accounts_for_telemetry_older_than_the_command():
    """The mock samples every 0.5 s: the guard must not plan from a position half a second old."""
    mock, v, _ = mock_vehicle()
    await fly(v)
    await clock.sleep(0.01)
    await v.agent.set_velocity((5, 0, 0))
    await clock.sleep(0.44)  # no sample since the command: the agent's position is 2.2 m behind
    assert v.state.age_s > 0.4
    await v.agent.set_velocity((4, 0, 0))
    await clock.sleep(30)
    s = v.state
    assert s.velocity == Vec3() and FENCE.contains(s.position), s.position
    await v.close()


@pytest.mark.parametrize("accel", [None, 2.0, 0.5])
async def test_fence_guard_keeps_a_simulated_vehicle_inside(accel):
    options = {"max_accel_m_s2": accel} if accel else {}
    v = sim_vehicle(start=(-45.0, 0.0, 10.0), **options)
    await v.connect()
    v.set_autonomy(True)
    await v.agent.set_velocity((5, 0, 0))
    await clock.sleep(10)  # at full speed by now
    await v.agent.set_velocity((4.8, 1.4, 0))  # re-commanded while already fast
    positions = []
    for _ in range(4000):  # 40 s: long enough to brake from 5 m/s at 0.5 m/s2, then hold
        await clock.sleep(0.01)
        positions.append(v.state.position)
    assert all(FENCE.contains(p) for p in positions), max(p.x for p in positions)
    assert v.state.velocity == Vec3()
    assert positions[-1] == positions[-300]  # it holds still
    # and not absurdly early: within braking distance plus the guard's lead of the edge
    braking_m = 25 / (2 * accel) if accel else 0.0
    assert positions[-1].x >= 50 - braking_m - 1.0 - 0.05
    await v.close()


async def test_fence_guard_counts_the_braking_from_the_current_velocity():
    """Slowing from 4 to 0.5 m/s at 1 m/s2 takes 3.5 s and 7.9 m: the guard must plan with the
    speed the vehicle has, not only the one commanded."""
    v = sim_vehicle(start=(0.0, 0.0, 10.0), max_accel_m_s2=1.0)
    await v.connect()
    v.set_autonomy(True)
    await v.agent.set_velocity((4, 0, 0))
    await clock.sleep(10)
    await v.agent.set_velocity((0.5, 0, 0))
    xs = []
    for _ in range(3000):
        await clock.sleep(0.01)
        xs.append(v.state.position.x)
    assert max(xs) <= 50.0
    assert v.state.velocity == Vec3()
    await v.close()


async def test_fence_guard_counts_the_braking_of_a_descent():
    v = sim_vehicle(start=(0.0, 0.0, 29.0), bounds=Bounds(Limits(), Geofence(SQUARE, 5, 30)), max_accel_m_s2=1.0)
    await v.connect()
    v.set_autonomy(True)
    await v.agent.set_velocity((0, 0, -4))
    await clock.sleep(3.5)
    await v.agent.set_velocity((0, 0, -0.5))
    zs = []
    for _ in range(4000):
        await clock.sleep(0.01)
        zs.append(v.state.position.z)
    assert min(zs) >= 5.0
    await v.close()


async def test_fence_guard_for_climbing_velocity():
    v = sim_vehicle(start=(0.0, 0.0, 20.0))
    await v.connect()
    v.set_autonomy(True)
    await v.agent.set_velocity((0, 0, 2))
    await clock.sleep(20)
    s = v.state
    assert s.velocity == Vec3() and 29.5 <= s.position.z <= 30.0
    await v.close()


async def test_a_newer_command_cancels_the_fence_guard():
    """A climb commanded after a velocity command must not be cut short by that command's guard."""
    mock, v, _ = mock_vehicle()
    await fly(v)
    await v.agent.set_velocity((5, 0, 0))  # the guard would hold at ~9.8 s from now
    await clock.sleep(9.0)
    await v.agent.takeoff(29)  # 19 m at 2 m/s: 9.5 s
    await clock.sleep(12)
    assert [c.command for c in mock.calls][-2:] == ["set_velocity", "takeoff"]
    assert v.state.position.z == pytest.approx(29)
    await v.close()


async def test_goto_out_of_the_fence_or_across_it_is_rejected():
    concave = Geofence(((0, 0), (40, 0), (40, 40), (30, 40), (30, 10), (10, 10), (10, 40), (0, 40)), 0, 30)
    v = sim_vehicle(start=(5.0, 30.0, 10.0), bounds=Bounds(Limits(max_speed_m_s=5), concave))
    await v.connect()
    v.set_autonomy(True)
    with pytest.raises(CommandRejected) as info:
        await v.agent.goto((35, 30, 10), 2)  # both ends inside, the path crosses the notch
    assert info.value.reason is Reason.OUT_OF_BOUNDS and "path" in info.value.detail
    with pytest.raises(CommandRejected) as info:
        await v.agent.goto((5, 50, 10), 2)
    assert info.value.reason is Reason.OUT_OF_BOUNDS and "target" in info.value.detail
    await (await v.agent.goto((5, 5, 10), 5)).arrived(timeout_s=10)
    await v.agent.goto((35, 5, 10), 5)  # along the bottom: allowed
    await v.close()


# -- clipping --------------------------------------------------------------------------------------

async def test_clip_mode_clips_instead_of_rejecting():
    mock, v, _ = mock_vehicle(bounds=Bounds(Limits(max_speed_m_s=5, max_vertical_speed_m_s=1, clip=True), FENCE))
    await fly(v)
    cmd = await v.agent.goto((10, 0, 10), 12)
    assert mock.calls[-1].args == (Vec3(10, 0, 10), 5.0)
    await cmd.arrived(timeout_s=10)
    cmd = await v.agent.goto((80, 0, 40), 2)  # outside: clipped to the nearest point inside
    assert mock.calls[-1].args == (Vec3(50, 0, 30), 2.0)
    assert cmd.target == Vec3(50, 0, 30)
    await v.agent.set_velocity((6, 8, 0))
    vx, vy, vz = mock.calls[-1].args[0]
    assert math.hypot(vx, vy) == pytest.approx(5) and vx / vy == pytest.approx(6 / 8)
    await v.agent.set_velocity((0, 0, -3))
    assert mock.calls[-1].args[0] == Vec3(0, 0, -1)
    with pytest.raises(CommandRejected) as info:  # clipping never repairs malformed arguments
        await v.agent.goto((math.nan, 0, 10), 12)
    assert info.value.reason is Reason.INVALID
    await v.close()


async def test_without_clip_mode_nothing_is_clipped():
    mock, v, _ = mock_vehicle(bounds=Bounds(Limits(max_speed_m_s=5, max_vertical_speed_m_s=1), FENCE))
    await fly(v)
    for send, reason in [(lambda: v.agent.goto((10, 0, 10), 12), Reason.SPEED_LIMIT),
                         (lambda: v.agent.goto((80, 0, 10), 2), Reason.OUT_OF_BOUNDS),
                         (lambda: v.agent.set_velocity((0, 0, -3)), Reason.SPEED_LIMIT)]:
        with pytest.raises(CommandRejected) as info:
            await send()
        assert info.value.reason is reason
    assert [c.command for c in mock.calls] == ["arm", "takeoff"]
    await v.close()


async def test_speed_defaults_to_the_limit():
    mock, v, _ = mock_vehicle()
    await fly(v)
    await v.agent.goto((10, 0, 10))
    assert mock.calls[-1].args == (Vec3(10, 0, 10), 5.0)
    unlimited = sim_vehicle(bounds=Bounds())
    await unlimited.connect()
    unlimited.set_autonomy(True)
    with pytest.raises(CommandRejected) as info:
        await unlimited.agent.goto((10, 0, 10))
    assert info.value.reason is Reason.INVALID and "speed_m_s" in info.value.detail
    await unlimited.close()
    await v.close()


async def test_wait_autonomous():
    mock, v, _ = mock_vehicle()
    await v.connect()
    await v.arm()
    await v.takeoff(5)
    waiter = asyncio.ensure_future(v.agent.wait_autonomous())
    await clock.sleep(3)
    assert not waiter.done()
    v.set_autonomy(True)
    await asyncio.wait_for(waiter, 1)
    assert v.agent.autonomous and v.agent.state.autonomy
    with pytest.raises(TimeoutError):
        await v.wait_autonomy(False, timeout_s=2)
    await v.close()


async def test_closing_the_vehicle_cancels_pending_waits_with_a_hail_error():
    mock, v, _ = mock_vehicle()
    await fly(v)
    cmd = await v.agent.goto((40, 0, 10), 2)
    wait = asyncio.ensure_future(cmd.arrived())
    off = asyncio.ensure_future(v.wait_autonomy(False))
    await clock.sleep(1)
    await v.close()
    with pytest.raises(CommandCancelled) as info:
        await wait
    assert info.value.cause is Reason.LINK_LOST and "closed" in info.value.detail
    await asyncio.wait_for(off, 1)  # a waiter for the gate to close is woken too


async def test_a_goto_without_a_speed_climbs_within_the_vertical_limit():
    from hail import Bounds, Limits
    from hail.testing import MockDriver

    mock = MockDriver.create("v1")
    v = Vehicle(mock, bounds=Bounds(Limits(max_speed_m_s=5.0, max_vertical_speed_m_s=1.0)))
    await v.connect()
    await v.arm()
    await v.takeoff(10.0)
    await v.wait_until(lambda s: s.position.z >= 10.0 - 1e-9, 60)
    v.set_autonomy(True)
    await v.agent.goto((3.0, 0.0, 14.0))  # 5 m long, 4 m up: at 5 m/s the climb would be 4 m/s
    target, speed = mock.commands("goto")[-1].args
    assert speed == pytest.approx(1.0 * 5.0 / 4.0)
    await v.agent.goto((20.0, 0.0, 14.0))  # level: the speed limit itself
    assert mock.commands("goto")[-1].args[1] == 5.0
    await v.close()


async def test_every_wait_an_algorithm_can_time_out_on_raises_a_hail_error():
    from hail import AutonomyTimeout, HailError, WaitTimeout
    from hail.testing import MockDriver

    v = Vehicle(MockDriver.create("w1"))
    await v.connect()
    with pytest.raises(AutonomyTimeout) as info:
        await v.agent.wait_autonomous(timeout_s=2.0)
    assert isinstance(info.value, HailError) and isinstance(info.value, TimeoutError)
    assert "2 s" in str(info.value) and clock.now() == pytest.approx(2.0)
    with pytest.raises(WaitTimeout):
        async with clock.timeout(1.5):
            await clock.sleep(10)
    with pytest.raises(WaitTimeout):
        await clock.wait_for(clock.sleep(10), 0.5)
    with pytest.raises(WaitTimeout):  # and a vehicle state that never comes
        await v.wait_until(lambda s: s.in_air, 1.0)
    await v.close()


# -- readiness hold-off ----------------------------------------------------------------------------

async def test_one_bad_health_sample_does_not_close_the_gate():
    mock, v, events = mock_vehicle(telemetry_period_s=0.1)
    await fly(v)
    mock.options.position_known = False
    await clock.sleep(0.25)  # two samples with the position unknown, less than the 0.5 s hold-off
    mock.options.position_known = True
    await clock.sleep(2)
    assert v.autonomy
    assert not [e for _, kind, e in events if kind == "event" and e["event"] == "autonomy_off"]
    await v.close()


@pytest.mark.parametrize("flag", ["position_known", "armed"])
async def test_a_persistent_bad_flag_closes_the_gate_at_the_hold_off(flag):
    mock, v, events = mock_vehicle(telemetry_period_s=0.1)
    await fly(v)
    if flag == "armed":
        mock._flight.armed = False  # the vehicle reports itself disarmed (in the air: a fault)
    else:
        mock.options.position_known = False
    t_bad = None
    while v.autonomy:
        await clock.sleep(0.01)
        if t_bad is None and not v.state.ready:
            t_bad = v.telemetry.time_s  # the first bad sample
    offs = [(t, e) for t, kind, e in events if kind == "event" and e["event"] == "autonomy_off"]
    assert len(offs) == 1 and offs[0][1]["detail"].startswith("NOT_READY")
    assert offs[0][0] == pytest.approx(t_bad + 0.5)
    await v.close()


async def test_link_staleness_has_no_hold_off():
    mock, v, events = mock_vehicle(telemetry_period_s=0.1)
    await fly(v)
    mock.drop_link()
    t_drop = clock.now()
    while v.autonomy:
        await clock.sleep(0.01)
    assert clock.now() - t_drop <= 1.0 + 0.1 + 0.02  # the age limit and one period, no extra hold-off
    await v.close()


async def test_staleness_is_judged_the_age_limit_after_the_last_sample_however_many_came_before():
    """One staleness timer serves a stream of samples: after 30 fresh ones it still closes the gate
    exactly when the last sample turns too old, not at an earlier sample's deadline, and not later."""
    mock, v, events = mock_vehicle(telemetry_period_s=0.1)
    await fly(v)
    await clock.sleep(3.05)  # some 30 periodic samples, each moving the deadline along
    assert v.autonomy
    last = v.telemetry
    mock.drop_link()
    for _ in range(500):  # 5 s: well past the age limit
        await clock.sleep(0.01)
        assert v.telemetry is last  # no sample after the drop
    offs = [(t, e) for t, kind, e in events if kind == "event" and e["event"] == "autonomy_off"]
    assert len(offs) == 1 and offs[0][1]["detail"].startswith("LINK_LOST")
    assert offs[0][0] == pytest.approx(last.time_s + 1.0 * 1.001, abs=1e-9)
    await v.close()


async def test_a_goto_whose_braking_leaves_the_fence_is_rejected():
    """East at 5 m/s in a corridor |y| <= 3: a goto 1 m ahead and 1 m north would brake past
    the target out of the corridor, so it is refused, saying why; a far one is accepted."""
    corridor = Geofence(((-100.0, -3.0), (400.0, -3.0), (400.0, 3.0), (-100.0, 3.0)), 0, 30)
    v = sim_vehicle(start=(0.0, 0.0, 10.0), bounds=Bounds(Limits(), corridor), max_accel_m_s2=1.0)
    await v.connect()
    v.set_autonomy(True)
    await v.agent.set_velocity((5, 0, 0))
    await clock.sleep(6)
    x = v.state.position.x
    with pytest.raises(CommandRejected) as info:
        await v.agent.goto((x + 1, 1, 10), 1.0)
    assert info.value.reason is Reason.OUT_OF_BOUNDS and "braking" in info.value.detail
    await v.agent.goto((x + 60, 1, 10), 1.0)
    ys = []
    for _ in range(3000):
        await clock.sleep(0.01)
        ys.append(v.state.position.y)
    assert max(map(abs, ys)) <= 3.0
    await v.close()


async def test_arrival_has_a_horizontal_and_a_vertical_tolerance():
    """Arrival is a cylinder: a vertical error beyond ``vertical_m`` is not arrived however close
    horizontally, and ``tolerance_m`` sets both."""
    mock, v, _ = mock_vehicle()
    await fly(v)  # at (0, 0, 10)
    here = v.state.position
    assert (await v.arrived((here.x + 0.4, here.y, here.z + 0.4), timeout_s=1)) is not None  # defaults 0.5 / 0.5
    with pytest.raises(ArrivalTimeout):
        await v.arrived((here.x + 0.4, here.y, here.z + 0.6), timeout_s=1)
    with pytest.raises(ArrivalTimeout):
        await v.arrived((here.x + 0.6, here.y, here.z), timeout_s=1)
    assert await v.arrived((here.x + 0.6, here.y, here.z + 0.9), timeout_s=1, horizontal_m=0.7, vertical_m=1.0)
    with pytest.raises(ArrivalTimeout):
        await v.arrived((here.x, here.y, here.z + 0.3), 0.2, timeout_s=1)  # tolerance_m: vertical too
    with pytest.raises(ArrivalTimeout):  # horizontal_m overrides tolerance_m for the plane only
        await v.arrived((here.x + 0.3, here.y, here.z), 0.2, timeout_s=1, vertical_m=5)
    await v.close()
