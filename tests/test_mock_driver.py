"""``MockDriver``: records what reached it, and does what it is scripted to (reject, lag, drop
the link, fail, withhold a capability), on virtual time."""

from __future__ import annotations

import asyncio

import pytest

from hail import Bounds, CommandRejected, ConfigError, DriverError, LinkError, Reason, Vec3, Vehicle, clock
from hail.driver import CAPABILITIES
from hail.testing import Applied, Call, MockDriver


async def collect(mock: MockDriver, seconds: float) -> list:
    """Every telemetry sample the driver yields for ``seconds`` of virtual time."""
    got = []

    async def read():
        async for tel in mock.telemetry():
            got.append(tel)

    task = asyncio.ensure_future(read())
    await clock.sleep(seconds)
    task.cancel()
    return got


async def test_records_every_command_with_time_and_arguments():
    mock = MockDriver.create("m1", start=(1, 2, 0))
    await mock.connect()
    await mock.arm()
    await clock.sleep(1)
    await mock.takeoff(5.0)
    await clock.sleep(3)
    await mock.goto(Vec3(10, 2, 5), 3.0)
    await clock.sleep(1.5)
    await mock.set_velocity(Vec3(0, 1, 0))
    await mock.hold()
    await clock.sleep(0.25)
    await mock.land()
    assert mock.calls == [
        Call(0.0, "arm"), Call(1.0, "takeoff", (5.0,)), Call(4.0, "goto", (Vec3(10, 2, 5), 3.0)),
        Call(5.5, "set_velocity", (Vec3(0, 1, 0),)), Call(5.5, "hold"), Call(5.75, "land"),
    ]
    assert mock.commands("goto") == [Call(4.0, "goto", (Vec3(10, 2, 5), 3.0))]
    assert mock.commands() == mock.calls
    await mock.close()


async def test_refused_and_failed_commands_are_recorded_too():
    mock = MockDriver.create(reject={"goto": "busy"}, fail=["hold"])
    await mock.connect()
    with pytest.raises(CommandRejected):
        await mock.goto(Vec3(1, 0, 0), 1)
    with pytest.raises(RuntimeError):
        await mock.hold()
    assert [c.command for c in mock.calls] == ["goto", "hold"]
    await mock.close()


async def test_motion_is_straight_at_the_commanded_speed():
    mock = MockDriver.create(start=(0, 0, 0), climb_rate_m_s=2.0, telemetry_period_s=0.25)
    await mock.connect()
    await mock.arm()
    await mock.takeoff(4.0)
    samples = await collect(mock, 2.25)
    assert samples[-1].position == Vec3(0, 0, 4) and samples[-1].in_air and samples[-1].armed
    assert any(s.position.z == pytest.approx(2.0) for s in samples)  # half way at 1 s
    t0 = clock.now()
    await mock.goto(Vec3(6, 8, 4), 2.0)  # 10 m at 2 m/s
    samples = await collect(mock, 6.0)
    mid = [s for s in samples if s.time_s == pytest.approx(t0 + 2.5)]
    assert mid and mid[0].position.dist((3, 4, 4)) < 1e-9 and mid[0].velocity.norm() == pytest.approx(2.0)
    arrival = [s for s in samples if s.position == Vec3(6, 8, 4)]
    assert arrival[0].time_s == pytest.approx(t0 + 5.0) and arrival[0].velocity == Vec3()
    assert arrival[0].target == Vec3(6, 8, 4) and arrival[0].mode == "HOLD"
    await mock.land()
    samples = await collect(mock, 3.0)
    assert samples[-1].position == Vec3(6, 8, 0) and not samples[-1].in_air and not samples[-1].armed
    await mock.close()


async def test_telemetry_period_option():
    mock = MockDriver.create(telemetry_period_s=0.2)
    await mock.connect()
    samples = await collect(mock, 2.05)
    times = [s.time_s for s in samples]
    assert times[0] == 0.0 and len(times) == 11
    assert all(b - a == pytest.approx(0.2) for a, b in zip(times, times[1:]))
    await mock.close()


