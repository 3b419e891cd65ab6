"""``check_driver``: every shipped driver passes it, and deliberately broken drivers fail it
(the suite can fail, and it names the check that did)."""

from __future__ import annotations

import asyncio

import pytest

from hail_drivers.sim import SimDriver
from hail import LinkError, Reason, Vec3, clock
from hail.driver import CAPABILITIES, RunContext, VehicleSpec
from hail.driver_kit import call_at_run_time
from hail.errors import CommandRejected
from hail.model import Refused, plan_velocity
from hail.testing import Call, ConformanceReport, MockDriver, check_driver
from hail.testing.conformance import CONNECT_TIMEOUT
from gps_mock import NoisyGps, Px4Like

FLIGHT_CHECKS = [
    "arms", "takes off to altitude", "goto honours the commanded speed", "velocity command moves the vehicle",
    "hold stops it", "arming in the air is accepted and changes nothing", "lands and reports on ground",
    "a downward velocity command ends on the ground",
]
ALL_CHECKS = [
    "declares name and capabilities", "connects and streams telemetry", *FLIGHT_CHECKS, "telemetry ends at close",
    "closes (twice)", "a command after close raises LinkError", CONNECT_TIMEOUT,
]


def silent_mock() -> MockDriver:
    return MockDriver.create("silent", unresponsive=True)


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
    assert report.passed == [c for c in ALL_CHECKS if c != CONNECT_TIMEOUT]
    # a simulated vehicle always answers: the connect timeout is reported as not checked, not as passed
    assert [name for name, _ in report.not_applicable] == [CONNECT_TIMEOUT]
    assert "unresponsive" in report.not_applicable[0][1]
    assert report.driver == "sim"


@pytest.mark.parametrize("options", [
    {}, {"lag_s": 0.3}, {"telemetry_period_s": 0.2}, {"climb_rate_m_s": 0.5},
], ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()) or "defaults")
async def test_mock_driver_passes(options):
    report = await check_driver(MockDriver.create("c1", **options), unresponsive=silent_mock)
    assert report.ok and report.passed == ALL_CHECKS and report.not_applicable == []


async def test_mock_without_velocity_passes_by_refusing_it_as_unsupported():
    report = await check_driver(MockDriver.create("c1", unsupported=["velocity"]), unresponsive=silent_mock)
    assert report.ok
    # the ground-contact check needs a velocity command: not applicable, and named so
    assert report.not_applicable == [("a downward velocity command ends on the ground",
                                      "the driver has no velocity command")]
    assert report.passed == [c for c in ALL_CHECKS if c != "a downward velocity command ends on the ground"]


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
        if self._link.closed:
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

    async def _command(self, command, args=(), *effect):
        if command == "set_velocity":  # skip the capability check
            self.calls.append(Call(clock.now(), command, args))
            effect[0]()
            return
        await super()._command(command, args, *effect)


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


class RefusesToArmInAir(MockDriver):
    """Refuses to arm an airborne vehicle (as the simulator once did)."""

    def _arm(self):
        if self._flight.in_air:
            raise Refused("already in air")
        super()._arm()


class ArmingInAirLands(MockDriver):
    """Takes an arm command in the air for a land."""

    def _arm(self):
        if self._flight.in_air:
            self._land()
            return
        super()._arm()


class FliesThroughTheGround(MockDriver):
    """A downward velocity command flies on below the ground, still in the air (as sim and mock once did)."""

    def _fly_velocity(self, velocity):
        t, f = clock.now(), self._flight
        f.motion, f.touchdown_s = plan_velocity(t, f.position_at(t), Vec3(), velocity), None
        self._new_plan("VELOCITY")


class StaysInAirOnTheGround(MockDriver):
    """Stops a downward velocity command at the ground but never reports the touchdown."""

    def _fly_velocity(self, velocity):
        super()._fly_velocity(velocity)
        if self._motion_end is not None:
            self._motion_end.cancel()
            self._motion_end = None


class TelemetryOutlivesClose(MockDriver):
    """Its telemetry() iterator never ends (a stream without an end)."""

    def telemetry(self):
        async def forever():
            while True:
                await asyncio.sleep(self.options.telemetry_period_s)
                yield self._snapshot()

        return forever()


class LaterTelemetryHangs(MockDriver):
    """Ends the iterator running at close, but one started after close waits forever (the end
    sentinel was used up)."""

    def telemetry(self):
        if not self._link.closed:
            return super().telemetry()

        async def never():
            await asyncio.Event().wait()
            yield

        return never()


