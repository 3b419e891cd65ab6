"""``hail emulate crazyflie``: the command line, and the loop that serves every Crazyflie until SIGINT/SIGTERM.

Prints one line per Crazyflie once its socket is bound (its cflib URI, body name, start),
then runs until interrupted (or ``--duration``); on exit it closes every socket and prints
each link's counters to stderr. Exit status: 0 after a clean stop, 1 when a socket cannot
be bound, 2 for bad options.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import signal
import sys

from hail import clock as hail_clock
from hail.types import Vec3

from .link import Faults
from .mocap import MocapStream
from .node import CrazyflieNode, NodeConfig
from .vehicle import Limits

DEFAULT_BASE_PORT = 19850  # cflib's UDP scan starts here, as the firmware's SITL does
MAX_VALUE = 1e6


class UsageError(ValueError):
    pass


def _in_range(option: str, value: float, low: float, high: float = MAX_VALUE, low_open: bool = False) -> float:
    ok = math.isfinite(value) and (value > low if low_open else value >= low) and value <= high
    if not ok:
        bracket = "(" if low_open else "["
        raise UsageError(f"{option} must be a finite number in {bracket}{low:g}, {high:g}], got {value!r}")
    return value


def _floats(text: str, n: tuple[int, ...], what: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise UsageError(f"{what}: expected numbers separated by commas, got {text!r}") from None
    if len(values) not in n:
        raise UsageError(f"{what}: expected {' or '.join(map(str, n))} comma-separated numbers, got {text!r}")
    return values


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hail emulate crazyflie",
        description="Crazyflies speaking CRTP over UDP on 127.0.0.1, in real time (one process, N vehicles), "
                    "the way the firmware's SITL does: Crazyflie i listens on 127.0.0.1:BASE_PORT+i, cflib URI "
                    "udp://127.0.0.1:BASE_PORT+i, and answers whoever last sent to it.")
    p.add_argument("--count", type=int, default=1, help="number of Crazyflies (default 1)")
    p.add_argument("--base-port", type=int, default=DEFAULT_BASE_PORT,
                   help=f"UDP port of Crazyflie 0 (default {DEFAULT_BASE_PORT})")
    p.add_argument("--spacing", type=float, default=1.0,
                   help="Crazyflie i starts i*SPACING metres east of the origin (default 1)")
    p.add_argument("--start", action="append", default=[], metavar="E,N[,U]",
                   help="start of the next Crazyflie in local ENU metres (repeatable; the others follow "
                        "--spacing); above 0 m it starts armed and hovering")
    p.add_argument("--auto-arm", action="store_true",
                   help="arm by itself once the pre-flight checks pass (Crazyflie 2.x default firmware); "
                        "by default an arming request is needed, as with CONFIG_MOTORS_REQUIRE_ARMING")
    p.add_argument("--battery-drain", type=float, default=1.0 / 420,
                   help="battery fraction used per second in the air (default 1/420: 7 minutes)")
    p.add_argument("--xy-vel-max", type=float, default=1.0,
                   help="speed limit of position setpoints, m/s (posCtlPid.xVelMax; default 1)")
    p.add_argument("--z-vel-max", type=float, default=1.0,
                   help="vertical speed limit of position and hover setpoints, m/s (default 1)")
    p.add_argument("--legacy-notify-stop", action="store_true",
                   help="keep the last low-level setpoint valid for notify-setpoint-stop's remain_valid_ms, as "
                        "older firmware did; current firmware ignores it and the stopped high-level "
                        "commander cuts the motors at its next step unless a high-level command came")
    p.add_argument("--mocap-port", type=int, default=None, metavar="M",
                   help="stream every Crazyflie's true pose as an emulated motion-capture system (JSON over "
                        "UDP to 127.0.0.1:M); each Crazyflie then knows its position only from the external "
                        "positions it receives (none for 0.5 s: estimate invalid)")
    p.add_argument("--mocap-rate-hz", type=float, default=100.0, help="motion-capture frame rate (default 100)")
    p.add_argument("--loss", type=float, default=0.0, help="drop this fraction of datagrams each way (seeded)")
    p.add_argument("--latency-ms", type=float, default=0.0, help="added one-way delay, each way (ms)")
    p.add_argument("--drop-link-after", type=float, default=None, metavar="S",
                   help="the links go silent (both ways) S seconds after start")
    p.add_argument("--seed", type=int, default=0, help="seed of the packet-loss draws (each link its own stream)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("-v", "--verbose", action="store_true", help="print the vehicles' events (arming, locking)")
    return p


def configs(args) -> list[NodeConfig]:
    if not 1 <= args.count <= 250:
        raise UsageError(f"--count must be 1..250, got {args.count}")
    if not 1 <= args.base_port <= 65535 - args.count + 1:
        raise UsageError(f"--base-port must leave room for {args.count} ports, got {args.base_port}")
    if len(args.start) > args.count:
        raise UsageError(f"--start given {len(args.start)} times for {args.count} Crazyflie(s)")
    _in_range("--spacing", args.spacing, -1000.0, 1000.0)
    _in_range("--battery-drain", args.battery_drain, 0.0, 1.0)
    _in_range("--xy-vel-max", args.xy_vel_max, 0.0, 100.0, low_open=True)
    _in_range("--z-vel-max", args.z_vel_max, 0.0, 100.0, low_open=True)
    _in_range("--loss", args.loss, 0.0, 0.999)
    _in_range("--latency-ms", args.latency_ms, 0.0, 60_000.0)
    if args.drop_link_after is not None:
        _in_range("--drop-link-after", args.drop_link_after, 0.0)
    if args.duration is not None:
        _in_range("--duration", args.duration, 0.0, low_open=True)
    if args.mocap_port is not None and not 1 <= args.mocap_port <= 65535:
        raise UsageError(f"--mocap-port must be a UDP port, got {args.mocap_port}")
    if args.mocap_port is not None and args.base_port <= args.mocap_port < args.base_port + args.count:
        raise UsageError(f"--mocap-port {args.mocap_port} is one of the Crazyflies' ports")
    _in_range("--mocap-rate-hz", args.mocap_rate_hz, 0.0, 1000.0, low_open=True)
    if not 0 <= args.seed < 2**32:
        raise UsageError(f"--seed must be in [0, 2**32), got {args.seed}")
    faults = Faults(args.loss, args.latency_ms / 1000.0, args.drop_link_after)
    limits = Limits(args.xy_vel_max, args.z_vel_max)
    out = []
    for i in range(args.count):
        if i < len(args.start):
            e, n, *u = (_in_range("--start", c, -MAX_VALUE) for c in _floats(args.start[i], (2, 3), "--start"))
            start = Vec3(e, n, u[0] if u else 0.0)
        else:
            start = Vec3(i * args.spacing, 0.0, 0.0)
        out.append(NodeConfig(index=i, port=args.base_port + i, start=start, faults=faults, seed=args.seed,
                              auto_arm=args.auto_arm, mocap_only=args.mocap_port is not None,
                              battery_drain_per_s=args.battery_drain, limits=limits,
                              legacy_notify_stop=args.legacy_notify_stop))
    return out


async def serve(node_configs: list[NodeConfig], duration_s: float | None = None, verbose: bool = False,
                mocap_port: int | None = None, mocap_rate_hz: float = 100.0, out=sys.stdout, err=sys.stderr) -> int:
    loop = asyncio.get_running_loop()
    t_boot = loop.time()

    def clock() -> float:
        return loop.time() - t_boot

    stop = asyncio.Event()
    handled = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
            handled.append(sig)
        except (NotImplementedError, RuntimeError):  # not the main thread
            pass
    nodes: list[CrazyflieNode] = []
    mocap: MocapStream | None = None
    try:
        for cfg in node_configs:
            node = CrazyflieNode(cfg, clock, verbose)
            try:
                host, port = await node.start()
            except OSError as exc:
                node.close()
                print(f"hail: error: crazyflie {cfg.index + 1}: cannot bind 127.0.0.1:{cfg.port}: "
                      f"{exc.strerror or exc}", file=err, flush=True)
                return 1
            nodes.append(node)
            s = cfg.start
            print(f"crazyflie {cfg.index + 1} on udp://{host}:{port} body {cfg.name} "
                  f"start {s.x:.2f},{s.y:.2f},{s.z:.2f}", file=out, flush=True)
        if mocap_port is not None:
            mocap = MocapStream(mocap_port, mocap_rate_hz, [(n.cfg.name, n.true_pose) for n in nodes], clock)
            await mocap.start()
            print(f"mocap to udp://127.0.0.1:{mocap_port} at {mocap_rate_hz:g} Hz", file=out, flush=True)
        try:
            await hail_clock.wait_for(stop.wait(), duration_s)
        except TimeoutError:
            pass
        return 0
    finally:
        if mocap is not None:
            mocap.close()
        for node in nodes:
            node.close()
            s = node.link.stats
            print(f"crazyflie {node.cfg.index + 1}: sent {s.sent} (dropped {s.dropped_out}), "
                  f"received {s.received} (dropped {s.dropped_in}), log packets {node.log_packets}",
                  file=err, flush=True)
        for sig in handled:
            loop.remove_signal_handler(sig)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(argv)
        node_configs = configs(args)
    except SystemExit as exc:  # --help, or argparse's own usage error (already printed)
        return int(exc.code or 0)
    except UsageError as exc:
        print(f"hail: error: {exc}", file=sys.stderr)
        return 2
    return asyncio.run(serve(node_configs, args.duration, args.verbose, args.mocap_port, args.mocap_rate_hz))


if __name__ == "__main__":
    sys.exit(main())
