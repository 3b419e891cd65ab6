"""``check_driver`` against the real ``mavsdk`` driver and the PX4 emulator, N times: how often it passes.

    python tools/check_driver_repeat.py --runs 20 --profile realistic
    python tools/check_driver_repeat.py --runs 5 --profile ideal --one-emulator --seed 7 -v

Each run starts ``python -m hail_drivers.mavsdk.emulator`` on free loopback ports below the
ephemeral range (``tests/px4_harness.py``), fresh per run (its ``--seed`` is ``--seed`` plus the
run's index: other boot delays, home offsets and estimate errors every run) or one for all runs
(``--one-emulator``: later runs find the vehicle landed, maybe still armed), and runs
``hail.testing.check_driver`` on a ``MavsdkDriver`` listening there, with an unresponsive driver on
a port nothing sends to. One line per run (pass/fail, the failing checks and why, the duration of
each check), then a summary. Real time: a run takes about a minute. Not part of the test suite.
The exit status is 1 when a run fails.
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import time
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1] / "tests"
RUN_TIMEOUT_S = 300.0  # a backstop: check_driver bounds every step itself (a run takes about a minute)
CLOSE_TIMEOUT_S = 30.0

# short names for the one-line durations
SHORT = {
    "declares name and capabilities": "declare", "connects and streams telemetry": "connect", "arms": "arm",
    "takes off to altitude": "takeoff", "goto honours the commanded speed": "goto",
    "velocity command moves the vehicle": "velocity", "hold stops it": "hold",
    "arming in the air is accepted and changes nothing": "arm-in-air", "lands and reports on ground": "land",
    "a downward velocity command ends on the ground": "ground", "telemetry ends at close": "tel-end",
    "closes (twice)": "close", "a command after close raises LinkError": "after-close",
    "connect gives up within its timeout": "connect-timeout",
}


def _driver(port: int, vehicle_id: str, context):
    from hail import VehicleSpec
    from hail_drivers.mavsdk import MavsdkDriver

    return MavsdkDriver(VehicleSpec(vehicle_id, "mavsdk", f"udpin://127.0.0.1:{port}", options={"system_id": 1}),
                        context)


async def _check(base_port: int, step_timeout_s: float):
    """One ``check_driver`` run against the emulator listening on ``base_port``; the report."""
    from hail import Frame, Geodetic, RunContext
    from hail.testing import check_driver
    from px4_harness import ORIGIN, free_port_range

    context = RunContext(frame=Frame(Geodetic(*ORIGIN)))
    silent_port = free_port_range(1)  # nothing sends there: no autopilot ever answers
    silent_context = RunContext(frame=Frame(Geodetic(*ORIGIN)))
    driver = _driver(base_port, "px4-1", context)
    try:
        return await asyncio.wait_for(
            check_driver(driver, unresponsive=lambda: _driver(silent_port, "silent", silent_context),
                         raise_on_failure=False, step_timeout_s=step_timeout_s),
            RUN_TIMEOUT_S)
    finally:
        await asyncio.wait_for(driver.close(), CLOSE_TIMEOUT_S)  # closed already, unless the backstop fired
        await context.close_shared()
        await silent_context.close_shared()


def _emulator(profile: str, seed: int, extra: list[str]):
    from px4_harness import FAST, ORIGIN, Emulator, free_port_range

    base = free_port_range(1)
    emu = Emulator(["--base-port", str(base), "--fix-delay", "0.2", "--origin=" + ",".join(map(str, ORIGIN)),
                    *FAST, "--profile", profile, "--seed", str(seed), *extra])
    return emu, base


def _line(index: int, runs: int, seed: int, report, wall_s: float, emulator_note: str) -> str:
    verdict = "PASS" if report.ok else "FAIL"
    checks = len(report.passed) + len(report.failed)
    head = f"run {index + 1:>2}/{runs} seed {seed:<3} {verdict} {len(report.passed)}/{checks} in {wall_s:5.1f} s"
    durations = " ".join(f"{SHORT.get(name, name)} {t:.1f}" for name, t in report.durations_s.items()
                         if name != "declares name and capabilities")
    text = f"{head}  [{durations}]{emulator_note}"
    for name, why in report.failed:
        text += f"\n    FAILED {name}: {why}"
    return text


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--profile", choices=("ideal", "realistic"), default="realistic")
    p.add_argument("--seed", type=int, default=0, help="emulator seed of the first run (later runs: +1 each)")
    p.add_argument("--one-emulator", action="store_true", help="one emulator for every run (default: fresh per run)")
    p.add_argument("--step-timeout", type=float, default=30.0, help="check_driver's step_timeout_s (default 30)")
    p.add_argument("--emulator-arg", action="append", default=[], metavar="ARG",
                   help="one more argument for the emulator (repeatable), e.g. --emulator-arg=--loss=0.05")
    p.add_argument("-v", "--verbose", action="store_true", help="print what every check measured")
    args = p.parse_args(argv)
    sys.path.insert(0, str(TESTS))

    results: list[tuple[bool, list[str], float]] = []
    per_check: dict[str, list[float]] = {}
    shared = _emulator(args.profile, args.seed, args.emulator_arg) if args.one_emulator else None
    print(f"check_driver x{args.runs}, mavsdk driver, emulator --profile {args.profile}, "
          f"{'one emulator' if shared else 'a fresh emulator per run'}, seeds from {args.seed}", flush=True)
    try:
        for i in range(args.runs):
            seed = args.seed if shared else args.seed + i
            emu, base = shared or _emulator(args.profile, seed, args.emulator_arg)
            t0_s = time.monotonic()
            note = ""
            report = None
            try:
                report = asyncio.run(_check(base, args.step_timeout))
            except Exception as exc:  # the run itself broke (the backstop, a crash): a failed run
                note = f"  (run did not finish: {type(exc).__name__}: {exc})"
            finally:
                if shared is None:
                    code = emu.stop()
                    if code != 0:
                        note += f"  (emulator exited {code})"
            wall_s = time.monotonic() - t0_s
            if report is None:
                print(f"run {i + 1:>2}/{args.runs} seed {seed:<3} FAIL in {wall_s:5.1f} s{note}", flush=True)
                results.append((False, ["run did not finish"], wall_s))
                continue
            print(_line(i, args.runs, seed, report, wall_s, note), flush=True)
            if args.verbose:
                for name, figures in report.measured.items():
                    print(f"    {SHORT.get(name, name)}: {figures}")
            results.append((report.ok and not note, [name for name, _ in report.failed], wall_s))
            for name, t in report.durations_s.items():
                per_check.setdefault(name, []).append(t)
    finally:
        if shared is not None:
            code = shared[0].stop()
            if code != 0:
                print(f"the emulator exited {code}: {shared[0].stderr[-2000:]}")
                results.append((False, ["emulator exit"], 0.0))

    passed = sum(ok for ok, _, _ in results)
    failures: dict[str, int] = {}
    for _, names, _ in results:
        for name in names:
            failures[name] = failures.get(name, 0) + 1
    walls = [w for _, _, w in results if w > 0]
    print(f"summary: {passed}/{len(results)} runs passed ({args.profile}); "
          f"run time min {min(walls):.1f} s, median {statistics.median(walls):.1f} s, max {max(walls):.1f} s")
    print("  failing checks: " + (", ".join(f"{name} x{n}" for name, n in sorted(failures.items())) or "none"))
    print("  median check durations: " + " ".join(
        f"{SHORT.get(name, name)} {statistics.median(ts):.1f}" for name, ts in per_check.items()
        if name != "declares name and capabilities"))
    return 0 if passed == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