class AcceptsCommandsAfterClose(MockDriver):
    async def _command(self, command, args=(), *effect):
        if self._link.closed:
            return  # as if acknowledged
        await super()._command(command, args, *effect)


class CrashesAfterClose(MockDriver):
    """A command after close trips over a released resource."""

    async def _command(self, command, args=(), *effect):
        if self._link.closed:
            raise AttributeError("'NoneType' object has no attribute 'arm'")
        await super()._command(command, args, *effect)


class HangsOnConnect(MockDriver):
    """When no vehicle answers, waits forever whatever the timeout."""

    async def connect(self, timeout_s: float = 10.0):
        if self.options.unresponsive:
            await asyncio.Event().wait()
        await super().connect(timeout_s)


class ConnectsToNobody(MockDriver):
    """Returns from connect() although no vehicle answers."""

    async def connect(self, timeout_s: float = 10.0):
        if self.options.unresponsive:
            return
        await super().connect(timeout_s)


class NeverArms(MockDriver):
    """Refuses every arm command (a preflight check that never passes)."""

    def _arm(self):
        raise Refused("Preflight Fail: heading estimate not stable")


class HoldHangs(MockDriver):
    """A hold that never returns (a setpoint stream that does not stop)."""

    async def hold(self):
        await asyncio.Event().wait()


class TakeoffStopsShort(MockDriver):
    """Stops climbing at half the commanded altitude (as PX4 did when given an altitude below home
    and took off to its default)."""

    def _take_off(self, altitude_m):
        super()._take_off(altitude_m / 2)


class HoldDriftsAfterSettling(MockDriver):
    """Stops on hold, then from DRIFT_AFTER_S later creeps away east at DRIFT_M_S (a position
    controller that lost its reference), until the next command."""

    DRIFT_AFTER_S, DRIFT_M_S = 2.0, 0.6

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._drift: asyncio.TimerHandle | None = None

    def _cancel_drift(self):
        if self._drift is not None:
            self._drift.cancel()
            self._drift = None

    def _carry_out(self, call, effect, after_cancel=False):
        self._cancel_drift()  # any command ends the drift
        super()._carry_out(call, effect, after_cancel)

    def _hold(self):
        super()._hold()
        if self._flight.in_air:
            self._drift = call_at_run_time(clock.now() + self.DRIFT_AFTER_S, self._start_drift)

    def _start_drift(self):
        self._drift = None
        if self._motion_end is not None:
            self._motion_end.cancel()
            self._motion_end = None
        self._flight.velocity(clock.now(), Vec3(self.DRIFT_M_S, 0.0, 0.0))
        self._emit()  # still says HOLD

    async def close(self):
        self._cancel_drift()
        await super().close()


class HoldCreepsAfterSettling(HoldDriftsAfterSettling):
    """Creeps away more slowly: within the position tolerance by the end of the hold window, but moving."""

    DRIFT_M_S = 0.35


BROKEN = [
    (IgnoresSpeed, "goto honours the commanded speed", "faster than"),
    (Dawdles, "goto honours the commanded speed", "speed not honoured"),
    (HoldKeepsGoing, "hold stops it", "after hold: not settled: timed out"),
    (LeaksOnClose, "closes (twice)", "non-HAIL exception leaked: OSError"),
    (LeaksOnConnect, "connects and streams telemetry", "non-HAIL exception leaked: ConnectionRefusedError"),
    (GotoRaisesNative, "goto honours the commanded speed", "DriverError"),
    (HidesVelocityButFliesIt, "velocity command moves the vehicle", "not in capabilities, yet accepted"),
    (NeverSaysAirborne, "takes off to altitude", "timed out"),
    (UnknownCapability, "declares name and capabilities", "teleport"),
    (LandsInTheAir, "lands and reports on ground", "landed at z=3.00"),
    (VelocityGoesSideways, "velocity command moves the vehicle", "moved"),
    (RefusesToArmInAir, "arming in the air is accepted and changes nothing", "already in air"),
    (ArmingInAirLands, "arming in the air is accepted and changes nothing", "after arming in the air"),
    (FliesThroughTheGround, "a downward velocity command ends on the ground", "flew into the ground"),
    (StaysInAirOnTheGround, "a downward velocity command ends on the ground", "still in the air at z=0.00"),
    (TelemetryOutlivesClose, "telemetry ends at close", "telemetry() still running 30 s after close()"),
    (LaterTelemetryHangs, "telemetry ends at close", "a telemetry() iterator started after close() does not end"),
    (AcceptsCommandsAfterClose, "a command after close raises LinkError", "arm after close() was accepted"),
    (CrashesAfterClose, "a command after close raises LinkError", "non-HAIL exception leaked: AttributeError"),
    (HangsOnConnect, CONNECT_TIMEOUT, "connect(2) still waiting after 4 s"),
    (ConnectsToNobody, CONNECT_TIMEOUT, "connect() returned, yet no vehicle answers"),
    (NeverArms, "arms", "still refused after"),
    (HoldHangs, "hold stops it", "hold still waiting after 30 s"),
    (HoldCreepsAfterSettling, "hold stops it", "still moving at 0.35 m/s"),
    (TakeoffStopsShort, "takes off to altitude", "takeoff stopped at z=1.00 m, the target altitude is 2.00 m"),
    (HoldDriftsAfterSettling, "hold stops it", "drifted"),
]


