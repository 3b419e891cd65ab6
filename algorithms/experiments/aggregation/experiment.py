"""``hail experiment aggregation``: sweeps of aggregation-based data-ferrying runs on the paper's
rectangles, compared with Table IV's simulation and experiment columns.

Run i of a rectangle uses seed ``--seed + i``; its schedule's secret is derived from the sweep's base
secret and that seed (``scenarios.run_secret``), so runs differ and a sweep is reproducible. The base
secret comes from ``--secret-file`` or the variable HAIL_AGGREGATION_SECRET; without either, a public
one is used and the report says so (fine for a simulation, never for a flight). Runs go over processes
through the stigmergy experiment's pool (``--workers``). Bad options exit 2, a failed run exits 1.
"""

from __future__ import annotations

import argparse
import os
import sys

import hail

from hail_algorithms.aggregation import AggregationParams
from hail_algorithms.aggregation.secret import DEFAULT_ENV, SecretUnavailable, load_secret
from hail_algorithms.experiments.stigmergy.experiment import (
    MAX_SEED, Progress, RunFailed, Terminated, UsageError, _fail, _number, _Parser, bounded_int, sweep)

from . import report
from .presets import PRESET_NAMES, paper_constants, preset as get_preset
from .scenarios import CYCLES_PER_RUN, run_config, run_secret, scenario_config

PROG = "hail experiment aggregation"
LIMITS = {"runs": 100_000, "workers": 1024, "side": 50.0, "altitude": 50.0}
PUBLIC_BASE = b"hail experiment aggregation: public base secret (simulation only)"


def parse_size(text: str) -> tuple[float, float]:
    """``WxL`` in metres, e.g. ``2.5x1.5``."""
    parts = text.lower().replace(" ", "").split("x")
    try:
        w, l = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text[:40]}' is not a size WxL (e.g. 2.5x1.5)") from None
    for v in (w, l):
        if not 0 < v <= LIMITS["side"]:
            raise argparse.ArgumentTypeError(f"'{text[:40]}': each side must be in (0, {LIMITS['side']:g}] m")
    return w, l


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, allow_abbrev=False,
                description="Sweep the aggregation-based data-ferrying algorithm over seeds on a rectangle "
                            "and compare with the paper's Table IV.")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--size", type=parse_size, metavar="WxL", help="a rectangle of W x L metres")
    g.add_argument("--preset", choices=PRESET_NAMES + ("all",),
                   help="one of the paper's rectangles, or all four (default: all)")
    p.add_argument("--runs", type=bounded_int(LIMITS["runs"]), default=100, help="runs per rectangle (default 100)")
    p.add_argument("--seed", type=_number(int, 0, maximum=MAX_SEED - LIMITS["runs"]), default=1,
                   help="base seed: run i uses seed + i (default 1)")
    p.add_argument("--altitude", type=_number(float, 0, strict=True, maximum=LIMITS["altitude"]), default=1.5,
                   help="vertices this high above the user nodes, m (default 1.5)")
    p.add_argument("--workers", type=bounded_int(LIMITS["workers"]),
                   help=f"parallel processes (default all cores: {os.cpu_count()}); 1 runs in-process")
    p.add_argument("--secret-file", dest="secret_file", metavar="FILE",
                   help=f"the base secret of the schedules (else ${DEFAULT_ENV}, else a public one)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--plot", metavar="FILE.png", help="plot the four tracks of run 1 from above, per rectangle")
    return p


def base_secret(args) -> tuple[bytes, str]:
    if args.secret_file:
        return load_secret(args.secret_file), f"file {args.secret_file} (per run: HMAC of it and the seed)"
    if os.environ.get(DEFAULT_ENV):
        return load_secret(None, DEFAULT_ENV), f"variable {DEFAULT_ENV} (per run: HMAC of it and the seed)"
    return PUBLIC_BASE, "public (no --secret-file or $HAIL_AGGREGATION_SECRET): reproducible, not secret"


def run_kwargs(settings: dict, seed: int) -> dict:
    """One run's ``run_config`` arguments (the per-run secret among them: it goes to the environment)."""
    return {"size_m": settings["size_m"], "altitude_m": settings["altitude"], "seed": seed,
            "secret": run_secret(settings["base"], seed), "cycles": CYCLES_PER_RUN}


