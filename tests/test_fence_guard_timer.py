"""The fence guard keeps one timer across a stream of velocity commands: a deadline that moves later
lets the armed timer fire and look again, one that moves earlier re-arms it, and either way the hold
falls exactly at the latest command's deadline, once."""

from __future__ import annotations

import hail
from hail import Geofence, Vec3, clock
from hail.bounds import Bounds
from hail.fence_guard import LEAD_S, FenceGuard
from hail.types import Telemetry
from hail.vloop import running_loop

SQUARE = Geofence(((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)), 0.0, 5.0)


class _Driver:
    def stopping_time_s(self, speed_m_s):
        return 0.0  # an instant change of velocity


class _Vehicle:
    """What the guard reads of a ``hail.vehicle.Vehicle``, and the holds it asks for (loop times)."""

    def __init__(self):
        self.bounds = Bounds(geofence=SQUARE)
        self.driver = _Driver()
        self.tel = None
        self.holds: list[float] = []

    def at(self, x: float, y: float) -> None:
        self.tel = Telemetry(clock.now(), Vec3(x, y, 1.0), Vec3(), in_air=True)

    def _telemetry_now(self):
        return self.tel

    def safety_hold(self, event, detail):
        assert event == "fence_guard_hold"
        self.holds.append(running_loop().time())


def _scheduled():
    """The live timers on the loop."""
    return sum(not entry[2].cancelled() for entry in running_loop()._scheduled)


def _watching(velocity: Vec3) -> tuple[_Vehicle, FenceGuard, float]:
    """A guard over a vehicle at rest mid-square, watching ``velocity``; with the loop time it started."""
    v = _Vehicle()
    guard = FenceGuard(v)
    t0 = running_loop().time()
    v.at(5.0, 5.0)
    guard.watch(velocity)
    return v, guard, t0


def test_a_deadline_moved_later_holds_at_the_later_one_only():
    async def main():
        v, guard, t0 = _watching(Vec3(1.0, 0.0, 0.0))  # 5 m to the east edge: due at t0 + 4.8
        first = guard._timer
        await clock.sleep(2.0)
        v.at(7.0, 5.0)
        guard.watch(Vec3(-1.0, 0.0, 0.0))  # 7 m to the west edge: due at t0 + 2 + 6.8, later
        assert guard._timer is first and guard.due_s == running_loop().time() + 7.0 - LEAD_S
        await clock.sleep(20.0)
        return t0, v.holds, guard

    t0, holds, guard = hail.run_virtual(main())
    assert holds == [t0 + 2.0 + (7.0 - LEAD_S)]
    assert guard.due_s is None and guard._timer is None


def test_a_deadline_moved_earlier_re_arms_for_it():
    async def main():
        v, guard, t0 = _watching(Vec3(-1.0, 0.0, 0.0))  # due at t0 + 4.8
        first = guard._timer
        await clock.sleep(1.0)
        v.at(4.0, 5.0)
        guard.watch(Vec3(-2.0, 0.0, 0.0))  # 4 m at 2 m/s: due at t0 + 1 + 1.8, earlier
        assert guard._timer is not first and first.cancelled()
        assert _scheduled() == 1
        await clock.sleep(20.0)
        return t0, v.holds

    t0, holds = hail.run_virtual(main())
    assert holds == [t0 + 1.0 + (2.0 - LEAD_S)]


def test_a_disarmed_guard_never_holds_and_a_cancelled_one_leaves_no_timer():
    async def main():
        v, guard, _t0 = _watching(Vec3(1.0, 0.0, 0.0))
        guard.disarm()  # a velocity command on its way, whose driver call outlasts the deadline
        await clock.sleep(10.0)
        assert v.holds == [] and guard._timer is None
        guard.watch(Vec3(1.0, 0.0, 0.0))
        assert _scheduled() == 1
        guard.cancel()
        assert _scheduled() == 0 and guard.due_s is None
        guard.watch(Vec3(1.0, 0.0, 0.0))
        guard.watch(Vec3())  # a stop needs no guard: the armed timer goes
        assert _scheduled() == 0 and guard.due_s is None
        await clock.sleep(10.0)
        return v.holds

    assert hail.run_virtual(main()) == []
