"""Crazyflie link figures through the real cflib to the Crazyflie emulator (loopback UDP).

- connect time, cold (an empty TOC cache: every log and parameter TOC item fetched) and warm (the TOC
  cache filled by an earlier connect: only the TOCs' CRCs asked for, then the parameter values), for
  the driver's resending link and for cflib's own UdpDriver (``resend: false``), on a clean link and
  with 10 % of the datagrams lost each way. A connect is ``CrazyflieDriver.connect``: cflib's
  ``fully_connected``, the two log blocks created and started, and the first whole sample in.
- command accept latency, median, 95th percentile and maximum: from calling the driver to the call
  returning accepted. goto and hold: the high-level command sent and the firmware's answer back;
  set_velocity: the first setpoint handed to cflib (setpoints are not answered).
- many vehicles: N drivers in this process (one cflib ``Crazyflie`` each) connecting at once to N
  Crazyflies of one emulator process, warm TOC cache; the time until all are connected, and the
  telemetry rate each then receives (20 Hz asked) over 3 s.

One emulator process. Nothing here asserts on timing.
"""

from __future__ import annotations

import asyncio
import os
import random
import socket
import statistics
import subprocess
import sys
import tempfile
import time

from _benchutil import parse_args, print_header, stop_process
from hail import Frame, Geodetic, RunContext, Vec3, VehicleSpec
from hail_drivers.crazyflie import CrazyflieDriver

ORIGIN = Geodetic(47.397742, 8.545594, 488.0)


def free_port() -> int:
    """A free UDP port on 127.0.0.1 below the ephemeral range (cflib binds an ephemeral one of its own)."""
    for _ in range(200):
        port = random.randint(20000, 32000)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
        return port
    raise RuntimeError("no free UDP port")


def free_port_range(n: int) -> int:
    for _ in range(200):
        base = free_port()
        if base + n < 32768 and all(_free(base + i) for i in range(n)):
            return base
    raise RuntimeError("no free UDP ports")


def _free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def start_emulator(port: int, *args: str, count: int = 1) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "hail_drivers.crazyflie.emulator", "--base-port", str(port),
                             "--count", str(count), "--duration", "900", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    for _ in range(count):
        line = proc.stdout.readline()  # "crazyflie i on udp://..." once bound
        if not line.startswith("crazyflie"):
            stop_process(proc)
            raise RuntimeError(f"emulator did not start: {line!r}")
    return proc


