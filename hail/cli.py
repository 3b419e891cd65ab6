"""The ``hail`` command: run (``--gui``), gui, replay, validate, drivers.

Bad input exits non-zero with a one-line error (no traceback): 2 for a bad
configuration or usage, 1 for a failed run, 130 after an interrupt. A configuration
with several errors gets one line for each, from ``validate`` and ``run`` alike.
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import datetime
from pathlib import Path

from . import registry
from .config import errors_of, load_config
from .errors import ConfigError, HailError
from .runlog import new_run_folder


def _fail(message: str, code: int) -> int:
    print(f"hail: error: {message}", file=sys.stderr)
    return code


MAX_ERROR_LINES = 50  # a configuration with more errors gets a count of the rest
MAX_LINE_CHARS = 400  # values in errors are cut already; this bounds keys and rules too


def _one_line(text: str) -> str:
    text = " ".join(text.split())  # a key or value may hold newlines
    return text if len(text) <= MAX_LINE_CHARS else f"{text[:MAX_LINE_CHARS - 30]}... ({len(text)} characters)"


def _fail_config(exc: ConfigError) -> int:
    """Every error of a configuration, one line each (key path, bad value, what was expected)."""
    errors = errors_of(exc)
    for err in errors[:MAX_ERROR_LINES]:
        _fail(_one_line(str(err)), 2)
    if len(errors) > MAX_ERROR_LINES:
        _fail(f"... and {len(errors) - MAX_ERROR_LINES} more errors", 2)
    return 2


def _overrides(args) -> dict:
    out = {}
    if getattr(args, "duration", None) is not None:
        out["run.duration_s"] = args.duration
    if getattr(args, "seed", None) is not None:
        out["run.seed"] = args.seed
    if getattr(args, "driver", None):
        out["defaults.driver"] = args.driver
    return out


def cmd_validate(args) -> int:
    cfg = load_config(args.config, _overrides(args))
    drivers = sorted({cfg.driver_of(v) for v in cfg.vehicles})
    print(f"{args.config}: valid ({len(cfg.vehicles)} vehicle(s) on {', '.join(drivers)}, "
          f"algorithm {cfg.algorithm.name}, {cfg.run.duration_s:g} s)")
    return 0


def cmd_drivers(args) -> int:
    rows = []
    for name in registry.names(registry.DRIVERS):
        try:
            cls = registry.load_driver(name)
        except ConfigError as exc:
            rows.append((name, "unavailable", str(exc).split(": ", 1)[-1]))
            continue
        caps = ",".join(sorted(cls.capabilities))
        clock = "virtual" if cls.virtual else "real-time"
        rows.append((name, f"{clock}; {caps}", cls.summary))
    width = max(len(r[0]) for r in rows) if rows else 4
    for name, caps, summary in rows:
        print(f"{name:<{width}}  {caps}\n{'':<{width}}  {summary}")
    return 0


def _print_summary(result, cfg) -> None:
    speedup = result.run_time_s / result.wall_time_s if result.wall_time_s > 0 else float("inf")
    print(f"run: {cfg.algorithm.name} on {len(cfg.vehicles)} vehicle(s), stopped by {result.stopped_by}, "
          f"{result.run_time_s:.1f} s {result.clock} time in {result.wall_time_s:.2f} s wall "
          f"(x{speedup:,.0f})")
    for vid, s in result.vehicles.items():
        pos = "(" + ", ".join(f"{c:.1f}" for c in s["position"]) + ")" if s["position"] else "-"
        print(f"  {vid}: {s['accepted']} commands accepted, {s['rejected']} rejected, final position {pos} m")
    for key, value in result.algorithm.items():
        if isinstance(value, list) and len(value) > 8:
            value = f"[{len(value)} values]"
        print(f"  {key}: {json.dumps(value) if isinstance(value, (dict, list)) else value}")
    if result.log_dir:
        print(f"  log: {result.log_dir}")
    if result.error:
        print(f"  error: {result.error}")


def cmd_run(args) -> int:
    from .console import OperatorConsole, TerminalReporter
    from .runner import run

    cfg = load_config(args.config, _overrides(args))
    if args.log_format:
        cfg = cfg.model_copy(update={"run": cfg.run.model_copy(
            update={"log": cfg.run.log.model_copy(update={"format": args.log_format if "," not in args.log_format
                                                          else args.log_format.split(",")})})})
    log_dir = args.log_dir
    if log_dir == "":
        raise ConfigError("--log-dir", "is empty", "", "a folder (or --no-log for no log)")
    if log_dir is None and not args.no_log:
        if cfg.run.log.dir:
            log_dir = cfg.run.log.dir
        else:  # a folder of its own, even for runs of one config started in the same second
            stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
            log_dir = str(new_run_folder(Path("runs") / f"{Path(args.config).stem}-{stamp}"))
    if args.no_log:
        cfg = cfg.model_copy(update={"run": cfg.run.model_copy(update={"log": cfg.run.log.model_copy(
            update={"dir": None})})})
    reporter = None if args.quiet or not cfg.run.progress else TerminalReporter()
    console = OperatorConsole() if (cfg.run.autonomy == "manual" or sys.stdin.isatty()) else None
    the_run, rate = cfg, None
    if getattr(args, "gui", False) or getattr(args, "foxglove", False):
        the_run, console, rate = _watched(args, cfg, console)
    result = run(the_run, log_dir=log_dir, reporter=reporter, console=console, rate=rate)
    _print_summary(result, cfg)
    if result.stopped_by == "interrupt":
        return 130
    return 1 if result.stopped_by == "error" or result.error else 0  # a lost log file fails the run too


def _watched(args, cfg, console):
    """A run someone watches: the GUI and/or the Foxglove server as operator surfaces of the run,
    and a virtual-time run paced to the wall clock at ``--rate``."""
    from .assembly import build_run
    from .console import Consoles
    from .runner import uses_virtual_time

    if args.rate is not None and not (args.rate > 0 and args.rate < 1e6):
        raise ConfigError("--rate", "must be a positive number of run seconds per wall second", args.rate,
                          "e.g. 1 (the wall clock) or 10 (ten times faster)")
    rate = (args.rate or 1.0) if uses_virtual_time(cfg) else None
    the_run = build_run(cfg)
    surfaces = [console]
    if args.gui:
        from .gui.server import live_gui

        gui = live_gui(the_run, config_name=Path(args.config).name, host=args.gui_host, port=args.gui_port,
                       rate=rate)
        gui.announce()
        surfaces.append(gui)
    if args.foxglove:
        from .foxglove_out import FoxgloveLive

        fox = FoxgloveLive(the_run, port=args.foxglove_port, rate=rate)
        fox.announce()
        surfaces.append(fox)
    return the_run, Consoles(*surfaces), rate


def cmd_replay(args) -> int:
    from .replay import replay

    return replay(args.run_dir, host=args.gui_host, port=args.gui_port, speed=args.speed,
                  play=not args.paused)


def _add_gui_options(r, gui_flag: bool) -> None:
    from .gui import DEFAULT_PORT

    if gui_flag:
        r.add_argument("--gui", action="store_true",
                       help="serve a web page to watch and command the run (docs/gui.md)")
    r.add_argument("--gui-host", default="127.0.0.1",
                   help="address the GUI listens on (default 127.0.0.1; any other needs the printed token)")
    r.add_argument("--gui-port", type=int, default=DEFAULT_PORT,
                   help=f"GUI port (default {DEFAULT_PORT}; a taken port falls back to the next free one)")


def _plugin_command(group: str, key: str):
    """``hail experiment NAME ...`` / ``hail emulate NAME ...``: hand the rest of the line to the plugin's main."""

    def run(args) -> int:
        return int(registry.load(group, args.name, key)(args.args) or 0)

    return run


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's usage and error, with a flag's value cut to one short line
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {_one_line(message)}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hail", description="Run swarm algorithms on simulated and real vehicles.")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run the algorithm a configuration names")
    g = sub.add_parser("gui", help="hail run CONFIG --gui")
    for parser in (r, g):
        parser.add_argument("config", help="YAML configuration file")
        parser.add_argument("--log-dir", help="folder for the run log (default runs/<config>-<time>)")
        parser.add_argument("--log-format", choices=["jsonl", "csv", "mcap", "jsonl,mcap", "csv,mcap"],
                            help="override run.log.format (mcap: one MCAP file in Foxglove's schemas, docs/gui.md)")
        parser.add_argument("--no-log", action="store_true", help="write no run log")
        parser.add_argument("--duration", type=float, help="override run.duration_s")
        parser.add_argument("--seed", type=int, help="override run.seed")
        parser.add_argument("--driver", help="override defaults.driver for vehicles that name none")
        parser.add_argument("-q", "--quiet", action="store_true", help="no progress display")
        _add_gui_options(parser, parser is r)
        parser.add_argument("--rate", type=float, default=None,
                            help="with --gui or --foxglove, a simulated run goes RATE x the wall clock (default 1)")
        parser.add_argument("--foxglove", action="store_true",
                            help="serve the live run to the Foxglove app (its WebSocket server, docs/gui.md)")
        parser.add_argument("--foxglove-port", type=int, default=8765, help="Foxglove server port (default 8765)")
    r.set_defaults(fn=cmd_run)
    g.set_defaults(fn=cmd_run, gui=True)

    rp = sub.add_parser("replay", help="play a run log back in the GUI page")
    rp.add_argument("run_dir", help="a run's log folder (runs/<config>-<time>)")
    _add_gui_options(rp, False)
    rp.add_argument("--speed", type=float, default=1.0, help="playback speed (default 1)")
    rp.add_argument("--paused", action="store_true", help="start paused")
    rp.set_defaults(fn=cmd_replay)

    v = sub.add_parser("validate", help="check a configuration and exit")
    v.add_argument("config")
    v.set_defaults(fn=cmd_validate)

    e = sub.add_parser("experiment", help="run a registered experiment (e.g. stigmergy); NAME --help for its options",
                       add_help=False)
    e.add_argument("name", help=f"experiment name ({', '.join(registry.names(registry.EXPERIMENTS)) or 'none'})")
    e.add_argument("args", nargs=argparse.REMAINDER, help="the experiment's own options")
    e.set_defaults(fn=_plugin_command(registry.EXPERIMENTS, "experiment"))

    m = sub.add_parser("emulate", help="run a registered vehicle emulator (e.g. px4); NAME --help for its options",
                       add_help=False)
    m.add_argument("name", help=f"emulator name ({', '.join(registry.names(registry.EMULATORS)) or 'none'})")
    m.add_argument("args", nargs=argparse.REMAINDER, help="the emulator's own options")
    m.set_defaults(fn=_plugin_command(registry.EMULATORS, "emulator"))

    d = sub.add_parser("drivers", help="list installed drivers and what they support")
    d.set_defaults(fn=cmd_drivers)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except ConfigError as exc:
        return _fail_config(exc)
    except HailError as exc:
        return _fail(str(exc), 1)
    except KeyboardInterrupt:
        return _fail("interrupted", 130)
    except BrokenPipeError:  # output piped into head and friends
        return 0


if __name__ == "__main__":
    sys.exit(main())