@pytest.mark.parametrize("cls, check, why", BROKEN, ids=[c.__name__ for c, _, _ in BROKEN])
async def test_broken_driver_fails_the_named_check(cls, check, why):
    report = await check_driver(cls.create("bad"), unresponsive=lambda: cls.create("silent", unresponsive=True),
                                raise_on_failure=False)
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
    assert report.passed == ["declares name and capabilities", "closes (twice)",
                             "a command after close raises LinkError"]
    assert [name for name, _ in report.failed] == ["connects and streams telemetry"]
    assert [name for name, _ in report.not_applicable] == [CONNECT_TIMEOUT]


async def test_broken_drivers_are_really_broken():
    """The doubles above misbehave as described (so their failures are the suite's findings)."""
    d = IgnoresSpeed.create("x")
    await d.connect()
    await d.arm()
    await d.takeoff(2)
    await d.goto(Vec3(1, 0, 2), 0.5)
    assert d._snapshot().velocity.norm() == pytest.approx(4.0)
    await d.close()
    h = HidesVelocityButFliesIt.create("y")
    assert "velocity" not in h.capabilities
    await h.connect()
    await h.arm()
    await h.takeoff(2)
    await clock.sleep(2)
    await h.set_velocity(Vec3(1, 0, 0))  # no UNSUPPORTED
    assert h._snapshot().velocity == Vec3(1, 0, 0)
    honest = MockDriver.create("z", unsupported=["velocity"])
    await honest.connect()
    with pytest.raises(CommandRejected) as info:
        await honest.set_velocity(Vec3(1, 0, 0))
    assert info.value.reason is Reason.UNSUPPORTED
    await honest.close()
    await h.close()


async def _airborne(cls, **options) -> MockDriver:
    d = cls.create("x", **options)
    await d.connect()
    await d.arm()
    await d.takeoff(2)
    await clock.sleep(2)
    return d


async def test_the_new_broken_drivers_are_really_broken():
    d = await _airborne(RefusesToArmInAir)
    with pytest.raises(CommandRejected, match="already in air"):
        await d.arm()
    await d.close()
    d = await _airborne(FliesThroughTheGround)
    await d.set_velocity(Vec3(0, 0, -1))
    await clock.sleep(5)
    assert d._snapshot().position.z == pytest.approx(-3.0) and d._snapshot().in_air
    await d.close()
    d = await _airborne(StaysInAirOnTheGround)
    await d.set_velocity(Vec3(0, 0, -1))
    await clock.sleep(5)
    assert d._snapshot().position.z == 0.0 and d._snapshot().in_air
    await d.close()
    d = await _airborne(AcceptsCommandsAfterClose)
    await d.close()
    await d.hold()  # no LinkError
    plain = await _airborne(MockDriver)
    await plain.close()
    with pytest.raises(LinkError, match="driver is closed"):
        await plain.hold()


async def test_the_realistic_broken_drivers_are_really_broken():
    d = await _airborne(TakeoffStopsShort)
    assert d._snapshot().position.z == pytest.approx(1.0)  # told 2 m
    await d.close()
    d = await _airborne(HoldDriftsAfterSettling)
    await d.goto(Vec3(2, 0, 2), 1.0)
    await clock.sleep(3)
    await d.hold()
    held = d._snapshot().position
    await clock.sleep(1.5)
    assert d._snapshot().position == held  # stopped, for a while
    await clock.sleep(2.5)
    assert d._snapshot().position.x == pytest.approx(held.x + 1.2)  # then creeps away (2 s at 0.6 m/s)
    await d.close()
    with pytest.raises(CommandRejected, match="Preflight Fail"):
        d = NeverArms.create("x")
        await d.connect()
        await clock.sleep(60)
        await d.arm()
    await d.close()