def percentile(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def driver(port: int, cache_dir: str, resend: bool) -> CrazyflieDriver:
    return CrazyflieDriver(VehicleSpec("cf1", "crazyflie", f"udp://127.0.0.1:{port}",
                                       options={"cache_dir": cache_dir, "resend": resend}),
                           RunContext(frame=Frame(ORIGIN)))


async def connect_s(port: int, cache_dir: str, resend: bool, timeout_s: float) -> float | None:
    d = driver(port, cache_dir, resend)
    t0 = time.perf_counter()
    try:
        await d.connect(timeout_s)
        return time.perf_counter() - t0
    except Exception:
        return None  # did not finish within the timeout
    finally:
        await d.close()


async def connect_times(repeats: int, loss: float, resend: bool, timeout_s: float) -> tuple[list, list]:
    port = free_port()
    emu = start_emulator(port, "--loss", str(loss), "--seed", "1")
    cold, warm = [], []
    try:
        for _ in range(repeats):
            with tempfile.TemporaryDirectory() as cache:
                cold.append(await connect_s(port, cache, resend, timeout_s))
                if cold[-1] is None:
                    await connect_s(port, cache, True, 20.0)  # fill the cache anyway, for the warm figure
                warm.append(await connect_s(port, cache, resend, timeout_s))
    finally:
        stop_process(emu)
    return cold, warm


def describe_s(xs: list[float | None]) -> str:
    done = [x for x in xs if x is not None]
    text = f"median {statistics.median(done) * 1000:7.1f} ms, max {max(done) * 1000:7.1f} ms" if done else \
        "         (none finished)         "
    return text + f"  ({len(done)}/{len(xs)} finished)"


async def command_latency(n: int) -> dict[str, list[float]]:
    port = free_port()
    emu = start_emulator(port)
    out: dict[str, list[float]] = {"goto (answered)": [], "set_velocity (sent)": [], "hold (answered)": []}
    with tempfile.TemporaryDirectory() as cache:
        d = driver(port, cache, True)
        try:
            await d.connect(10)
            await d.arm()
            await d.takeoff(1.0)
            while d.feed.position.z < 0.95:
                await asyncio.sleep(0.05)
            for i in range(n):
                target = Vec3(0.5 * (i % 2), 0.0, 1.0)
                for name, call in (("goto (answered)", lambda: d.goto(target, 0.5)),
                                   ("set_velocity (sent)", lambda: d.set_velocity(Vec3(0.1, 0.0, 0.0))),
                                   ("hold (answered)", d.hold)):
                    t0 = time.perf_counter()
                    await call()
                    out[name].append((time.perf_counter() - t0) * 1000.0)
                    await asyncio.sleep(0.02)
            await d.land()
        finally:
            await d.close()
            stop_process(emu)
    return out


async def many(n: int) -> tuple[float, list[float]]:
    base = free_port_range(n)
    emu = start_emulator(base, count=n)
    with tempfile.TemporaryDirectory() as cache:
        try:
            await connect_s(base, cache, True, 20.0)  # fill the cache: all N share one firmware's TOCs
            context = RunContext(frame=Frame(ORIGIN))
            drivers = [CrazyflieDriver(VehicleSpec(f"cf{i}", "crazyflie", f"udp://127.0.0.1:{base + i}",
                                                   options={"cache_dir": cache}), context) for i in range(n)]
            t0 = time.perf_counter()
            await asyncio.gather(*(d.connect(30) for d in drivers))
            took_s = time.perf_counter() - t0
            before = [d.feed.samples for d in drivers]
            await asyncio.sleep(3.0)
            rates = [(d.feed.samples - b) / 3.0 for d, b in zip(drivers, before)]
            await asyncio.gather(*(d.close() for d in drivers))
        finally:
            stop_process(emu)
    return took_s, rates


async def main() -> None:
    args = parse_args(__doc__.splitlines()[0])
    repeats, n = (2, 30) if args.quick else (5, 200)
    counts = (1, 5) if args.quick else (1, 10, 25, 50)
    print_header("Crazyflie link: connect time and command accept latency (cflib 0.1.x, the emulator, UDP 127.0.0.1)")
    print(f"connect time ({repeats} repeats each; a connect that does not finish in 8 s counts as not finished)")
    for loss in (0.0, 0.1):
        for resend, name in ((True, "resending link"), (False, "cflib UdpDriver")):
            cold, warm = await connect_times(repeats, loss, resend, 8.0)
            print(f"  loss {loss:3.0%}  {name:15s}  cold: {describe_s(cold)}")
            print(f"  loss {loss:3.0%}  {name:15s}  warm: {describe_s(warm)}")
            sys.stdout.flush()
    print()
    print(f"command accept latency ({n} of each, the vehicle hovering)")
    for name, xs in (await command_latency(n)).items():
        print(f"  {name:20s} median {statistics.median(xs):6.2f} ms  p95 {percentile(xs, 0.95):6.2f} ms  "
              f"max {max(xs):6.2f} ms")
    print()
    print("many vehicles: N drivers in this process, N Crazyflies in one emulator process, warm TOC cache")
    for count in counts:
        took_s, rates = await many(count)
        print(f"  N={count:3d}  all connected in {took_s * 1000:7.0f} ms;  telemetry per vehicle: median "
              f"{statistics.median(rates):5.1f} Hz, min {min(rates):5.1f} Hz (20 Hz asked)")
        sys.stdout.flush()


if __name__ == "__main__":
    os.environ.setdefault("PYTHONWARNINGS", "ignore")
    asyncio.run(main())