async def test_lag_delays_acceptance_by_lag_s():
    mock = MockDriver.create(lag_s=1.5, start=(0, 0, 0))
    await mock.connect()
    t0 = clock.now()
    await mock.arm()
    assert clock.now() - t0 == pytest.approx(1.5)
    assert mock.calls[-1].time_s == t0  # recorded when it reached the vehicle
    await mock.takeoff(3)
    await clock.sleep(2)
    t1 = clock.now()
    task = asyncio.ensure_future(mock.goto(Vec3(10, 0, 3), 1.0))
    await clock.sleep(1.0)
    assert not task.done()
    assert mock._snapshot().position == Vec3(0, 0, 3)  # not moving before it was accepted
    await task
    assert clock.now() - t1 == pytest.approx(1.5)
    await clock.sleep(2)
    assert mock._snapshot().position.dist((2, 0, 3)) < 1e-9  # moving since acceptance
    await mock.close()


async def test_lag_through_the_agent():
    mock = MockDriver.create(lag_s=0.75)
    v = Vehicle(mock)
    await v.connect()
    await v.arm()
    await v.takeoff(5)
    await v.wait_until(lambda s: s.position.z >= 5, 10)
    v.set_autonomy(True)
    t0 = clock.now()
    await v.agent.goto((5, 0, 5), 1)
    assert clock.now() - t0 == pytest.approx(0.75)
    await v.close()


async def test_drop_link_and_restore():
    mock = MockDriver.create()
    await mock.connect()
    mock.drop_link()
    assert not mock.link_up
    with pytest.raises(LinkError):
        await mock.arm()
    assert mock.calls[-1].command == "arm"  # it got as far as the radio
    assert all(s.time_s == 0.0 for s in await collect(mock, 3))  # silent since (the queue held one)
    mock.restore_link()
    t_restore = clock.now()
    times = [s.time_s for s in await collect(mock, 1.01)]
    assert len(times) >= 2 and all(t >= t_restore for t in times)
    assert all(b - a == pytest.approx(0.5) for a, b in zip(times, times[1:]))  # periodic again
    await mock.arm()
    await mock.close()


async def test_drop_link_at_s_option():
    mock = MockDriver.create(drop_link_at_s=2.0, telemetry_period_s=0.5)
    v = Vehicle(mock, max_telemetry_age_s=1.0)
    await v.connect()
    await v.arm()
    await v.takeoff(5)
    states = []

    async def read():
        async for s in v.states():
            states.append(s)

    reader = asyncio.ensure_future(read())
    await clock.sleep(5)
    reader.cancel()
    assert max(s.time_s for s in states) <= 2.0
    assert not mock.link_up
    reason, detail = v.readiness()
    assert reason is Reason.LINK_LOST and "old" in detail
    assert not v.state.link_ok
    with pytest.raises(CommandRejected) as info:
        await v.hold()  # the operator path has no gate: the driver itself reports the link
    assert info.value.reason is Reason.LINK_LOST
    await v.close()


async def test_unsupported_capability():
    mock = MockDriver.create(unsupported=["velocity", "land"])
    assert mock.capabilities == frozenset(CAPABILITIES) - {"velocity", "land"}
    await mock.connect()
    with pytest.raises(CommandRejected) as info:
        await mock.set_velocity(Vec3(1, 0, 0))
    assert info.value.reason is Reason.UNSUPPORTED
    v = Vehicle(MockDriver.create("m2", unsupported=["velocity"]))
    await v.connect()
    await v.arm()
    await v.takeoff(5)
    await clock.sleep(3)
    v.set_autonomy(True)
    with pytest.raises(CommandRejected) as info:
        await v.agent.set_velocity((1, 0, 0))
    assert info.value.reason is Reason.UNSUPPORTED and "velocity" in info.value.detail
    with pytest.raises(CommandRejected) as info:
        await v.set_velocity((1, 0, 0))
    assert info.value.reason is Reason.UNSUPPORTED
    assert [c.command for c in v.driver.calls] == ["arm", "takeoff"]  # the agent stopped both
    await mock.close()
    await v.close()


