"""Per-command overhead of the mobility agent against calling the driver directly.

On the virtual-time loop, two identical MockDrivers hover at 10 m. One sits behind a
``hail.Vehicle`` (operator arm + takeoff, then Autonomy Mode on); the other is called
directly. For goto, set_velocity and hold, N awaited calls are timed through

* the algorithm path, ``await vehicle.agent.<cmd>(...)``: autonomy gate + readiness +
  argument checks + bounds (speed limits, geofence target and straight-path check, fence
  guard for velocities) + the cancellable pending-command task + dispatch/logging;
* the operator path, ``await vehicle.<cmd>(...)``: the same minus gate and readiness;
* the driver, ``await driver.<cmd>(...)``.

Every call is followed by one ``await asyncio.sleep(0)`` in all columns, as an algorithm
yields between commands. Virtual time does not advance inside a timed loop (something is
always ready), so telemetry stays fresh and no timer fires. Each mock publishes a telemetry
sample per command; behind the Vehicle its pump turns it into a State (readiness, broadcast,
staleness watchdog), so the overhead includes that, while the direct mock's samples are
drained by a bare consumer. The event sink is the default no-op (a run without a log).

    python benchmarks/core_overhead.py [--quick]
"""

from __future__ import annotations

import asyncio
import gc
import time

import hail
from hail import Bounds, Geofence, Limits, Vehicle
from hail.commands import as_positive, as_vec3
from hail.testing import MockDriver

from _benchutil import flush, median, parse_args, print_header

HOVER_M = 10.0
# An irregular field boundary (local metres), seven vertices, and an altitude band.
FENCE = Geofence(
    polygon=((-60.0, -40.0), (80.0, -50.0), (120.0, 10.0), (90.0, 70.0), (20.0, 95.0), (-50.0, 60.0),
             (-75.0, 10.0)),
    altitude_min_m=-1.0,
    altitude_max_m=60.0,
)
BOUNDS = Bounds(Limits(max_speed_m_s=10.0, max_vertical_speed_m_s=3.0), FENCE)
# Targets inside the fence, each reachable in a straight line from the hover point.
TARGETS = [(30.0, 20.0, 10.0), (-20.0, 30.0, 15.0), (60.0, 0.0, 12.0), (0.0, -20.0, 10.0), (50.0, 50.0, 20.0),
           (-40.0, 0.0, 8.0), (10.0, 70.0, 10.0), (90.0, 20.0, 14.0)]
SPEEDS = [2.0, 5.0, 3.5, 8.0]
VELOCITIES = [(1.0, 0.5, 0.0), (-1.5, 1.0, 0.2), (0.0, -2.0, 0.0), (3.0, 3.0, -0.5), (-0.5, -0.5, 1.0)]


async def _drain(driver: MockDriver) -> None:
    async for _ in driver.telemetry():
        pass


async def make_pair():
    """A Vehicle over one mock (airborne, Autonomy Mode on) and a second, identical mock used directly."""
    agent_drv = MockDriver.create("agent", start=(0.0, 0.0, 0.0))
    vehicle = Vehicle(agent_drv, None, BOUNDS, max_telemetry_age_s=1.0)
    await vehicle.connect()
    await vehicle.arm()
    await vehicle.takeoff(HOVER_M)
    await vehicle.wait_until(lambda s: s.in_air and abs(s.position.z - HOVER_M) < 1e-6 and s.ready, 60.0)
    vehicle.set_autonomy(True)

    direct = MockDriver.create("direct", start=(0.0, 0.0, 0.0))
    await direct.connect()
    drain = asyncio.get_running_loop().create_task(_drain(direct))
    await direct.arm()
    await direct.takeoff(HOVER_M)
    await hail.clock.sleep(HOVER_M / direct.options.climb_rate_m_s + 1.0)
    assert vehicle.autonomy and vehicle.ready, vehicle.readiness()
    return vehicle, direct, drain


def _cycle(items, n):
    k = len(items)
    return [items[i % k] for i in range(n)]


async def time_loop(fn, args_list) -> float:
    """Seconds per call of ``await fn(*args); await asyncio.sleep(0)`` over ``args_list``.

    The yield after each call lets the loop run what the command scheduled (the telemetry
    sample it published, its consumer), as between an algorithm's commands, so that work is
    inside the timed interval in every column, not deferred past it.
    """
    gc.collect()
    sleep = asyncio.sleep
    t0 = time.process_time()  # CPU time: the machine is shared
    for args in args_list:
        await fn(*args)
        await sleep(0)
    return (time.process_time() - t0) / len(args_list)


def command_args(n: int) -> dict[str, tuple[list, list]]:
    """Each command's ``n`` argument tuples, for the agent (plain tuples) and for the driver (Vec3s)."""
    gotos = [(t, s) for t, s in zip(_cycle(TARGETS, n), _cycle(SPEEDS, n))]
    vels = [(v,) for v in _cycle(VELOCITIES, n)]
    return {"goto": (gotos, [(hail.Vec3(*t), s) for t, s in gotos]),
            "set_velocity": (vels, [(hail.Vec3(*v[0]),) for v in vels]),
            "hold": ([()] * n, [()] * n)}


