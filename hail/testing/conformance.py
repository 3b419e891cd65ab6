"""``check_driver``: the one conformance suite every driver passes (like Gymnasium's ``check_env``).

It flies one short mission through the agent's operator path and checks the
driver contract along the way: telemetry arrives and is sane, arm/takeoff/goto
at the commanded speed/velocity/hold/land behave, unsupported commands are
refused as ``UNSUPPORTED``, only ``HailError`` escapes, and close is idempotent.
Works on virtual time (sim, mock) and in real time (emulators, hardware).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .. import clock
from ..driver import CAPABILITIES, Driver
from ..errors import CommandRejected, HailError, Reason
from ..types import Telemetry, Vec3
from ..vehicle import Vehicle


@dataclass
class ConformanceReport:
    driver: str
    passed: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failed

    def raise_for_failures(self) -> None:
        if self.failed:
            lines = "\n".join(f"  - {name}: {why}" for name, why in self.failed)
            raise AssertionError(f"driver '{self.driver}' failed {len(self.failed)} conformance check(s):\n{lines}")


class _Failed(Exception):
    pass


def _expect(cond: bool, why: str) -> None:
    if not cond:
        raise _Failed(why)


async def check_driver(
    driver: Driver,
    *,
    altitude_m: float = 2.0,
    leg_m: float = 4.0,
    speed_m_s: float = 1.0,
    tolerance_m: float = 0.35,
    step_timeout_s: float = 30.0,
    speed_slack_s: float = 3.0,
    max_telemetry_age_s: float = 1.0,
    raise_on_failure: bool = True,
) -> ConformanceReport:
    """Run the suite on an unconnected ``driver``; returns the report (raises on failure by default).

    ``speed_slack_s`` is the extra time a real vehicle may take over ``leg_m / speed_m_s``
    (acceleration, settling); arriving much faster than the commanded speed always fails.
    """
    report = ConformanceReport(driver.name or type(driver).__name__)
    vehicle = Vehicle(driver, max_telemetry_age_s=max_telemetry_age_s)
    start = Vec3()

    async def step(name: str, fn, required: bool = True) -> bool:
        try:
            await fn()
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

    async def takes_off():
        await vehicle.takeoff(altitude_m)
        s = await vehicle.wait_until(lambda s: s.in_air and abs(s.position.z - altitude_m) <= tolerance_m,
                                     step_timeout_s)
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

    async def lands():
        await vehicle.land()
        s = await vehicle.wait_until(lambda s: not s.in_air, step_timeout_s * 2)
        _expect(abs(s.position.z - start.z) <= max(tolerance_m, 0.5), f"landed at z={s.position.z:.2f} m")

    async def closes():
        await vehicle.close()
        await driver.close()  # idempotent

    await step("declares name and capabilities", declared)
    if await step("connects and streams telemetry", connects):
        flying = await step("arms", arms) and await step("takes off to altitude", takes_off)
        if flying:
            await step("goto honours the commanded speed", goto_at_speed)
            await step("velocity command moves the vehicle", velocity_moves)
            await step("hold stops it", holds)
            await step("lands and reports on ground", lands)
    await step("closes (twice)", closes)
    if raise_on_failure:
        report.raise_for_failures()
    return report