async def test_reject_option_and_attribute():
    mock = MockDriver.create(reject={"takeoff": "preflight checks failed"})
    await mock.connect()
    await mock.arm()
    with pytest.raises(CommandRejected) as info:
        await mock.takeoff(5)
    assert info.value.reason is Reason.VEHICLE_REJECTED and info.value.detail == "preflight checks failed"
    del mock.reject["takeoff"]
    await mock.takeoff(5)
    mock.reject["goto"] = "geofence breach predicted"
    with pytest.raises(CommandRejected) as info:
        await mock.goto(Vec3(1, 1, 5), 1)
    assert info.value.reason is Reason.VEHICLE_REJECTED and info.value.command == "goto"
    assert "geofence breach predicted" in str(info.value)
    await mock.close()


async def test_refuses_what_a_vehicle_would():
    mock = MockDriver.create()
    await mock.connect()
    with pytest.raises(CommandRejected) as info:
        await mock.takeoff(5)
    assert info.value.reason is Reason.VEHICLE_REJECTED and "not armed" in info.value.detail
    with pytest.raises(CommandRejected) as info:
        await mock.goto(Vec3(1, 0, 0), 1)
    assert info.value.reason is Reason.VEHICLE_REJECTED and "not in air" in info.value.detail
    with pytest.raises(CommandRejected):
        await mock.set_velocity(Vec3(1, 0, 0))
    await mock.close()


async def test_fail_option_is_a_driver_bug_the_agent_translates():
    mock = MockDriver.create(fail=["arm"])
    await mock.connect()
    with pytest.raises(RuntimeError):
        await mock.arm()
    v = Vehicle(MockDriver.create("m2", fail=["arm"]))
    await v.connect()
    with pytest.raises(DriverError) as info:
        await v.arm()
    assert isinstance(info.value.__cause__, RuntimeError)
    await mock.close()
    await v.close()


async def test_position_known_option():
    mock = MockDriver.create(position_known=False)
    await mock.connect()
    samples = await collect(mock, 1)
    assert samples and not any(s.position_known for s in samples)
    await mock.close()


async def test_telemetry_needs_connect_and_ends_at_close():
    mock = MockDriver.create()
    with pytest.raises(LinkError):
        async for _ in mock.telemetry():
            pass
    await mock.connect()
    ended = asyncio.Event()

    async def read():
        async for _ in mock.telemetry():
            pass
        ended.set()

    task = asyncio.ensure_future(read())
    await clock.sleep(1)
    await mock.close()
    await mock.close()  # idempotent
    await asyncio.wait_for(ended.wait(), 1)
    await task


async def _flying(**options) -> MockDriver:
    mock = MockDriver.create(**options)
    await mock.connect()
    await mock.arm()
    await mock.takeoff(3.0)
    await clock.sleep(5)
    return mock


async def test_a_command_cancelled_in_its_lag_is_not_carried_out():
    mock = await _flying(lag_s=1.0)
    t0 = clock.now()
    task = asyncio.ensure_future(mock.goto(Vec3(10, 0, 3), 2.0))
    await clock.sleep(0.5)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert clock.now() == t0 + 0.5  # given up at once
    await clock.sleep(3)
    assert mock._snapshot().position == Vec3(0, 0, 3) and mock._snapshot().mode == "HOLD"
    assert mock.commands("goto") == [Call(t0, "goto", (Vec3(10, 0, 3), 2.0))]  # it reached the mock...
    assert [a.call.command for a in mock.applied] == ["arm", "takeoff"]  # ...and was not carried out
    await mock.close()


