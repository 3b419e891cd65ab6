"""Command accept latency through MAVSDK to the PX4 emulator (loopback UDP), median and 95th percentile.

One emulated PX4 in its own process, the real ``mavsdk`` library, the ``MavsdkDriver``.
The vehicle is flown up and then commanded over and over; each figure is the time from
calling the driver to the call returning accepted:

- goto / set_velocity while in offboard: the new reference's first setpoint handed to MAVSDK;
- goto from Hold: that setpoint, then offboard start (a DO_SET_MODE round trip, acknowledged);
- hold from offboard: offboard stop (MAVSDK switches PX4 to Hold and waits for the ack);
- baseline: a parameter read (PARAM_REQUEST_READ round trip) with MAVSDK's own API.
"""

from __future__ import annotations

import asyncio
import socket
import subprocess
import sys
import time

from _benchutil import parse_args, print_header, stop_process
from hail_drivers.mavsdk import MavsdkDriver
from hail import Frame, Geodetic, RunContext, Vec3, Vehicle, VehicleSpec

ORIGIN = (47.397742, 8.545594, 488.0)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def percentile(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


async def timed(samples: list[float], call) -> None:
    t0 = time.perf_counter()
    await call()
    samples.append((time.perf_counter() - t0) * 1000.0)


async def measure(n_steady: int, n_switch: int) -> dict[str, list[float]]:
    port = free_udp_port()
    emu = subprocess.Popen([sys.executable, "-m", "hail_drivers.mavsdk.emulator", "--base-port", str(port),
                            "--fix-delay", "0.2", "--duration", "600", "--param", "MPC_TKO_SPEED=3",
                            "--stream", "HEARTBEAT=5"],  # mode changes seen sooner: shorter waits between samples
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    context = RunContext(frame=Frame(Geodetic(*ORIGIN)))
    driver = MavsdkDriver(VehicleSpec("px4", "mavsdk", f"udpin://127.0.0.1:{port}"), context)
    vehicle = Vehicle(driver)
    out: dict[str, list[float]] = {k: [] for k in ("goto (in offboard)", "set_velocity (in offboard)",
                                                   "goto from Hold (offboard start)", "hold (offboard stop)",
                                                   "param read (MAVSDK baseline)")}
    try:
        await vehicle.connect(15)
        await vehicle.arm()
        await vehicle.takeoff(5.0)
        await vehicle.wait_until(lambda s: s.mode == "HOLD" and abs(s.position.z - 5.0) < 0.1, 20)
        home = vehicle.state.position
        from mavsdk.asyncio.plugins.param import ParamAsync

        params = ParamAsync(driver._system)
        for _ in range(n_switch):
            await timed(out["param read (MAVSDK baseline)"], lambda: asyncio.wait_for(
                params.get_param_float("MPC_XY_VEL_MAX"), 5))
        for i in range(n_switch):
            target = Vec3(home.x + (i % 2), home.y, home.z)
            await timed(out["goto from Hold (offboard start)"], lambda: driver.goto(target, 1.0))
            await vehicle.wait_until(lambda s: s.mode == "OFFBOARD", 5)  # PX4 reports it in the heartbeat
            await timed(out["hold (offboard stop)"], driver.hold)
            await vehicle.wait_until(lambda s: s.mode == "HOLD", 5)
        await driver.goto(home, 1.0)
        for i in range(n_steady):
            target = Vec3(home.x + 0.5 * (i % 2), home.y, home.z)
            await timed(out["goto (in offboard)"], lambda: driver.goto(target, 1.0))
            await asyncio.sleep(0.02)
        for i in range(n_steady):
            v = Vec3(0.2 * (1 - 2 * (i % 2)), 0.0, 0.0)
            await timed(out["set_velocity (in offboard)"], lambda: driver.set_velocity(v))
            await asyncio.sleep(0.02)
        await driver.hold()
        await driver.land()
    finally:
        await vehicle.close()
        await context.close_shared()
        stop_process(emu)
    return out


def main() -> None:
    args = parse_args(__doc__.splitlines()[0])
    n_steady, n_switch = (50, 10) if args.quick else (500, 40)
    print_header("PX4 command accept latency: MavsdkDriver -> mavsdk 4.x -> UDP 127.0.0.1 -> PX4 emulator process")
    t0 = time.perf_counter()
    out = asyncio.run(measure(n_steady, n_switch))
    print(f"{'command':34} {'n':>5} {'median ms':>10} {'p95 ms':>8} {'max ms':>8}")
    for name, xs in out.items():
        print(f"{name:34} {len(xs):5d} {percentile(xs, 0.5):10.2f} {percentile(xs, 0.95):8.2f} {max(xs):8.2f}")
    print(f"\nwall time {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
