"""``hail emulate px4``: the command line, and the loop that serves every vehicle until SIGINT/SIGTERM.

Prints one line per vehicle once its socket is bound (system id, ports, origin),
then runs until interrupted (or ``--duration``); on exit it closes every socket
and prints each link's counters to stderr. Exit status: 0 after a clean stop,
1 when a socket (or the truth log) cannot be opened, 2 for bad options.

``--profile ideal`` (the default) flies exactly; ``--profile realistic`` is calibrated
on PX4 SITL (docs/px4-emulator.md). ``--gust`` pushes the true vehicles, ``--truth-log``
writes their true state.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import signal
import sys

from pymavlink.dialects.v20 import common as mav

from hail import clock as hail_clock
from hail.frames import Frame
from hail.types import Geodetic, Vec3

from .link import Faults
from .node import NodeConfig, VehicleNode
from .params import INT32, ParamTable
from .profile import PROFILES, by_name
from .telemetry import STREAM_NAMES
from .truthlog import TruthLog
from .vehicle import Gust

DEFAULT_ORIGIN = "47.397742,8.545594,488.0"  # PX4 SITL's default home (Zurich)


class UsageError(ValueError):
    pass


MAX_VALUE = 1e6  # no flag of the emulator means anything beyond this (s, m, Hz, m/s)
# parameters that are speeds must be > 0, these others >= 0; the rest (e.g. COM_DISARM_*: <= 0 is never) any finite
_POSITIVE_PARAMS = ("MPC_XY_CRUISE", "MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_TKO_SPEED",
                    "MPC_LAND_SPEED", "MPC_VEL_MANUAL")
_NON_NEGATIVE_PARAMS = ("MIS_TAKEOFF_ALT", "MPC_ACC_HOR", "MPC_XY_P", "MPC_Z_P", "MPC_TKO_RAMP_T", "COM_SPOOLUP_TIME",
                        "COM_OF_LOSS_T",
                        "COM_RC_LOSS_T", "RTL_RETURN_ALT")
MAX_GUST_M_S = 100.0


def _in_range(option: str, value: float, low: float, high: float = MAX_VALUE, low_open: bool = False) -> float:
    """``value`` if finite and in [low, high] (``(low, high]`` with ``low_open``), else a ``UsageError``."""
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


def parse_command_id(text: str, option: str = "--deny") -> int:
    """A MAV_CMD by number (``22``) or name (``MAV_CMD_NAV_TAKEOFF`` or ``NAV_TAKEOFF``)."""
    text = text.strip()
    if text.isdigit():
        return int(text)
    name = text.upper()
    name = name if name.startswith("MAV_CMD_") else f"MAV_CMD_{name}"
    value = getattr(mav, name, None)
    if not isinstance(value, int):
        raise UsageError(f"{option}: unknown command {text!r} (a MAV_CMD number or name)")
    return value


def _param_override(text: str, table: ParamTable) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    name = name.strip().upper()
    if not sep or table.lookup(name) is None:
        known = ", ".join(p.name for p in table)
        raise UsageError(f"--param: expected NAME=VALUE with NAME one of {known}, got {text!r}")
    try:
        number = float(value)
    except ValueError:
        raise UsageError(f"--param {name}: not a number: {value!r}") from None
    option = f"--param {name}"
    if name in _POSITIVE_PARAMS:
        return name, _in_range(option, number, 0.0, low_open=True)
    if name in _NON_NEGATIVE_PARAMS:
        return name, _in_range(option, number, 0.0)
    if table.lookup(name).type == INT32:
        _in_range(option, number, -(2**31), 2**31 - 1)
        if not number.is_integer():
            raise UsageError(f"{option} must be an integer, got {value!r}")
        return name, number
    return name, _in_range(option, number, -MAX_VALUE)


def _stream_rate(text: str) -> tuple[int, float]:
    name, sep, value = text.partition("=")
    name = name.strip().upper()
    if not sep or name not in STREAM_NAMES:
        raise UsageError(f"--stream: expected NAME=HZ with NAME one of {', '.join(STREAM_NAMES)}, got {text!r}")
    try:
        hz = float(value)
    except ValueError:
        raise UsageError(f"--stream {name}: not a number: {value!r}") from None
    _in_range(f"--stream {name}", hz, 0.0, 1000.0)
    return getattr(mav, f"MAVLINK_MSG_ID_{name}"), hz


def parse_gust(text: str) -> Gust:
    """``AT_S:VE,VN[,VU]:DURATION_S``: from AT_S s after start, for DURATION_S s, the air moves at (VE, VN, VU) m/s."""
    parts = text.split(":")
    if len(parts) != 3:
        raise UsageError(f"--gust: expected AT_S:VE,VN[,VU]:DURATION_S, got {text!r}")
    try:
        at_s, duration_s = float(parts[0]), float(parts[2])
    except ValueError:
        raise UsageError(f"--gust: AT_S and DURATION_S must be numbers, got {text!r}") from None
    _in_range("--gust AT_S", at_s, 0.0)
    _in_range("--gust DURATION_S", duration_s, 0.0, low_open=True)
    e, n, *u = (_in_range("--gust velocity", c, -MAX_GUST_M_S, MAX_GUST_M_S)
                for c in _floats(parts[1], (2, 3), "--gust velocity"))
    return Gust(at_s, Vec3(e, n, u[0] if u else 0.0), duration_s)


def check_truth_log(path: str | None) -> str | None:
    if path is None:
        return None
    if not path or path.endswith(os.sep) or os.path.isdir(path):
        raise UsageError(f"--truth-log: expected a file path, got {path!r}")
    folder = os.path.dirname(path) or "."
    if not os.path.isdir(folder):
        raise UsageError(f"--truth-log: no such directory: {folder!r}")
    return path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hail emulate px4",
        description="PX4-like MAVLink vehicles over UDP on 127.0.0.1, in real time (one process, N vehicles). "
                    "Vehicle i (system id i+1) sends to 127.0.0.1:BASE_PORT+i, like PX4 SITL to a ground "
                    "station or MAVSDK listening on udpin://127.0.0.1:BASE_PORT+i, and answers whoever last "
                    "sent to it.")
    p.add_argument("--count", type=int, default=1, help="number of vehicles (default 1)")
    p.add_argument("--base-port", type=int, default=14540, help="UDP port vehicle 0 sends to (default 14540)")
    p.add_argument("--shared-port", action="store_true",
                   help="every vehicle sends to BASE_PORT (one ground link for all, as vehicles on one "
                        "telemetry-radio network or behind one MAVLink router)")
    p.add_argument("--listen-base-port", type=int, default=0,
                   help="bind vehicle i to 127.0.0.1:PORT+i (default: any free port)")
    p.add_argument("--origin", default=DEFAULT_ORIGIN, help=f"LAT,LON,ALT_AMSL the layout is about "
                                                             f"(default {DEFAULT_ORIGIN})")
    p.add_argument("--spacing", type=float, default=5.0,
                   help="vehicle i boots i*SPACING metres east of the origin (default 5)")
    p.add_argument("--start", action="append", default=[], metavar="E,N[,U]",
                   help="boot position of the next vehicle in metres east/north of the origin (repeatable; "
                        "vehicles without one follow --spacing)")
    p.add_argument("--profile", choices=sorted(PROFILES), default="ideal",
                   help="ideal (default): exact position, instant arming, analytic motion, 20 Hz control. "
                        "realistic: calibrated on PX4 SITL: a wandering position estimate, a second-order "
                        "PX4-like cascade (overshoot, lag), a ramped takeoff, arming refused for 5-10 s after "
                        "boot, the EKF origin 1.0-1.6 m above --origin, PX4's offboard-loss fallbacks (Return "
                        "without RC), 50 Hz control and positions (seeded by --seed; docs/px4-emulator.md)")
    p.add_argument("--gust", action="append", default=[], metavar="AT_S:VE,VN[,VU]:DURATION_S",
                   help="from AT_S seconds after start, for DURATION_S seconds, push every TRUE vehicle in the air at "
                        "this extra ENU velocity in m/s, whatever its controller does (repeatable; gusts add up)")
    p.add_argument("--truth-log", default=None, metavar="PATH",
                   help="write the TRUE state of every vehicle at each control step as CSV (time_s, system_id, "
                        "x_m, y_m, z_m, vx_m_s, vy_m_s, vz_m_s in local ENU about --origin, then the estimate, "
                        "mode, armed, in_air, wind); flushed every second and on exit")
    p.add_argument("--rate-hz", type=float, default=None,
                   help="GLOBAL_POSITION_INT, LOCAL_POSITION_NED and ATTITUDE rate (default 20; realistic 50)")
    p.add_argument("--stream", action="append", default=[], metavar="NAME=HZ",
                   help="send this message at HZ (0: off) instead of its default rate (repeatable), as PX4's "
                        "'mavlink stream -s NAME -r HZ'")
    p.add_argument("--fix-delay", type=float, default=3.0, help="seconds until the GPS fix (default 3)")
    p.add_argument("--max-accel", type=float, default=3.0,
                   help="acceleration limit in m/s^2 (MPC_ACC_HOR; 0: speed changes are instant; default 3)")
    p.add_argument("--battery-drain", type=float, default=1.0 / 1500,
                   help="battery fraction used per second in the air (default 1/1500)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="start with this parameter value (repeatable), e.g. COM_DISARM_LAND=0.5")
    p.add_argument("--loss", type=float, default=0.0, help="drop this fraction of datagrams each way (seeded)")
    p.add_argument("--latency-ms", type=float, default=0.0, help="added one-way delay, each way (ms)")
    p.add_argument("--drop-link-after", type=float, default=None, metavar="S",
                   help="the link goes silent (both ways) S seconds after start")
    p.add_argument("--deny", action="append", default=[], metavar="COMMAND",
                   help="always answer this MAV_CMD (number or name) with DENIED (repeatable)")
    p.add_argument("--no-ack", action="append", default=[], metavar="COMMAND",
                   help="carry out this MAV_CMD but never acknowledge it, as if every ack were lost (repeatable)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the packet-loss draws and of the realistic profile's draws (boot delays, home "
                        "offset, estimate error; each vehicle its own stream; default 0)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("-v", "--verbose", action="store_true", help="print every STATUSTEXT the vehicles send")
    return p


def configs(args) -> list[NodeConfig]:
    """One NodeConfig per vehicle from the parsed options; ``UsageError`` names a bad one."""
    if not 1 <= args.count <= 250:
        raise UsageError(f"--count must be 1..250, got {args.count}")
    if not 1 <= args.base_port <= 65535 - args.count + 1:
        raise UsageError(f"--base-port must leave room for {args.count} ports, got {args.base_port}")
    if args.listen_base_port and not 1 <= args.listen_base_port <= 65535 - args.count + 1:
        raise UsageError(f"--listen-base-port must leave room for {args.count} ports, got {args.listen_base_port}")
    lat, lon, alt = _floats(args.origin, (3,), "--origin")
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise UsageError(f"--origin: latitude/longitude out of range: {args.origin}")
    _in_range("--origin altitude", alt, -1000.0, 10000.0)
    if len(args.start) > args.count:
        raise UsageError(f"--start given {len(args.start)} times for {args.count} vehicle(s)")
    _in_range("--spacing", args.spacing, -1000.0, 1000.0)
    profile = by_name(args.profile)
    rate_hz = profile.position_hz if args.rate_hz is None else args.rate_hz
    _in_range("--rate-hz", rate_hz, 0.0, 1000.0, low_open=True)
    gusts = tuple(parse_gust(g) for g in args.gust)
    check_truth_log(args.truth_log)
    _in_range("--fix-delay", args.fix_delay, 0.0, 3600.0)
    _in_range("--max-accel", args.max_accel, 0.0, 100.0)
    _in_range("--battery-drain", args.battery_drain, 0.0, 1.0)
    _in_range("--loss", args.loss, 0.0, 0.999)
    _in_range("--latency-ms", args.latency_ms, 0.0, 60_000.0)
    if args.drop_link_after is not None:
        _in_range("--drop-link-after", args.drop_link_after, 0.0)
    if args.duration is not None:
        _in_range("--duration", args.duration, 0.0, low_open=True)
    if not 0 <= args.seed < 2**32:
        raise UsageError(f"--seed must be in [0, 2**32), got {args.seed}")
    try:
        faults = Faults(args.loss, args.latency_ms / 1000.0, args.drop_link_after)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    deny = frozenset(parse_command_id(d) for d in args.deny)
    no_ack = frozenset(parse_command_id(c, "--no-ack") for c in args.no_ack)
    table = ParamTable()
    params = dict(_param_override(t, table) for t in args.param)
    params.setdefault("MPC_ACC_HOR", args.max_accel)
    rates = dict(_stream_rate(t) for t in args.stream)
    layout = Frame(Geodetic(lat, lon, alt))
    out = []
    for i in range(args.count):
        if i < len(args.start):
            e, n, *u = (_in_range("--start", c, -MAX_VALUE) for c in _floats(args.start[i], (2, 3), "--start"))
            start = Vec3(e, n, u[0] if u else 0.0)
        else:
            start = Vec3(i * args.spacing, 0.0, 0.0)
        out.append(NodeConfig(
            sysid=i + 1, origin=layout.to_geodetic(start),
            remote_port=args.base_port if args.shared_port else args.base_port + i,
            local_port=args.listen_base_port + i if args.listen_base_port else 0, position_hz=rate_hz,
            fix_delay_s=args.fix_delay, battery_drain_per_s=args.battery_drain, params=params, faults=faults,
            deny=deny, no_ack=no_ack, seed=args.seed, rates_hz=rates, profile=profile, gusts=gusts,
            layout_offset=start))
    return out


async def serve(node_configs: list[NodeConfig], duration_s: float | None = None, verbose: bool = False,
                out=sys.stdout, err=sys.stderr, truth_log_path: str | None = None) -> int:
    loop = asyncio.get_running_loop()
    t_boot = loop.time()

    def clock() -> float:
        return loop.time() - t_boot

    def log(text: str) -> None:
        print(text, file=out, flush=True)

    stop = asyncio.Event()
    handled = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
            handled.append(sig)
        except (NotImplementedError, RuntimeError):  # not the main thread, or no signals here
            pass
    nodes: list[VehicleNode] = []
    truth_log = None
    try:
        if truth_log_path is not None:
            try:
                truth_log = TruthLog(truth_log_path)
            except OSError as exc:
                print(f"hail: error: --truth-log: cannot write {truth_log_path}: {exc.strerror or exc}", file=err,
                      flush=True)
                return 1
        for cfg in node_configs:
            node = VehicleNode(cfg, clock, log if verbose else None, truth_log)
            try:
                host, port = await node.start()
            except OSError as exc:
                node.close()
                print(f"hail: error: vehicle {cfg.sysid}: cannot bind 127.0.0.1:{cfg.local_port}: "
                      f"{exc.strerror or exc}", file=err, flush=True)
                return 1
            nodes.append(node)
            o = cfg.origin
            print(f"px4 sysid {cfg.sysid}: udp {host}:{port} -> 127.0.0.1:{cfg.remote_port}, "
                  f"origin {o.lat_deg:.7f},{o.lon_deg:.7f},{o.alt_m:.2f}", file=out, flush=True)
        try:
            await hail_clock.wait_for(stop.wait(), duration_s)
        except asyncio.TimeoutError:
            pass
        return 0
    finally:
        for node in nodes:
            node.close()
            s = node.link.stats
            print(f"px4 sysid {node.sysid}: sent {s.sent} (dropped {s.dropped_out}), "
                  f"received {s.received} (dropped {s.dropped_in})", file=err, flush=True)
        if truth_log is not None:
            truth_log.close()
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
    return asyncio.run(serve(node_configs, args.duration, args.verbose, truth_log_path=args.truth_log))


if __name__ == "__main__":
    sys.exit(main())