async def test_a_late_effect_is_carried_out_after_the_lag_then_the_cancellation_is_raised():
    mock = await _flying(lag_s=1.0, late_effect=["goto"])
    t0 = clock.now()
    task = asyncio.ensure_future(mock.goto(Vec3(10, 0, 3), 2.0))
    await clock.sleep(0.25)
    task.cancel()
    await clock.sleep(0.25)
    task.cancel()  # cancelled again: the message is still on its way
    await clock.sleep(0.25)
    assert not task.done() and mock._snapshot().position == Vec3(0, 0, 3)  # waiting out the lag
    with pytest.raises(asyncio.CancelledError):
        await task
    assert clock.now() == t0 + 1.0  # the cancellation surfaces only once the vehicle acted
    call = Call(t0, "goto", (Vec3(10, 0, 3), 2.0))
    assert mock.applied[-1] == Applied(t0 + 1.0, call, after_cancel=True)
    assert mock._snapshot().mode == "GOTO" and mock._snapshot().target == Vec3(10, 0, 3)
    await clock.sleep(5)
    assert mock._snapshot().position == Vec3(10, 0, 3)  # and it flew there
    await mock.close()


async def test_a_late_effect_through_a_timeout_arms_the_vehicle():
    mock = MockDriver.create(lag_s=2.0, late_effect=["arm"])
    await mock.connect()
    with pytest.raises(TimeoutError):
        async with asyncio.timeout(0.5):
            await mock.arm()
    assert clock.now() == 2.0 and mock._snapshot().armed
    assert mock.applied == [Applied(2.0, Call(0.0, "arm"), after_cancel=True)]
    await mock.close()


async def test_a_late_effect_the_vehicle_refuses_changes_nothing():
    mock = MockDriver.create(lag_s=1.0, late_effect=["takeoff"])
    await mock.connect()
    task = asyncio.ensure_future(mock.takeoff(5.0))  # not armed: the vehicle will refuse
    await clock.sleep(0.5)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):  # the cancellation, not the refusal: no one is listening
        await task
    assert clock.now() == 1.0 and mock.applied == [] and not mock._snapshot().in_air
    await mock.close()


async def test_unresponsive_connect_raises_link_error_after_its_timeout():
    mock = MockDriver.create(unresponsive=True)
    with pytest.raises(LinkError, match="no vehicle answered within 3 s"):
        await mock.connect(timeout_s=3.0)
    assert clock.now() == 3.0
    with pytest.raises(LinkError, match="while not connected"):
        await mock.arm()
    await mock.close()


async def test_close_cancels_and_awaits_everything_the_mock_started():
    before = asyncio.all_tasks()
    mock = await _flying(drop_link_at_s=100.0, telemetry_period_s=0.2)
    await mock.goto(Vec3(50, 0, 3), 1.0)  # an arrival pending
    assert [t.get_name() for t in asyncio.all_tasks() - before] == ["hail-mock-telemetry-mock1"]
    await mock.close()
    assert mock.closed
    assert not [t for t in asyncio.all_tasks() - before if not t.done()]
    calls = len(mock.calls)
    await clock.sleep(200)  # past the link drop and the arrival: neither fires after close
    assert mock.link_up and mock._mode == "GOTO"
    with pytest.raises(LinkError, match="mock1: hold: driver is closed"):
        await mock.hold()
    assert len(mock.calls) == calls  # a command after close reaches nothing


@pytest.mark.parametrize("options", [
    {"lag_s": -1}, {"telemetry_period_s": 0}, {"bogus": 1}, {"unsupported": ["set_velocity"]},
    {"reject": {"velocity": "no"}}, {"fail": ["fly"]}, {"late_effect": ["velocity"]}, {"unresponsive": "maybe"},
])
def test_bad_options_are_config_errors(options):
    with pytest.raises(ConfigError) as info:
        MockDriver.create(**options)
    assert info.value.path.startswith("options.")
    assert next(iter(options)) in info.value.path


def test_mock_is_a_virtual_driver():
    assert MockDriver.virtual and MockDriver.name == "mock"
    assert MockDriver.create().vehicle_id == "mock1"
    assert Vehicle(MockDriver.create("x"), bounds=Bounds()).id == "x"