def rectangles(args) -> list[tuple[tuple[float, float], object]]:
    if args.size is not None:
        return [(args.size, None)]
    names = PRESET_NAMES if args.preset in (None, "all") else (args.preset,)
    return [(get_preset(n).size_m, get_preset(n)) for n in names]


def make_plot(path: str, jobs: list[tuple[tuple[float, float], dict]]) -> dict:
    from .plot import plot_tracks, tracks_of

    panels = [tracks_of(kwargs) + (size,) for size, kwargs in jobs]
    plot_tracks(path, panels)
    return {"file": str(path), "seed": jobs[0][1]["seed"]}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(argv)
    except UsageError as exc:
        return _fail(str(exc), 2)
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    try:
        base, source = base_secret(args)
    except SecretUnavailable as exc:
        return _fail(str(exc), 2)
    try:
        rects = rectangles(args)
        for size, _ in rects:  # refuse a rectangle the algorithm could not fly before any run
            hail.parse_config(scenario_config(size_m=size, altitude_m=args.altitude, seed=args.seed))
    except (ValueError, hail.ConfigError) as exc:
        return _fail(str(exc), 2)
    workers = args.workers or os.cpu_count() or 1
    rows, plot_info = [], None
    try:
        if args.plot:
            from hail_algorithms.experiments.stigmergy.plot import PlotUnavailable, require_matplotlib

            try:
                require_matplotlib()
            except PlotUnavailable as exc:
                return _fail(str(exc), 2)
            jobs = [(size, run_kwargs({"size_m": size, "altitude": args.altitude, "base": base}, args.seed))
                    for size, _ in rects]
            try:
                plot_info = make_plot(args.plot, jobs)
            except OSError as exc:
                return _fail(f"cannot write the plot {args.plot}: {exc.strerror or exc}", 2)
        for size, pre in rects:
            settings = {"size_m": size, "altitude": args.altitude, "base": base, "runs": args.runs,
                        "seed": args.seed}
            summaries = sweep(settings, workers, Progress(args.runs), kwargs_of=run_kwargs, build=run_config)
            rows.append(report.build_row(size, summaries, pre))
    except RunFailed as exc:
        return _fail(str(exc), 1)
    except Terminated:
        return _fail("terminated", 143)
    defaults = AggregationParams()
    parameters = {"runs": args.runs, "seed": args.seed, "altitude_m": args.altitude,
                  "workers": min(workers, args.runs), "cycles_per_run": CYCLES_PER_RUN,
                  **{k: getattr(defaults, k) for k in ("kappa_per_m2", "epsilon", "control_rate_hz",
                                                        "attraction_gain", "repulsion_gain", "max_speed_m_s",
                                                        "max_vertical_speed_m_s", "r_scale_min", "wait_min_s",
                                                        "wait_max_s")},
                  "ellipsoid_abc": list(defaults.ellipsoid_abc), "paper": paper_constants()}
    thresholds = {k: getattr(defaults, k) for k in ("exchange_range_m", "return_tolerance_m", "safety_distance_m")}
    rep = report.build(parameters, rows, source, FITTED, thresholds)
    rep["plot"] = plot_info
    if args.json:
        print(report.to_json(rep))
    else:
        print(report.table(rep))
        if plot_info:
            print(f"plot: {plot_info['file']} (tracks of run 1, seed {plot_info['seed']})")
    return 0


# The two open parameters fitted on the smallest rectangle's simulation column (see fit.py and
# docs/aggregation.md); their values are AggregationParams' defaults.
FITTED = {
    "parameters": ["attraction_gain", "return_tolerance_m"],
    "on": "1.25x0.75 simulation: RenTL, RetTL, RenTS, RetTS (least squares over their means)",
    "tied": {"repulsion_gain": "= attraction_gain"},
    "chosen": {"exchange_range_m": "just beyond the repulsion's reach (0.316 m from kappa and epsilon)",
               "max_speed_m_s": "2 m/s, a priori"},
}


if __name__ == "__main__":
    sys.exit(main())
