"""``check_driver``: the one conformance suite every driver passes (like Gymnasium's ``check_env``).

It flies one short mission through the agent's operator path and checks the
driver contract along the way: telemetry arrives and is sane, arm/takeoff/goto
at the commanded speed/velocity/hold/land behave, unsupported commands are
refused as ``UNSUPPORTED``, only ``HailError`` escapes, and close is idempotent.
It pins what every backend of the virtual-vehicle model agrees on, and real
vehicles do too: arming an airborne vehicle is accepted and changes nothing; a
downward velocity command ends on the ground, not below it, with the vehicle
reporting not in air; ``telemetry()`` ends at close; a command after close raises
``LinkError``; and, given a driver whose vehicle never answers, connect gives up
with ``LinkError`` within its timeout. Works on virtual time (sim, mock) and in
real time (emulators, hardware).

Real vehicles are judged as they fly, not as an ideal model would: each motion check
waits for the vehicle to settle first, positions are medians of windows of samples
(``telemetry_window``), speeds are median reported velocities, and the tolerances'
defaults allow for a GPS estimate, overshoot, braking and arming refused after boot.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass, field
from statistics import median
from typing import Callable

from .. import clock
from ..driver import CAPABILITIES, Driver
from ..errors import CommandRejected, HailError, LinkError, Reason, WaitTimeout
from ..types import Telemetry, Vec3
from ..vehicle import Vehicle
from .telemetry_window import NotSettled, Window, describe, settle, watch


@dataclass
class ConformanceReport:
    driver: str
    passed: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)
    #: checks that could not run on this driver, with why (a capability it lacks, no unresponsive driver)
    not_applicable: list[tuple[str, str]] = field(default_factory=list)
    #: check name -> what it measured (speeds, drifts, altitudes, settling times), passed or failed
    measured: dict[str, str] = field(default_factory=dict)
    #: check name -> how long it ran (loop time)
    durations_s: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.failed

    def raise_for_failures(self) -> None:
        if self.failed:
            lines = "\n".join(f"  - {name}: {why}" for name, why in self.failed)
            raise AssertionError(f"driver '{self.driver}' failed {len(self.failed)} conformance check(s):\n{lines}")


class _Failed(Exception):
    pass


class _NotApplicable(Exception):
    pass


CONNECT_TIMEOUT = "connect gives up within its timeout"
POLL_S = 0.1
DISARM_WAIT_S = 5.0  # after a landing, how long to wait for an autopilot's own disarm before arming again
ARM_RETRY_S = 1.0  # between attempts while the vehicle refuses to arm for now (PX4: estimator not ready)
TEMPORARY_REFUSALS = (Reason.VEHICLE_REJECTED, Reason.NOT_READY)
VELOCITY_RAMP_S = 1.0  # a velocity command is judged after this (acceleration)
VELOCITY_WINDOW_S = 2.0
VELOCITY_END_S = 0.5  # where it got to: the median position of the window's last half second
# The goto's cruise speed is fitted over the samples in this stretch of the leg (away from the ramps).
CRUISE_FROM, CRUISE_TO = 0.2, 0.8
ARRIVAL_SAMPLES = 3  # arrival: the median of this many latest samples is within the tolerance
GROUND_SAMPLES = 5  # below the ground: the median of this many latest samples is
# Two noisy estimates (where it settled and where it is now; the ground at the start and now) differ
# by about this times the spread of one: a vertical comparison of two allows this times the tolerance.
TWO_ESTIMATES = math.sqrt(2)


def _expect(cond: bool, why: str) -> None:
    if not cond:
        raise _Failed(why)


def _within(p: Vec3, goal: Vec3, horizontal_m: float, vertical_m: float) -> bool:
    return (p - goal).norm_xy() <= horizontal_m and abs(p.z - goal.z) <= vertical_m


async def check_driver(
    driver: Driver,
    *,
    unresponsive: Callable[[], Driver] | None = None,
    altitude_m: float = 2.0,
    leg_m: float = 4.0,
    speed_m_s: float = 1.0,
    tolerance_m: float = 1.0,
    altitude_tolerance_m: float = 0.5,
    speed_tolerance: float = 0.3,
    settle_speed_m_s: float = 0.3,
    settle_window_s: float = 1.5,
    settle_timeout_s: float = 15.0,
    takeoff_stay_s: float = 2.0,
    hold_window_s: float = 4.0,
    arm_timeout_s: float = 30.0,
    step_timeout_s: float = 30.0,
    speed_slack_s: float = 3.0,
    max_telemetry_age_s: float = 1.0,
    connect_timeout_s: float = 2.0,
    connect_grace_s: float = 2.0,
    raise_on_failure: bool = True,
) -> ConformanceReport:
    """Run the suite on an unconnected ``driver``; returns the report (raises on failure by default).

    ``unresponsive`` makes an unconnected driver of the same kind whose vehicle never answers
    (an address nothing listens on; ``MockDriver`` with ``unresponsive=True``): its
    ``connect(connect_timeout_s)`` must raise ``LinkError`` within ``connect_grace_s`` more.
    Without it that check is reported in ``not_applicable``.

    The defaults suit both ideal vehicles (simulator, mock, ideal emulator) and GPS vehicles
    (PX4 SITL: position noise, overshoot, braking, slow takeoff, arming refused after boot):

    - ``tolerance_m`` horizontally and ``altitude_tolerance_m`` vertically: how far a median
      position may be from where it should be (arrival, takeoff altitude, hold drift, landing);
    - settled: ``SETTLED_QUANTILE`` of the speeds over ``settle_window_s`` below ``settle_speed_m_s``;
      every motion check waits for it first (at most ``settle_timeout_s``; never settling fails);
    - takeoff reaches ``altitude_m`` above where the vehicle stood at connect (the median of its
      first samples) and stays there for ``takeoff_stay_s``;
    - hold: after settling (braking and drifting back allowed), the median position over the
      last ``settle_window_s`` of ``hold_window_s`` stays within the tolerances of where it settled,
      and the median reported speed over ``hold_window_s`` below ``settle_speed_m_s``;
    - the goto's cruise speed (fitted over the middle of the leg) is within ``speed_tolerance``
      (a fraction) of ``speed_m_s``, and the leg takes at most ``leg_m / speed_m_s`` times 1.25 plus
      ``speed_slack_s`` (acceleration, settling); arriving much faster always fails;
    - arming refused for now (``VEHICLE_REJECTED``, ``NOT_READY``) is retried for ``arm_timeout_s``.

    ``report.measured`` says what each check measured.
    """
    report = ConformanceReport(driver.name or type(driver).__name__)
    flight_z_m = altitude_m  # altitude_m above where it stands, once it is known (connect)
    vertical_change_m = altitude_tolerance_m * TWO_ESTIMATES
    vehicle = Vehicle(driver, max_telemetry_age_s=max_telemetry_age_s)
    start = Vec3()

    def measured(name: str, text: str) -> None:
        report.measured[name] = text

    async def bounded(what: str, awaitable):
        """A driver call that hangs fails the check instead of holding up the suite."""
        try:
            return await clock.wait_for(awaitable, step_timeout_s)
        except WaitTimeout:
            raise _Failed(f"{what} still waiting after {step_timeout_s:g} s") from None

    async def step(name: str, fn) -> bool:
        t0_s = clock.now()
        try:
            await fn(name)
        except _NotApplicable as exc:
            report.not_applicable.append((name, str(exc)))
            return False
        except _Failed as exc:
            report.failed.append((name, str(exc)))
            return False
        except HailError as exc:
            report.failed.append((name, f"{type(exc).__name__}: {exc}"))
            return False
        except TimeoutError:
            report.failed.append((name, f"timed out after {step_timeout_s:g} s"))
            return False
        except Exception as exc:  # anything else leaked past the driver boundary
            report.failed.append((name, f"non-HAIL exception leaked: {type(exc).__name__}: {exc}"))
            return False
        finally:
            report.durations_s[name] = clock.now() - t0_s
        report.passed.append(name)
        return True

    async def settled(what: str, until=None, timeout_s: float = settle_timeout_s) -> tuple[Window, float]:
        try:
            return await settle(vehicle, settle_speed_m_s, settle_window_s, timeout_s, until)
        except NotSettled as exc:
            raise _Failed(f"{what}: {exc}") from None

    async def declared(name):
        _expect(isinstance(driver.name, str) and driver.name != "", "driver.name must be a non-empty string")
        unknown = set(driver.capabilities) - set(CAPABILITIES)
        _expect(not unknown, f"unknown capabilities {sorted(unknown)}")

    async def connects(name):
        nonlocal start, flight_z_m
        await vehicle.connect(step_timeout_s)
        s = await vehicle.wait_until(lambda s: s.connected and s.position.is_finite(), step_timeout_s)
        _expect(isinstance(vehicle._tel, Telemetry), "telemetry items must be hail.types.Telemetry")
        _expect(abs(s.age_s) <= max_telemetry_age_s, f"first sample is {s.age_s:.2f} s old")
        w = await watch(vehicle, settle_window_s)  # where it stands: a median, not one noisy sample
        start = w.median_position() if len(w) else s.position
        flight_z_m = start.z + altitude_m  # PX4's home is often not at the run's origin altitude
        measured(name, f"starts at {describe(start)} (median of {len(w)} samples)")

    async def arm() -> str:
        """Arm, retrying while the vehicle refuses for now; the figures."""
        t0_s = clock.now()
        attempts = 0
        while True:
            attempts += 1
            try:
                await bounded("arm", vehicle.arm())
                break
            except CommandRejected as exc:
                # PX4 refuses for a while after boot ("Preflight Fail: heading estimate not stable")
                if exc.reason not in TEMPORARY_REFUSALS:
                    raise
                if clock.now() - t0_s >= arm_timeout_s:
                    raise _Failed(f"still refused after {attempts} attempts over {clock.now() - t0_s:.1f} s: "
                                  f"{exc}") from None
                await clock.sleep(ARM_RETRY_S)
        await vehicle.wait_until(lambda s: s.armed, step_timeout_s)
        return f"armed after {attempts} attempt(s), {clock.now() - t0_s:.1f} s"

    async def arms(name):
        measured(name, await arm())

    async def climb() -> str:
        """Take off and settle at ``altitude_m`` above the start; the figures."""
        t0_s = clock.now()
        await bounded("takeoff", vehicle.takeoff(flight_z_m))
        await vehicle.wait_until(lambda s: s.in_air, step_timeout_s)
        at_altitude = (lambda w: abs(w.median_position().z - flight_z_m) <= altitude_tolerance_m)
        try:
            w, _ = await settle(vehicle, settle_speed_m_s, settle_window_s,
                                max(0.0, step_timeout_s - (clock.now() - t0_s)), at_altitude)
        except NotSettled as exc:
            z = exc.window.median_position().z
            q_m_s = exc.window.speed_quantile_m_s()
            if q_m_s <= settle_speed_m_s:
                raise _Failed(f"takeoff stopped at z={z:.2f} m, the target altitude is {flight_z_m:.2f} m "
                              f"(tolerance {altitude_tolerance_m:g} m; still there {exc.waited_s:.1f} s after "
                              "the takeoff)") from None
            raise _Failed(f"still moving at {q_m_s:.2f} m/s at z={z:.2f} m {exc.waited_s:.1f} s after the takeoff, "
                          f"the target altitude is {flight_z_m:.2f} m") from None
        return f"settled at z={w.median_position().z:.2f} m (target {flight_z_m:.2f} m) {clock.now() - t0_s:.1f} s " \
               "after the takeoff command"

    async def takes_off(name):
        figures = await climb()
        w = await watch(vehicle, takeoff_stay_s)
        whole_z, tail_z = w.median_position().z, w.tail(settle_window_s).median_position().z
        figures += f"; stayed at median z={whole_z:.2f} m, last {settle_window_s:g} s z={tail_z:.2f} m"
        measured(name, figures)
        for z in (whole_z, tail_z):
            _expect(abs(z - flight_z_m) <= altitude_tolerance_m,
                    f"did not stay at the target altitude {flight_z_m:.2f} m: at z={z:.2f} m within "
                    f"{takeoff_stay_s:g} s of reaching it")
        s = vehicle.state
        _expect(s.ready, f"airborne at altitude but not ready: {s.not_ready_reason}")

    async def goto_at_speed(name):
        before, _ = await settled("before the goto")
        here = before.median_position()
        target = Vec3(here.x + leg_m, here.y, flight_z_m)
        unit = Vec3(1.0, 0.0, 0.0)
        t0_s = clock.now()
        await bounded("goto", vehicle.goto(target, speed_m_s))
        w = Window()
        while True:
            w.add(vehicle.state)
            if len(w) and _within(w.last(ARRIVAL_SAMPLES).median_position(), target, tolerance_m,
                                  altitude_tolerance_m):
                break
            if clock.now() - t0_s > step_timeout_s:
                p = w.last(ARRIVAL_SAMPLES).median_position()
                raise _Failed(f"did not arrive within {step_timeout_s:g} s (timed out): at {describe(p)}, "
                              f"{(p - target).norm_xy():.2f} m from the target")
            await clock.sleep(POLL_S / 2)
        took_s = clock.now() - t0_s
        ideal_s = ((here - target).norm_xy() - tolerance_m) / speed_m_s
        cruise = Window([s for s in w.samples
                         if CRUISE_FROM * leg_m <= (s.position - here).x <= CRUISE_TO * leg_m])
        figures = f"arrived in {took_s:.2f} s (ideal {ideal_s:.2f} s)"
        cruise_m_s = math.nan
        if len(cruise) >= 3:
            cruise_m_s = cruise.median_speed_m_s(horizontal=True)
            figures += (f", cruise {cruise_m_s:.2f} m/s (median reported over {len(cruise)} samples mid-leg; "
                        f"from the positions {cruise.fitted_speed_along(unit):.2f} m/s)")
        else:
            figures += f", too few samples ({len(cruise)}) mid-leg for a cruise speed"
        measured(name, figures)
        _expect(took_s >= 0.75 * ideal_s, f"arrived in {took_s:.2f} s, faster than {speed_m_s} m/s allows")
        _expect(took_s <= ideal_s * 1.25 + speed_slack_s,
                f"took {took_s:.2f} s for {leg_m} m at {speed_m_s} m/s (speed not honoured)")
        if not math.isnan(cruise_m_s):
            _expect(cruise_m_s <= (1 + speed_tolerance) * speed_m_s,
                    f"cruised at {cruise_m_s:.2f} m/s, faster than the commanded {speed_m_s} m/s ({figures})")
            _expect(cruise_m_s >= (1 - speed_tolerance) * speed_m_s,
                    f"cruised at {cruise_m_s:.2f} m/s, commanded {speed_m_s} m/s (speed not honoured; {figures})")
        after, settle_s = await settled("after the goto")  # a real autopilot overshoots and comes back
        end = after.median_position()
        figures += f", settled {(end - target).norm_xy():.2f} m from the target {settle_s:.1f} s after arriving"
        measured(name, figures)
        _expect(_within(end, target, tolerance_m, altitude_tolerance_m),
                f"settled at {describe(end)}, {(end - target).norm_xy():.2f} m horizontally and "
                f"{abs(end.z - target.z):.2f} m vertically from the target {describe(target)}")

    async def velocity_moves(name):
        if "velocity" not in driver.capabilities:
            try:
                await bounded("set_velocity", driver.set_velocity(Vec3(0.5, 0, 0)))
            except CommandRejected as exc:
                _expect(exc.reason is Reason.UNSUPPORTED, f"expected UNSUPPORTED, got {exc.reason.value}")
                return
            raise _Failed("set_velocity not in capabilities, yet accepted")
        before, _ = await settled("before the velocity command")
        p0 = before.median_position()
        v = Vec3(0.0, speed_m_s, 0.0)
        t0_s = clock.now()
        await bounded("set_velocity", vehicle.set_velocity(v))
        await clock.sleep(VELOCITY_RAMP_S)
        w = await watch(vehicle, VELOCITY_WINDOW_S)
        _expect(len(w) >= 2, f"too few samples ({len(w)}) in {VELOCITY_WINDOW_S:g} s")
        vm = w.median_velocity()
        moved, took_s = w.tail(VELOCITY_END_S).median_position() - p0, clock.now() - t0_s - VELOCITY_END_S / 2
        figures = (f"median reported velocity ({vm.x:.2f}, {vm.y:.2f}, {vm.z:.2f}) m/s over {w.span_s:.1f} s "
                   f"({len(w)} samples) after a {VELOCITY_RAMP_S:g} s ramp; moved ({moved.x:.2f}, {moved.y:.2f}, "
                   f"{moved.z:.2f}) m in {took_s:.1f} s")
        measured(name, figures)
        _expect(0.5 * speed_m_s <= vm.y <= 1.5 * speed_m_s,
                f"moved north at {vm.y:.2f} m/s, commanded {speed_m_s} m/s north ({figures})")
        _expect(abs(vm.x) <= 0.5 * abs(vm.y) and abs(vm.z) <= 0.5 * abs(vm.y),
                f"moved {vm.x:.2f} m/s east and {vm.z:.2f} m/s up, commanded {speed_m_s} m/s north ({figures})")
        # and the positions agree (a velocity that is only reported is not flown)
        _expect(moved.y >= 0.4 * speed_m_s * took_s,
                f"moved {moved.y:.2f} m north in {took_s:.1f} s at {speed_m_s} m/s north ({figures})")
        _expect(abs(moved.x) <= 0.5 * abs(moved.y) + tolerance_m, f"drifted {moved.x:.2f} m east ({figures})")

    async def holds(name):
        await bounded("hold", vehicle.hold())
        first, settle_s = await settled("after hold")  # braking and drifting back are allowed
        here = first.median_position()
        w = await watch(vehicle, hold_window_s)
        end = w.tail(settle_window_s).median_position()
        drift_m, drift_z_m = (end - here).norm_xy(), abs(end.z - here.z)
        creep_m_s = w.median_speed_m_s()
        measured(name, f"settled {settle_s:.1f} s after the hold at {describe(here)}; then drifted {drift_m:.2f} m "
                       f"horizontally and {drift_z_m:.2f} m vertically in {hold_window_s:g} s at a median "
                       f"{creep_m_s:.2f} m/s "
                       f"(medians of {len(first)} and {len(w.tail(settle_window_s))} samples)")
        _expect(drift_m <= tolerance_m and drift_z_m <= vertical_change_m,
                f"drifted {drift_m:.2f} m horizontally and {drift_z_m:.2f} m vertically while holding, in "
                f"{hold_window_s:g} s after settling at {describe(here)} (tolerances {tolerance_m:g} m and "
                f"{vertical_change_m:.2f} m)")
        # and it stays settled: a slow creep within the tolerance still shows in the reported speed
        _expect(creep_m_s <= settle_speed_m_s,
                f"still moving at {creep_m_s:.2f} m/s (median reported speed over {hold_window_s:g} s after settling "
                f"at {describe(here)}; settled is below {settle_speed_m_s:g} m/s)")

    async def arm_in_air_changes_nothing(name):
        before_mode = vehicle.state.mode
        before = (await watch(vehicle, settle_window_s)).median_position()
        await bounded("arm", vehicle.arm())  # a refusal fails the check (CommandRejected)
        await clock.sleep(1.0)
        after = (await watch(vehicle, settle_window_s)).median_position()
        s = vehicle.state
        _expect(s.armed and s.in_air, f"armed={s.armed}, in_air={s.in_air} after arming in the air")
        moved_m = (after - before).norm_xy()
        measured(name, f"moved {moved_m:.2f} m horizontally and {abs(after.z - before.z):.2f} m vertically")
        _expect(moved_m <= tolerance_m and abs(after.z - before.z) <= vertical_change_m,
                f"moved {moved_m:.2f} m horizontally and {abs(after.z - before.z):.2f} m vertically after "
                "arming in the air")
        _expect(s.mode == before_mode, f"mode changed from {before_mode!r} to {s.mode!r}")

    async def lands(name):
        t0_s = clock.now()
        await bounded("land", vehicle.land())
        await vehicle.wait_until(lambda s: not s.in_air, step_timeout_s * 2)
        took_s = clock.now() - t0_s
        # settled first: an estimate may lag the touchdown the vehicle reports
        w, settle_s = await settled("after touching down")
        z = w.median_position().z
        measured(name, f"on the ground {took_s:.1f} s after the land command, settled {settle_s:.1f} s later at "
                       f"median z={z:.2f} m (started at z={start.z:.2f} m)")
        _expect(abs(z - start.z) <= vertical_change_m, f"landed at z={z:.2f} m, it started at z={start.z:.2f} m")

    async def ground_contact(name):
        if "velocity" not in driver.capabilities:
            raise _NotApplicable("the driver has no velocity command")
        if vehicle.state.armed:  # an autopilot disarms a while after touchdown (PX4: COM_DISARM_LAND)
            try:
                await vehicle.wait_until(lambda s: not s.armed, DISARM_WAIT_S)
            except TimeoutError:
                pass  # it stays armed: arming again is a no-op
        armed = await arm()
        climbed = await climb()
        ground_z = start.z
        below = ground_z - vertical_change_m
        await bounded("set_velocity", vehicle.set_velocity(Vec3(0.0, 0.0, -speed_m_s / 2)))
        # Polled, not awaited on the stream: an event-driven simulator sends no sample on its way down.
        deadline_s = clock.now() + 2 * altitude_m / speed_m_s + step_timeout_s
        recent = Window()
        while True:
            s = vehicle.state
            recent.add(s)
            recent = recent.last(GROUND_SAMPLES)
            z = recent.median_position().z if len(recent) else s.position.z
            _expect(z >= below, f"flew into the ground: z={z:.2f} m, in_air={s.in_air}")
            if not s.in_air:
                break
            if clock.now() > deadline_s:
                raise _Failed(f"still in the air at z={z:.2f} m, {step_timeout_s:g} s after it "
                              "should have reached the ground")
            await clock.sleep(POLL_S)
        # and stays there, once settled (an estimate may lag the touchdown the vehicle reports)
        w, settle_s = await settled("on the ground")
        s = vehicle.state
        z, vz = w.median_position().z, median(abs(x.velocity.z) for x in w.samples)
        measured(name, f"{armed}; {climbed}; on the ground, settled {settle_s:.1f} s after touching it, at median "
                       f"z={z:.2f} m (ground z={ground_z:.2f} m), median vertical speed {vz:.2f} m/s")
        _expect(not s.in_air, "in the air again after touching the ground")
        _expect(abs(z - ground_z) <= vertical_change_m,
                f"on the ground at z={z:.2f} m, the ground is at z={ground_z:.2f} m")
        _expect(vz < settle_speed_m_s, f"still moving at {vz:.2f} m/s vertically on the ground")

    async def telemetry_ends_at_close(name):
        # One more reader on the driver's stream (it may take a sample or two from the agent's):
        # it must end when the driver closes, and an iterator started after close must end too.
        reader = asyncio.get_running_loop().create_task(_drain(driver.telemetry()), name="hail-conformance-reader")
        try:
            await asyncio.sleep(0)  # the reader is waiting on the stream
            await bounded("close()", vehicle.close())  # closes the driver
            done, _ = await asyncio.wait({reader}, timeout=step_timeout_s)
            _expect(bool(done), f"telemetry() still running {step_timeout_s:g} s after close()")
            reader.result()  # its error, if it failed instead of ending
            try:
                await clock.wait_for(_drain(driver.telemetry()), step_timeout_s)
            except TimeoutError:
                raise _Failed("a telemetry() iterator started after close() does not end") from None
        finally:
            reader.cancel()
            await asyncio.gather(reader, return_exceptions=True)

    async def closes(name):
        await bounded("close()", vehicle.close())
        await bounded("a second close()", driver.close())  # idempotent

    async def command_after_close(name):
        here = start
        calls = {
            "arm": ("arm", driver.arm), "takeoff": ("takeoff", lambda: driver.takeoff(flight_z_m)),
            "goto": ("goto", lambda: driver.goto(Vec3(here.x + leg_m, here.y, flight_z_m), speed_m_s)),
            "velocity": ("set_velocity", lambda: driver.set_velocity(Vec3(0.0, speed_m_s, 0.0))),
            "hold": ("hold", driver.hold), "land": ("land", driver.land),
        }
        for capability, (command, call) in calls.items():
            if capability not in driver.capabilities:
                continue
            try:
                await clock.wait_for(call(), step_timeout_s)
            except LinkError:
                continue
            except TimeoutError:
                raise _Failed(f"{command} after close() still waiting after {step_timeout_s:g} s") from None
            except HailError as exc:
                raise _Failed(f"{command} after close() raised {type(exc).__name__} ({exc}), not LinkError") \
                    from None
            raise _Failed(f"{command} after close() was accepted")

    async def connect_times_out(name):
        if unresponsive is None:
            raise _NotApplicable("no unresponsive driver given (check_driver(..., unresponsive=factory))")
        silent = unresponsive()
        t0 = clock.now()
        try:
            try:
                await clock.wait_for(silent.connect(connect_timeout_s), connect_timeout_s + connect_grace_s)
            except LinkError:
                took_s = clock.now() - t0
                _expect(took_s <= connect_timeout_s + connect_grace_s,
                        f"gave up after {took_s:.2f} s, for a {connect_timeout_s:g} s timeout")
                return
            except TimeoutError:
                raise _Failed(f"connect({connect_timeout_s:g}) still waiting after "
                              f"{connect_timeout_s + connect_grace_s:g} s") from None
            raise _Failed("connect() returned, yet no vehicle answers")
        finally:
            await silent.close()

    await step("declares name and capabilities", declared)
    if await step("connects and streams telemetry", connects):
        flying = await step("arms", arms) and await step("takes off to altitude", takes_off)
        if flying:
            await step("goto honours the commanded speed", goto_at_speed)
            await step("velocity command moves the vehicle", velocity_moves)
            await step("hold stops it", holds)
            await step("arming in the air is accepted and changes nothing", arm_in_air_changes_nothing)
            if await step("lands and reports on ground", lands):
                await step("a downward velocity command ends on the ground", ground_contact)
        await step("telemetry ends at close", telemetry_ends_at_close)
    await step("closes (twice)", closes)
    await step("a command after close raises LinkError", command_after_close)
    await step(CONNECT_TIMEOUT, connect_times_out)
    if raise_on_failure:
        report.raise_for_failures()
    return report


async def _drain(stream) -> None:
    async for _ in stream:
        pass