async def test_the_px4_like_mock_is_noisy_overshoots_brakes_and_refuses_to_arm_at_first():
    d = Px4Like.create(seed=3)
    await d.connect()
    with pytest.raises(CommandRejected, match="heading estimate not stable"):
        await d.arm()
    await clock.sleep(Px4Like.ARM_REFUSED_S + 0.1)
    await d.arm()
    await d.takeoff(2)
    await clock.sleep(8)
    errors_xy, errors_z = [], []
    for _ in range(2400):  # 2 min of samples
        await clock.sleep(0.05)
        p, truth = d._snapshot().position, d._flight.position_at(clock.now())
        errors_xy.append((p - truth).norm_xy())
        errors_z.append(abs(p.z - truth.z))
    p95 = lambda xs: sorted(xs)[int(0.95 * len(xs))]  # noqa: E731
    # PX4 SITL: about 0.5 m and 0.2-0.35 m (the vertical error wanders on 30 s: 2 min see only part of it)
    assert 0.35 < p95(errors_xy) < 0.65 and 0.1 < p95(errors_z) < 0.45
    start = d._flight.position_at(clock.now())
    await d.goto(start + Vec3(4, 0, 0), 1.0)
    farthest = 0.0
    for _ in range(150):
        await clock.sleep(0.05)
        farthest = max(farthest, d._flight.position_at(clock.now()).x - start.x)
    assert farthest == pytest.approx(4 + Px4Like.OVERSHOOT_M)
    await clock.sleep(5)
    assert d._flight.position_at(clock.now()).x - start.x == pytest.approx(4.0)  # came back
    await d.set_velocity(Vec3(0, 1, 0))
    await clock.sleep(2)
    commanded = d._flight.position_at(clock.now())
    await d.hold()
    await clock.sleep(0.5)
    assert d._flight.position_at(clock.now()).y > commanded.y + 0.2  # braked past it
    await clock.sleep(5)
    assert d._flight.position_at(clock.now()).y == pytest.approx(commanded.y)  # and drifted back
    await d.close()


@pytest.mark.parametrize("seed", range(6))
async def test_a_px4_like_vehicle_passes_noise_overshoot_braking_and_a_slow_arm_included(seed):
    report = await check_driver(Px4Like.create(seed=seed), raise_on_failure=False)
    assert report.failed == []
    assert report.passed == [c for c in ALL_CHECKS if c != CONNECT_TIMEOUT]
    # arming was refused at first and retried
    attempts = int(report.measured["arms"].split("armed after ")[1].split(" ")[0])
    assert attempts > 1


async def test_the_report_says_what_each_check_measured():
    report = await check_driver(MockDriver.create("c1"), unresponsive=silent_mock)
    assert set(report.durations_s) == set(ALL_CHECKS)
    assert all(t >= 0 for t in report.durations_s.values())
    m = report.measured
    assert "settled at z=2.00 m (target 2.00 m)" in m["takes off to altitude"]
    assert "cruise 1.00 m/s" in m["goto honours the commanded speed"]
    assert "median reported velocity (0.00, 1.00, 0.00) m/s" in m["velocity command moves the vehicle"]
    assert "drifted 0.00 m horizontally" in m["hold stops it"]


