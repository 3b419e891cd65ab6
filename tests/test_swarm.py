"""``Swarm``: the multi-vehicle launch (layered, staggered, autonomy only once all are ready)
and the all-or-none autonomy switch."""

from __future__ import annotations

import asyncio

import pytest

from hail_drivers.sim import SimDriver
from hail import CommandCancelled, CommandRejected, Reason, Swarm, Vec3, Vehicle, clock
from hail.driver import RunContext, VehicleSpec
from hail.testing import MockDriver


def mock_swarm(n: int = 3, **options) -> tuple[Swarm, list[MockDriver], list]:
    events: list = []
    mocks = [MockDriver.create(f"v{i}", start=(4.0 * i, 0, 0), **options) for i in range(n)]
    vehicles = [Vehicle(m, on_event=lambda kind, rec: events.append((clock.now(), kind, rec))) for m in mocks]
    return Swarm(vehicles), mocks, events


def takeoff_times(mocks) -> list[float]:
    return [m.commands("takeoff")[0].time_s for m in mocks]


async def test_launch_layers_vehicles_first_launched_highest():
    swarm, mocks, _ = mock_swarm(3)
    await swarm.connect(5)
    plan = await swarm.launch(10.0, separation_m=3.0, stagger_s=1.0)
    assert plan == {"v0": 16.0, "v1": 13.0, "v2": 10.0}
    assert list(plan) == ["v0", "v1", "v2"]  # launch order
    for m, alt in zip(mocks, (16.0, 13.0, 10.0)):
        assert m.commands("takeoff")[0].args == (alt,)
    for v, alt in zip(swarm, (16.0, 13.0, 10.0)):
        assert v.state.position.z == pytest.approx(alt, abs=0.3)
    await swarm.close()


async def test_launch_lowest_first_reverses_the_layers():
    swarm, mocks, _ = mock_swarm(3)
    await swarm.connect(5)
    plan = await swarm.launch(5.0, separation_m=2.0, stagger_s=0.5, highest_first=False)
    assert plan == {"v0": 5.0, "v1": 7.0, "v2": 9.0}
    await swarm.close()


@pytest.mark.parametrize("lag_s", [0.0, 0.4])
async def test_launch_staggers_takeoffs(lag_s):
    swarm, mocks, _ = mock_swarm(4, lag_s=lag_s)
    await swarm.connect(5)
    t0 = clock.now()
    await swarm.launch(8.0, separation_m=2.0, stagger_s=2.5)
    times = takeoff_times(mocks)
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert gaps == pytest.approx([2.5, 2.5, 2.5])  # command latency does not add up
    assert times[0] == pytest.approx(t0 + lag_s)  # the first one does not wait (arm takes lag_s)
    for m in mocks:  # each armed right before its own takeoff
        assert m.commands("takeoff")[0].time_s - m.commands("arm")[0].time_s == pytest.approx(lag_s)
    await swarm.close()


async def test_launch_turns_autonomy_on_for_all_only_once_all_are_ready():
    swarm, mocks, events = mock_swarm(3, climb_rate_m_s=1.0)
    await swarm.connect(5)
    watch: list = []

    async def watcher():
        while True:
            watch.append((clock.now(), [v.autonomy for v in swarm], [v.ready for v in swarm],
                          [v.state.position.z for v in swarm]))
            await clock.sleep(0.1)

    task = asyncio.ensure_future(watcher())
    plan = await swarm.launch(6.0, separation_m=2.0, stagger_s=2.0, tolerance_m=0.3)
    t_launched = clock.now()
    await clock.sleep(0.2)
    task.cancel()
    assert any(t > t_launched for t, *_ in watch) and any(t < t_launched for t, *_ in watch)
    on_times = [t for t, kind, rec in events if kind == "event" and rec["event"] == "autonomy_on"]
    assert len(on_times) == 3 and len(set(on_times)) == 1 and on_times[0] == t_launched
    # The last vehicle takes off at 4 s and climbs 6 m at 1 m/s: all hold their layers from ~9.7 s.
    assert t_launched >= 4.0 + 5.7 - 1e-6
    for t, autonomy, ready, z in watch:
        if t < t_launched:
            assert not any(autonomy), t
        elif t > t_launched:
            assert all(autonomy) and all(ready)
    for v in swarm:
        assert abs(v.state.position.z - plan[v.id]) <= 0.3
    await swarm.close()


async def test_launch_without_autonomy_leaves_the_gate_to_the_operator():
    swarm, _, _ = mock_swarm(2)
    await swarm.connect(5)
    await swarm.launch(5.0, stagger_s=0.0, autonomy=False)
    assert not any(v.autonomy for v in swarm) and all(v.ready for v in swarm)
    swarm.set_autonomy(True)
    assert all(v.autonomy for v in swarm)
    await swarm.close()


