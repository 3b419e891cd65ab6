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
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field
from typing import Callable

from .. import clock
from ..driver import CAPABILITIES, Driver
from ..errors import CommandRejected, HailError, LinkError, Reason
from ..types import Telemetry, Vec3
from ..vehicle import Vehicle


@dataclass
class ConformanceReport:
    driver: str
    passed: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)
    #: checks that could not run on this driver, with why (a capability it lacks, no unresponsive driver)
    not_applicable: list[tuple[str, str]] = field(default_factory=list)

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


def _expect(cond: bool, why: str) -> None:
    if not cond:
        raise _Failed(why)


async def check_driver(
    driver: Driver,
    *,
    unresponsive: Callable[[], Driver] | None = None,
    altitude_m: float = 2.0,
    leg_m: float = 4.0,
    speed_m_s: float = 1.0,
    tolerance_m: float = 0.35,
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

    ``speed_slack_s`` is the extra time a real vehicle may take over ``leg_m / speed_m_s``
    (acceleration, settling); arriving much faster than the commanded speed always fails.
    """
    report = ConformanceReport(driver.name or type(driver).__name__)
    vehicle = Vehicle(driver, max_telemetry_age_s=max_telemetry_age_s)
    start = Vec3()

    async def step(name: str, fn) -> bool:
        try:
            await fn()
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
        report.passed.append(name)
        return True

    async def declared():
        _expect(isinstance(driver.name, str) and driver.name != "", "driver.name must be a non-empty string")
        unknown = set(driver.capabilities) - set(CAPABILITIES)
        _expect(not unknown, f"unknown capabilities {sorted(unknown)}")

    async def connects():
        nonlocal start
        await vehicle.connect(step_timeout_s)
        s = await vehicle.wait_until(lambda s: s.connected and s.position.is_finite(), step_timeout_s)
        _expect(isinstance(vehicle._tel, Telemetry), "telemetry items must be hail.types.Telemetry")
        _expect(abs(s.age_s) <= max_telemetry_age_s, f"first sample is {s.age_s:.2f} s old")
        start = s.position

    async def arms():
        await vehicle.arm()
        await vehicle.wait_until(lambda s: s.armed, step_timeout_s)

    async def climb():
        await vehicle.takeoff(altitude_m)
        return await vehicle.wait_until(lambda s: s.in_air and abs(s.position.z - altitude_m) <= tolerance_m,
                                        step_timeout_s)

    async def takes_off():
        s = await climb()
        _expect(s.ready, f"airborne at altitude but not ready: {s.not_ready_reason}")

    async def goto_at_speed():
        here = vehicle.state.position
        target = Vec3(here.x + leg_m, here.y, altitude_m)
        t0 = clock.now()
        await vehicle.goto(target, speed_m_s)
        await vehicle.arrived(target, tolerance_m, step_timeout_s)
        took_s = clock.now() - t0
        ideal_s = (here.dist(target) - tolerance_m) / speed_m_s
        _expect(took_s >= 0.9 * ideal_s, f"arrived in {took_s:.2f} s, faster than {speed_m_s} m/s allows")
        _expect(took_s <= ideal_s * 1.25 + speed_slack_s,
                f"took {took_s:.2f} s for {leg_m} m at {speed_m_s} m/s (speed not honoured)")

    async def velocity_moves():
        if "velocity" not in driver.capabilities:
            try:
                await driver.set_velocity(Vec3(0.5, 0, 0))
            except CommandRejected as exc:
                _expect(exc.reason is Reason.UNSUPPORTED, f"expected UNSUPPORTED, got {exc.reason.value}")
                return
            raise _Failed("set_velocity not in capabilities, yet accepted")
        p0 = vehicle.state.position
        v = Vec3(0.0, speed_m_s, 0.0)
        await vehicle.set_velocity(v)
        duration_s = 2.0
        await clock.sleep(duration_s)
        moved = vehicle.state.position - p0
        _expect(moved.y >= 0.4 * speed_m_s * duration_s, f"moved {moved.y:.2f} m north in {duration_s} s at "
                f"{speed_m_s} m/s north")
        _expect(abs(moved.x) <= 0.5 * abs(moved.y) + tolerance_m, f"drifted {moved.x:.2f} m east")

    async def holds():
        await vehicle.hold()
        s = await vehicle.wait_until(lambda s: s.velocity.norm() < 0.15, step_timeout_s)
        await clock.sleep(1.0)
        drift = vehicle.state.position.dist(s.position)
        _expect(drift <= tolerance_m, f"drifted {drift:.2f} m while holding")

    async def arm_in_air_changes_nothing():
        before = vehicle.state
        await vehicle.arm()  # a refusal fails the check (CommandRejected)
        await clock.sleep(1.0)
        s = vehicle.state
        _expect(s.armed and s.in_air, f"armed={s.armed}, in_air={s.in_air} after arming in the air")
        moved = s.position.dist(before.position)
        _expect(moved <= tolerance_m, f"moved {moved:.2f} m after arming in the air")
        _expect(s.mode == before.mode, f"mode changed from {before.mode!r} to {s.mode!r}")

    async def lands():
        await vehicle.land()
        s = await vehicle.wait_until(lambda s: not s.in_air, step_timeout_s * 2)
        _expect(abs(s.position.z - start.z) <= max(tolerance_m, 0.5), f"landed at z={s.position.z:.2f} m")

    async def ground_contact():
        if "velocity" not in driver.capabilities:
            raise _NotApplicable("the driver has no velocity command")
        if vehicle.state.armed:  # an autopilot disarms a while after touchdown (PX4: COM_DISARM_LAND)
            try:
                await vehicle.wait_until(lambda s: not s.armed, DISARM_WAIT_S)
            except TimeoutError:
                pass  # it stays armed: arming again is a no-op
        await arms()
        await climb()
        ground_z = start.z
        below = ground_z - tolerance_m
        await vehicle.set_velocity(Vec3(0.0, 0.0, -speed_m_s / 2))
        # Polled, not awaited on the stream: an event-driven simulator sends no sample on its way down.
        deadline_s = clock.now() + 2 * altitude_m / speed_m_s + step_timeout_s
        while (s := vehicle.state).in_air and s.position.z >= below:
            if clock.now() > deadline_s:
                raise _Failed(f"still in the air at z={s.position.z:.2f} m, {step_timeout_s:g} s after it "
                              "should have reached the ground")
            await clock.sleep(POLL_S)
        _expect(s.position.z >= below, f"flew into the ground: z={s.position.z:.2f} m, in_air={s.in_air}")
        await clock.sleep(1.0)  # and stays there
        s = vehicle.state
        _expect(not s.in_air, "in the air again after touching the ground")
        _expect(abs(s.position.z - ground_z) <= max(tolerance_m, 0.5),
                f"on the ground at z={s.position.z:.2f} m, the ground is at z={ground_z:.2f} m")
        _expect(abs(s.velocity.z) < 0.15, f"still moving at {s.velocity.z:.2f} m/s vertically on the ground")

    async def telemetry_ends_at_close():
        # One more reader on the driver's stream (it may take a sample or two from the agent's):
        # it must end when the driver closes, and an iterator started after close must end too.
        reader = asyncio.get_running_loop().create_task(_drain(driver.telemetry()), name="hail-conformance-reader")
        try:
            await asyncio.sleep(0)  # the reader is waiting on the stream
            await vehicle.close()  # closes the driver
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

    async def closes():
        await vehicle.close()
        await driver.close()  # idempotent

    async def command_after_close():
        here = start
        calls = {
            "arm": ("arm", driver.arm), "takeoff": ("takeoff", lambda: driver.takeoff(altitude_m)),
            "goto": ("goto", lambda: driver.goto(Vec3(here.x + leg_m, here.y, altitude_m), speed_m_s)),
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

    async def connect_times_out():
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
