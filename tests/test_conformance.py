"""``check_driver``: every shipped driver passes it, and deliberately broken drivers fail it
(the suite can fail, and it names the check that did)."""

from __future__ import annotations

import pytest

from hail_drivers.sim import SimDriver
from hail import Reason, Vec3, clock
from hail.driver import CAPABILITIES, RunContext, VehicleSpec
from hail.errors import CommandRejected
from hail.testing import Call, ConformanceReport, MockDriver, check_driver

ALL_CHECKS = [
    "declares name and capabilities", "connects and streams telemetry", "arms", "takes off to altitude",
    "goto honours the commanded speed", "velocity command moves the vehicle", "hold stops it",
    "lands and reports on ground", "closes (twice)",
]


def sim(**options) -> SimDriver:
    return SimDriver(VehicleSpec("c1", "sim", start=Vec3(0, 0, 0), options=options), RunContext(frame=None))


@pytest.mark.parametrize("options", [
    {}, {"max_accel_m_s2": 2.0}, {"max_accel_m_s2": 0.8}, {"telemetry_period_s": 0.2},
    {"stop_at_waypoints": False, "max_accel_m_s2": 1.5}, {"climb_rate_m_s": 3.0, "descent_rate_m_s": 1.0},
], ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()) or "defaults")
async def test_sim_driver_passes(options):
    report = await check_driver(sim(**options))
    assert isinstance(report, ConformanceReport)
    assert report.ok and report.failed == []
    assert report.passed == ALL_CHECKS
    assert report.driver == "sim"


@pytest.mark.parametrize("options", [
    {}, {"lag_s": 0.3}, {"telemetry_period_s": 0.2}, {"climb_rate_m_s": 0.5},
], ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()) or "defaults")
async def test_mock_driver_passes(options):
    report = await check_driver(MockDriver.create("c1", **options))
    assert report.ok and report.passed == ALL_CHECKS


async def test_mock_without_velocity_passes_by_refusing_it_as_unsupported():
    report = await check_driver(MockDriver.create("c1", unsupported=["velocity"]))
    assert report.ok and report.passed == ALL_CHECKS


# -- broken drivers ---------------------------------------------------------------------------------

class IgnoresSpeed(MockDriver):
    """Flies every goto at 4 m/s whatever it was told."""

    async def goto(self, target, speed_m_s):
        await super().goto(target, 4.0)


class Dawdles(MockDriver):
    """Flies every goto at a third of the commanded speed."""

    async def goto(self, target, speed_m_s):
        await super().goto(target, speed_m_s / 3)


class HoldKeepsGoing(MockDriver):
    """Acknowledges hold and does nothing."""

    async def hold(self):
        await self._command("hold")


class LeaksOnClose(MockDriver):
    """Not idempotent, and lets a native exception out."""

    async def close(self):
        if self._closed:
            raise OSError("socket already closed")
        await super().close()


class LeaksOnConnect(MockDriver):
    async def connect(self, timeout_s: float = 10.0):
        raise ConnectionRefusedError("udp://:14540 refused")


class GotoRaisesNative(MockDriver):
    async def goto(self, target, speed_m_s):
        raise ValueError("mavsdk: COMMAND_DENIED")


class HidesVelocityButFliesIt(MockDriver):
    """Says it cannot fly velocity commands, yet accepts them."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.capabilities = frozenset(CAPABILITIES) - {"velocity"}

    async def _command(self, command, *args):
        if command == "set_velocity":  # skip the capability check
            self.calls.append(Call(clock.now(), command, args))
            return
        await super()._command(command, *args)


class NeverSaysAirborne(MockDriver):
    def _snapshot(self):
        from dataclasses import replace

        return replace(super()._snapshot(), in_air=False)


class UnknownCapability(MockDriver):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.capabilities = frozenset(CAPABILITIES) | {"teleport"}


class LandsInTheAir(MockDriver):
    """Reports touchdown 3 m above the ground."""

    def _snapshot(self):
        from dataclasses import replace

        tel = super()._snapshot()
        return replace(tel, position=Vec3(tel.position.x, tel.position.y, 3.0)) if self._mode == "LANDED" else tel


class VelocityGoesSideways(MockDriver):
    async def set_velocity(self, velocity):
        await super().set_velocity(Vec3(velocity[1], velocity[0], velocity[2]))


BROKEN = [
    (IgnoresSpeed, "goto honours the commanded speed", "faster than"),
    (Dawdles, "goto honours the commanded speed", "speed not honoured"),
    (HoldKeepsGoing, "hold stops it", "timed out"),
    (LeaksOnClose, "closes (twice)", "non-HAIL exception leaked: OSError"),
    (LeaksOnConnect, "connects and streams telemetry", "non-HAIL exception leaked: ConnectionRefusedError"),
    (GotoRaisesNative, "goto honours the commanded speed", "DriverError"),
    (HidesVelocityButFliesIt, "velocity command moves the vehicle", "not in capabilities, yet accepted"),
    (NeverSaysAirborne, "takes off to altitude", "timed out"),
    (UnknownCapability, "declares name and capabilities", "teleport"),
    (LandsInTheAir, "lands and reports on ground", "landed at z=3.00"),
    (VelocityGoesSideways, "velocity command moves the vehicle", "moved"),
]


@pytest.mark.parametrize("cls, check, why", BROKEN, ids=[c.__name__ for c, _, _ in BROKEN])
async def test_broken_driver_fails_the_named_check(cls, check, why):
    report = await check_driver(cls.create("bad"), raise_on_failure=False)
    assert not report.ok
    failed = dict(report.failed)
    assert check in failed, report.failed
    assert why in failed[check], failed[check]
    assert check not in report.passed
    assert set(report.passed) | set(failed) <= set(ALL_CHECKS)


async def test_a_failing_driver_raises_by_default_listing_the_failures():
    with pytest.raises(AssertionError) as info:
        await check_driver(HoldKeepsGoing.create("bad"), step_timeout_s=5)
    text = str(info.value)
    assert "driver 'mock' failed" in text and "hold stops it" in text


async def test_a_connect_failure_skips_the_flight_but_still_closes():
    report = await check_driver(LeaksOnConnect.create("bad"), raise_on_failure=False)
    assert report.passed == ["declares name and capabilities", "closes (twice)"]
    assert [name for name, _ in report.failed] == ["connects and streams telemetry"]


async def test_broken_drivers_are_really_broken():
    """The doubles above misbehave as described (so their failures are the suite's findings)."""
    d = IgnoresSpeed.create("x")
    await d.connect()
    await d.arm()
    await d.takeoff(2)
    await d.goto(Vec3(1, 0, 2), 0.5)
    assert d._leg.v.norm() == pytest.approx(4.0)
    await d.close()
    h = HidesVelocityButFliesIt.create("y")
    assert "velocity" not in h.capabilities
    await h.connect()
    await h.arm()
    await h.takeoff(2)
    await h.set_velocity(Vec3(1, 0, 0))  # no UNSUPPORTED
    with pytest.raises(CommandRejected) as info:
        await MockDriver.create("z", unsupported=["velocity"]).set_velocity(Vec3(1, 0, 0))
    assert info.value.reason is Reason.UNSUPPORTED
    await h.close()