async def test_launch_leaves_airborne_vehicles_where_they_are():
    ctx = RunContext(frame=None)
    flying = Vehicle(SimDriver(VehicleSpec("air", "sim", start=Vec3(0, 0, 7)), ctx))
    grounded = MockDriver.create("ground", start=(5, 0, 0))
    swarm = Swarm([flying, Vehicle(grounded)])
    await swarm.connect(5)
    t0 = clock.now()
    plan = await swarm.launch(10.0, separation_m=2.0, stagger_s=3.0)
    assert plan == {"air": 7.0, "ground": 10.0}
    # The airborne one was skipped, so the first one launched takes off at once.
    assert grounded.commands("takeoff")[0].time_s == pytest.approx(t0)
    assert all(v.autonomy for v in swarm)
    await swarm.close()


async def test_launch_times_out_naming_the_late_vehicle():
    fast = MockDriver.create("fast", climb_rate_m_s=2.0)
    slow = MockDriver.create("slow", start=(5, 0, 0), climb_rate_m_s=0.1)
    swarm = Swarm([Vehicle(fast), Vehicle(slow)])
    await swarm.connect(5)
    with pytest.raises(CommandRejected) as info:
        await swarm.launch(10.0, separation_m=2.0, stagger_s=1.0, timeout_s=20)
    assert info.value.reason is Reason.NOT_READY and info.value.command == "launch"
    assert "slow" in info.value.detail and "fast" not in info.value.detail
    assert not any(v.autonomy for v in swarm)
    await swarm.close()


async def test_set_autonomy_is_all_or_none_and_names_who_is_not_ready():
    swarm, mocks, _ = mock_swarm(3)
    await swarm.connect(5)
    v0, v1, v2 = swarm
    await v0.arm()
    await v0.takeoff(5)
    await v2.arm()  # armed, on the ground
    await clock.sleep(3)
    with pytest.raises(CommandRejected) as info:
        swarm.set_autonomy(True)
    assert info.value.reason is Reason.NOT_READY
    assert "v1: not armed" in info.value.detail and "v2: not airborne" in info.value.detail
    assert "v0" not in info.value.detail
    assert not any(v.autonomy for v in swarm)  # none, although v0 was ready
    await v1.arm()
    await v1.takeoff(5)
    await v2.takeoff(5)
    await clock.sleep(3)
    swarm.set_autonomy(True)
    assert all(v.autonomy for v in swarm)
    await swarm.close()


async def test_set_autonomy_reports_a_lost_link():
    swarm, mocks, _ = mock_swarm(2)
    await swarm.connect(5)
    await swarm.launch(5.0, stagger_s=0.0, autonomy=False)
    mocks[1].drop_link()
    await clock.sleep(2)
    with pytest.raises(CommandRejected) as info:
        swarm.set_autonomy(True)
    assert info.value.reason is Reason.LINK_LOST and info.value.detail.startswith("v1: ")
    assert not any(v.autonomy for v in swarm)
    await swarm.close()


async def test_set_autonomy_off_cancels_every_vehicles_pending_waits():
    swarm, mocks, _ = mock_swarm(2)
    await swarm.connect(5)
    await swarm.launch(5.0, stagger_s=0.0)
    cmds = [await a.goto((30 + 4 * i, 0, 5), 1) for i, a in enumerate(swarm.agents)]
    waits = [asyncio.ensure_future(c.arrived()) for c in cmds]
    await clock.sleep(2)
    swarm.set_autonomy(False)
    results = await asyncio.gather(*waits, return_exceptions=True)
    assert all(isinstance(r, CommandCancelled) and r.cause is Reason.NOT_AUTONOMOUS for r in results)
    await clock.sleep(0)
    assert all(m.calls[-1].command == "hold" for m in mocks)
    await swarm.close()


async def test_swarm_container_and_broadcast_helpers():
    swarm, mocks, _ = mock_swarm(3, reject={"land": "not now"})
    await swarm.connect(5)
    assert len(swarm) == 3 and [v.id for v in swarm] == ["v0", "v1", "v2"]
    assert swarm["v1"].driver is mocks[1]
    assert [a.id for a in swarm.agents] == ["v0", "v1", "v2"]
    await swarm.launch(5.0, stagger_s=0.0)
    assert await swarm.hold() == [None, None, None]
    results = await swarm.land()
    assert all(isinstance(r, CommandRejected) and r.reason is Reason.VEHICLE_REJECTED for r in results)
    assert all(m.calls[-1].command == "land" for m in mocks)
    await swarm.close()