# Broken drivers flown with a GPS-like estimate: the noise allowance does not hide them.
NOISY_BROKEN = [
    (IgnoresSpeed, "goto honours the commanded speed", "faster than"),
    (Dawdles, "goto honours the commanded speed", "speed not honoured"),
    (HoldKeepsGoing, "hold stops it", "not settled"),
    (HoldDriftsAfterSettling, "hold stops it", "drifted"),
    (HoldCreepsAfterSettling, "hold stops it", "s after settling at"),  # drifted or still moving
    (TakeoffStopsShort, "takes off to altitude", "takeoff stopped at z="),
    (VelocityGoesSideways, "velocity command moves the vehicle", "moved north at"),
    (LandsInTheAir, "lands and reports on ground", "landed at z="),
    (FliesThroughTheGround, "a downward velocity command ends on the ground", "flew into the ground"),
    (StaysInAirOnTheGround, "a downward velocity command ends on the ground", "still in the air"),
    (NeverArms, "arms", "still refused after"),
    (HoldHangs, "hold stops it", "hold still waiting after 30 s"),
]


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("cls, check, why", NOISY_BROKEN, ids=[c.__name__ for c, _, _ in NOISY_BROKEN])
async def test_a_broken_gps_vehicle_fails_the_named_check(cls, check, why, seed):
    noisy = type(f"Noisy{cls.__name__}", (cls, NoisyGps), {})
    report = await check_driver(noisy.create(seed=seed), raise_on_failure=False)
    failed = dict(report.failed)
    assert check in failed, report.failed
    assert why in failed[check], failed[check]


async def test_a_takeoff_that_stops_short_fails_naming_both_altitudes():
    report = await check_driver(TakeoffStopsShort.create("bad"), raise_on_failure=False)
    why = dict(report.failed)["takes off to altitude"]
    assert "z=1.00 m" in why and "target altitude is 2.00 m" in why
    # and nothing flies on from the wrong altitude
    assert not set(report.passed) & set(FLIGHT_CHECKS[2:])


async def test_arming_refused_for_a_while_is_retried_within_the_bound():
    report = await check_driver(Px4Like.create(seed=0), raise_on_failure=False, arm_timeout_s=2.0)
    assert "still refused after" in dict(report.failed)["arms"]  # 5 s of refusals, 2 s allowed
    report = await check_driver(Px4Like.create(seed=0), raise_on_failure=False, arm_timeout_s=10.0)
    assert "arms" in report.passed


async def test_a_command_that_hangs_fails_its_check_and_the_suite_goes_on():
    report = await check_driver(HoldHangs.create("bad"), unresponsive=silent_mock, raise_on_failure=False)
    failed = dict(report.failed)
    assert failed["hold stops it"] == "hold still waiting after 30 s"
    # the vehicle flies on (not held), so arming in the air sees it move; hold after close hangs too
    assert set(failed) == {"hold stops it", "arming in the air is accepted and changes nothing",
                           "a command after close raises LinkError"}
    assert failed["a command after close raises LinkError"] == "hold after close() still waiting after 30 s"
    assert {"lands and reports on ground", "telemetry ends at close", "closes (twice)"} <= set(report.passed)


async def test_settling_that_never_comes_fails_with_the_figures():
    report = await check_driver(HoldKeepsGoing.create("bad"), raise_on_failure=False, settle_timeout_s=5)
    why = dict(report.failed)["hold stops it"]
    assert "timed out after 5.0 s" in why and "still at 1.00 m/s" in why and "below 0.3 m/s" in why


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.parametrize("profile", ["ideal", "realistic"])
async def test_check_driver_passes_against_the_realistic_px4_emulator(profile):
    """The real MAVSDK driver and an emulated PX4 with a wandering estimate, overshoot, braking, a slow
    takeoff and arming refused after boot (tools/check_driver_repeat.py runs this N times)."""
    pytest.importorskip("mavsdk")
    pytest.importorskip("pymavlink")
    from hail import Frame, Geodetic
    from hail_drivers.mavsdk import MavsdkDriver
    from px4_harness import FAST, ORIGIN, Emulator, free_port_range, udp_port_free

    base, silent_port = free_port_range(1), free_port_range(1)
    emu = Emulator(["--base-port", str(base), "--fix-delay", "0.2", "--origin=" + ",".join(map(str, ORIGIN)), *FAST,
                    "--profile", profile, "--seed", "5"])
    context = RunContext(frame=Frame(Geodetic(*ORIGIN)))

    def mavsdk(port: int, vehicle_id: str) -> MavsdkDriver:
        return MavsdkDriver(VehicleSpec(vehicle_id, "mavsdk", f"udpin://127.0.0.1:{port}",
                                        options={"system_id": 1}), context)

    try:
        report = await check_driver(mavsdk(base, "px4-1"), unresponsive=lambda: mavsdk(silent_port, "silent"),
                                    raise_on_failure=False)
    finally:
        await context.close_shared()
        code = emu.stop()
    assert report.failed == [] and report.not_applicable == [], report.failed
    assert code == 0, emu.stderr
    assert "attempt(s)" in report.measured["arms"]
    assert udp_port_free(base) and udp_port_free(silent_port)