def print_row(label: str, path_s: float, direct_s: float) -> None:
    p, d = path_s * 1e6, direct_s * 1e6
    print(f"  {label:<14} {p:>10.2f} {d:>10.2f} {p - d:>12.2f} {p / d:>8.1f}x")
    flush()


def table_head(path_name: str) -> None:
    print(f"  {'command':<14} {path_name:>10} {'driver':>10} {'overhead':>12} {'ratio':>9}")
    print(f"  {'':<14} {'us/call':>10} {'us/call':>10} {'us/call':>12} {'':>9}")


def time_sync(fn, args_list) -> float:
    gc.collect()
    t0 = time.process_time()
    for args in args_list:
        fn(*args)
    return (time.process_time() - t0) / len(args_list)


async def main(quick: bool) -> None:
    n = 1_000 if quick else 5_000  # sized so the full run takes ~15 s on a slow shared machine
    repeats = 1 if quick else 3
    vehicle, direct, drain = await make_pair()
    agent = vehicle.agent
    drivers = (vehicle.driver, direct)
    print(f"N = {n} awaited calls per measurement, median of {repeats} interleaved repeat(s); "
          f"geofence {len(FENCE.polygon)} vertices, limits 10 m/s (3 m/s vertical)")
    print()

    per_command = command_args(n)

    async def compare(path, name: str) -> None:
        """goto, set_velocity and hold through ``path`` (agent or operator) against the bare driver."""
        table_head(name)
        for label, (pa, da) in per_command.items():
            p, d = await bench_pair(getattr(path, label), getattr(direct, label), pa, da, repeats, drivers)
            print_row(label, p, d)

    print("algorithm path (await vehicle.agent.<cmd>) vs driver (await driver.<cmd>):")
    await compare(agent, "agent")
    assert vehicle.autonomy, "the gate closed during the algorithm-path benchmark"
    print()

    print("operator path (await vehicle.<cmd>, no gate; the first call switched Autonomy Mode off) vs driver:")
    await vehicle.hold()  # takes over: Autonomy Mode off, from here on the gate check is a no-op
    await asyncio.sleep(0)
    await compare(vehicle, "operator")
    print()

    # Where the time goes: the synchronous pieces of one agent goto, timed on their own.
    m = n * 4
    here = vehicle.state.position
    pts = _cycle(TARGETS, m)
    tgt = [hail.Vec3(*p) for p in pts]
    print(f"synchronous pieces of one agent goto (N = {m} each, one pass):")
    pieces = [
        ("vehicle.readiness()", lambda: vehicle.readiness(), [()] * m),
        ("vehicle.state", lambda: vehicle.state, [()] * m),
        ("as_vec3 + as_positive", lambda p, s: (as_vec3(p, "point", "goto"), as_positive(s, "speed_m_s", "goto")),
         list(zip(pts, _cycle(SPEEDS, m)))),
        ("fence.contains(target)", FENCE.contains, [(t,) for t in tgt]),
        ("fence.contains_path", FENCE.contains_path, [(here, t) for t in tgt]),
        ("bounds.check_goto", BOUNDS.check_goto, [(here, t, 5.0) for t in tgt]),
        ("fence.exit_time_s", FENCE.exit_time_s, [(here, hail.Vec3(*v)) for v in _cycle(VELOCITIES, m)]),
    ]
    for name, fn, args in pieces:
        print(f"  {name:<24} {time_sync(fn, args) * 1e6:>8.2f} us")
    print()

    await vehicle.close()
    await direct.close()
    await asyncio.gather(drain, return_exceptions=True)


async def bench_pair(path_fn, direct_fn, path_args, direct_args, repeats, drivers) -> tuple[float, float]:
    await time_loop(path_fn, path_args[:200])  # warm up both
    await time_loop(direct_fn, direct_args[:200])
    path_s, direct_s = [], []
    for _ in range(repeats):  # interleaved, so drift hits both alike
        path_s.append(await time_loop(path_fn, path_args))
        direct_s.append(await time_loop(direct_fn, direct_args))
        for d in drivers:
            d.calls.clear()
        await asyncio.sleep(0)  # let the drain consumer catch up
    return median(path_s), median(direct_s)


if __name__ == "__main__":
    args = parse_args(__doc__.splitlines()[0])
    print_header("HAIL core overhead: mobility agent vs MockDriver, virtual-time loop")
    wall0 = time.perf_counter()
    # The timed loops never advance the clock: on a loaded machine they can outlast the livelock watchdog.
    hail.run_virtual(main(args.quick), livelock_after_s=3600.0)
    print(f"total wall time {time.perf_counter() - wall0:.1f} s")
