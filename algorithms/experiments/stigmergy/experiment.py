"""``hail experiment stigmergy``: sweeps of stigmergic data-ferrying runs, compared with the
analytical predictions and, for a preset, with the paper's Tables I and II.

Run i of a sweep uses seed ``--seed + i``; runs go over processes (``--workers``), each
returning its summary dict, so a sweep gives the same numbers with any number of workers.
Bad options exit 2 with one line ``hail: error: ...``; a failed run exits 1 naming its seed.
The work a sweep may ask for is bounded (``LIMITS``, and ``MAX_LEGS_PER_RUN`` user visits per run),
so that no option value makes it run out of memory or run for ever.
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import signal
import sys

from hail_algorithms.stigmergy.analysis import edge_lengths, predict

from . import executors, report
from .presets import PRESET_NAMES, SI_UNITS, preset as get_preset
from .profiles import PROFILES
from .scenarios import route_problem, scenario_config, square

PROG = "hail experiment stigmergy"

# Values used when neither a preset nor the command line gives one: the setting of Table I.
BASE = {"ferries": None, "s_min": None, "s_max": None, "decay": None, "side": 6.0, "polygon": None,
        "duration": 900.0, "runs": 100, "seed": 1, "profile": "ideal", "contact_range": None,
        "start": "perimeter", "near_m": None}
REQUIRED = ("ferries", "s_min", "s_max", "decay")  # without a preset
OPTION_OF = {"ferries": "--ferries", "s_min": "--s-min", "s_max": "--s-max", "decay": "--decay", "side": "--side",
             "polygon": "--polygon", "duration": "--duration", "runs": "--runs", "seed": "--seed",
             "profile": "--profile", "contact_range": "--contact-range", "start": "--start", "near_m": "--near-m"}


# Bounds on the options (a flag beyond one is a usage error, exit 2).
LIMITS = {"ferries": 100, "runs": 100_000, "workers": 1024, "side": 1e6, "coordinate": 1e6, "duration": 1e7,
          "speed": 1e6, "decay": 1e7, "contact_range": 1e6, "near_m": 1e6}
MIN_EDGE = 1e-3  # users closer than this are one user
MAX_LEGS_PER_RUN = 50_000  # ferries x duration x s_max / shortest edge: the user visits a run simulates (~10 s)
MAX_SEED = 2**63 - 1


class Terminated(BaseException):
    """SIGTERM reached the sweep: the workers are stopped, then the command exits 143."""


class UsageError(Exception):
    """Bad options: exit 2."""


class RunFailed(Exception):
    """One run of the sweep failed: exit 1."""

    def __init__(self, index: int, seed: int, detail: str):
        super().__init__(index, seed, detail)
        self.index, self.seed, self.detail = index, seed, detail

    def __str__(self) -> str:
        return f"run {self.index + 1} (seed {self.seed}) failed: {self.detail}"


# -- options -----------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise UsageError(message)


def _number(kind, minimum=None, strict=False, maximum=None):
    def parse(text: str):
        shown = text if len(text) <= 40 else f"{text[:30]}..."
        try:
            value = kind(text) if len(text) <= 100 else None  # int() of a huge string costs quadratic time
        except ValueError:
            value = None
        if value is None:
            raise argparse.ArgumentTypeError(f"'{shown}' is not a{'n integer' if kind is int else ' number'}")
        if isinstance(value, float) and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"'{shown}' is not a finite number")
        if minimum is not None and (value <= minimum if strict else value < minimum):
            raise argparse.ArgumentTypeError(f"{shown} must be {'>' if strict else '>='} {minimum:g}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"{shown} must be <= {maximum:g}")
        return value
    return parse


positive_float = _number(float, 0, strict=True)
positive_int = _number(int, 1)


def bounded_float(maximum: float):
    return _number(float, 0, strict=True, maximum=maximum)


def bounded_int(maximum: int):
    return _number(int, 1, maximum=maximum)


def parse_polygon(text: str) -> list[tuple[float, float]]:
    """``"x,y;x,y;..."``: at least three points of a convex polygon, traversed in the given order."""
    points = []
    for part in [p for p in text.replace(" ", "").split(";") if p]:
        xy = part.split(",")
        try:
            x, y = (float(c) for c in xy)
        except ValueError:
            raise argparse.ArgumentTypeError(f"'{part}' is not a point x,y (expected \"x,y;x,y;...\")") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise argparse.ArgumentTypeError(f"'{part[:40]}' is not a finite point")
        if max(abs(x), abs(y)) > LIMITS["coordinate"]:
            raise argparse.ArgumentTypeError(f"'{part[:40]}' is farther than {LIMITS['coordinate']:g} from the origin")
        points.append((x, y))
    if len(points) < 3:
        raise argparse.ArgumentTypeError(f"needs at least 3 points x,y;x,y;x,y (got {len(points)})")
    problem = route_problem(points)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    shortest = min(math.dist(points[i], points[(i + 1) % len(points)]) for i in range(len(points)))
    if shortest < MIN_EDGE:
        raise argparse.ArgumentTypeError(f"has an edge of {shortest:g} (expected every edge at least {MIN_EDGE:g})")
    return points


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, allow_abbrev=False,
                description="Sweep the stigmergic data-ferrying algorithm over seeds and compare with the "
                            "analytical predictions and (with --preset) the paper's Tables I and II.")
    p.add_argument("--preset", choices=PRESET_NAMES,
                   help="the paper's parameters for one table row; any option given explicitly overrides it")
    p.add_argument("--ferries", type=bounded_int(LIMITS["ferries"]), help="number of ferries N")
    p.add_argument("--s-min", dest="s_min", type=bounded_float(LIMITS["speed"]), help="minimum speed")
    p.add_argument("--s-max", dest="s_max", type=bounded_float(LIMITS["speed"]), help="maximum speed")
    p.add_argument("--decay", type=bounded_float(LIMITS["decay"]), metavar="T",
                   help="pheromone decay time T (steps or seconds)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--side", type=_number(float, MIN_EDGE, maximum=LIMITS["side"]), metavar="L",
                   help="users on a square of side L (default 6)")
    g.add_argument("--polygon", type=parse_polygon, metavar="\"x,y;x,y;...\"",
                   help="users on a convex polygon, traversed in the given order")
    p.add_argument("--duration", type=_number(float, 1, maximum=LIMITS["duration"]),
                   help="run length (steps or seconds; default 900)")
    p.add_argument("--runs", type=bounded_int(LIMITS["runs"]), help="number of runs (default 100)")
    p.add_argument("--seed", type=_number(int, 0, maximum=MAX_SEED - LIMITS["runs"]),
                   help="base seed: run i uses seed + i (default 1)")
    p.add_argument("--workers", type=bounded_int(LIMITS["workers"]),
                   help=f"parallel processes (default all cores: {os.cpu_count()}); 1 runs in-process")
    p.add_argument("--profile", choices=list(PROFILES), help="simulator fidelity profile (default ideal)")
    p.add_argument("--contact-range", dest="contact_range", type=bounded_float(LIMITS["contact_range"]),
                   help="radio range of a user (default: co-located contact)")
    p.add_argument("--start", choices=["perimeter", "near_user"],
                   help="ferries start uniformly on the route, or near user 1 (default perimeter)")
    p.add_argument("--near-m", dest="near_m", type=bounded_float(LIMITS["near_m"]),
                   help="with --start near_user: start within this distance before user 1")
    p.add_argument("--executor", metavar="process|dask://HOST:PORT",
                   help="where the runs go: worker processes here (default), or the Dask cluster whose "
                        "scheduler listens at HOST:PORT (docs/sweeps.md)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--plot", metavar="FILE.png",
                   help="plot the requested speed of every ferry over the first run")
    return p


def resolve(args: argparse.Namespace):
    """Settings from the base values, the preset, then the explicit options; and what was overridden."""
    settings = dict(BASE)
    pre = get_preset(args.preset) if args.preset else None
    if pre is not None:
        settings.update(pre.options)
    explicit = {k: getattr(args, k) for k in BASE if getattr(args, k, None) is not None}
    overridden = [OPTION_OF[k] for k in explicit if pre is not None and k in pre.options and explicit[k] !=
                  pre.options[k]]
    if "polygon" in explicit:
        settings["side"] = None
    if "side" in explicit:
        settings["polygon"] = None
    settings.update(explicit)
    missing = [OPTION_OF[k] for k in REQUIRED if settings[k] is None]
    if missing:
        raise UsageError(f"{', '.join(missing)} {'is' if len(missing) == 1 else 'are'} required (or give --preset: {', '.join(PRESET_NAMES)})")
    if settings["s_min"] > settings["s_max"]:
        raise UsageError(f"--s-min ({settings['s_min']:g}) must not exceed --s-max ({settings['s_max']:g})")
    if settings["near_m"] is not None and settings["start"] != "near_user":
        raise UsageError("--near-m applies only with --start near_user")
    if settings["polygon"] is None:
        settings["polygon"] = square(settings["side"])
    _bound_the_work(settings)
    return settings, pre, overridden


def _bound_the_work(settings: dict) -> None:
    """Refuse settings a run could not finish: a radio reaching two users at once, or too many visits."""
    polygon = settings["polygon"]
    shortest = min(math.dist(polygon[i], polygon[(i + 1) % len(polygon)]) for i in range(len(polygon)))
    contact = settings["contact_range"]
    if contact is not None and not contact < shortest / 2:
        raise UsageError(f"--contact-range ({contact:g}) must be below half the shortest edge ({shortest:g}): "
                         "a ferry would reach two users at once")
    legs = settings["ferries"] * settings["duration"] * settings["s_max"] / shortest
    if legs > MAX_LEGS_PER_RUN:
        raise UsageError(f"a run would simulate about {legs:.3g} user visits (--ferries x --duration x --s-max / "
                         f"shortest edge; at most {MAX_LEGS_PER_RUN:,}): shorten --duration or lengthen the edges")


def run_kwargs(settings: dict, seed: int) -> dict:
    """The ``scenario_config`` arguments of one run."""
    return {"polygon": settings["polygon"], "ferries": settings["ferries"], "s_min": settings["s_min"],
            "s_max": settings["s_max"], "decay_s": settings["decay"], "duration_s": settings["duration"],
            "seed": seed, "profile": settings["profile"], "contact_range_m": settings["contact_range"],
            "start": settings["start"], "near_m": settings["near_m"]}


# -- running -----------------------------------------------------------------------------


def simulate(kwargs: dict, build=None):
    """One run in this process; the full ``RunResult`` (its recorder holds every recorded variable).
    ``build`` makes the run's configuration from ``kwargs`` (default: this experiment's
    ``scenario_config``); another experiment passes its own, a module-level function, so that it
    reaches the worker processes."""
    import hail

    return hail.run(hail.parse_config((build or scenario_config)(**kwargs)), stop_on_signals=False)


def _failure(result) -> str | None:
    if result.stopped_by in ("interrupt", "operator"):  # Ctrl-C reached the run: stop the sweep
        raise KeyboardInterrupt
    if result.stopped_by == "error":
        return result.error or "the run stopped with an error"
    stopped = result.algorithm.get("stopped")
    if stopped:  # a ferry gave up before the end: the run measured fewer ferries than it says
        return "; ".join(f"{vid} stopped: {why}" for vid, why in stopped.items())
    if "summary_error" in result.algorithm:
        return f"its summary failed: {result.algorithm['summary_error']}"
    if not result.algorithm:
        return "the algorithm produced no summary"
    return None


def run_one(index: int, kwargs: dict, build=None) -> tuple[int, dict | None, str | None]:
    """One run (in a worker process or in-process): ``(index, summary, None)`` or ``(index, None, error)``."""
    try:
        result = simulate(kwargs) if build is None else simulate(kwargs, build)
    except Exception as exc:  # a configuration or SDK error: report it with the seed, never a traceback
        return index, None, f"{type(exc).__name__}: {exc}"
    problem = _failure(result)
    return (index, None, problem) if problem else (index, result.algorithm, None)


class Progress:
    """``runs done / total`` on stderr as runs complete, redrawn every ``every`` runs (no clock reads)."""

    def __init__(self, total: int, stream=None):
        self.total = total
        self.out = stream if stream is not None else sys.stderr
        self.enabled = total > 1
        self.tty = bool(getattr(self.out, "isatty", lambda: False)())
        self.every = max(1, total // (100 if self.tty else 10))
        self.done = 0

    def step(self) -> None:
        self.done += 1
        if not self.enabled or (self.done % self.every and self.done != self.total):
            return
        frac = self.done / self.total
        text = f"[{'#' * int(frac * 30):<30}] {self.done}/{self.total} runs"
        self.out.write(("\r" + text + ("\n" if self.done == self.total else "")) if self.tty else text + "\n")
        self.out.flush()


def sweep(settings: dict, workers: int, progress: Progress | None = None, *, kwargs_of=None,
          build=None, executor: str | None = None) -> list[dict]:
    """All runs, summaries in seed order. Raises ``RunFailed`` for the first failed run.

    ``kwargs_of(settings, seed)`` gives one run's arguments and ``build(**kwargs)`` its configuration
    (defaults: this experiment's ``run_kwargs`` and ``scenario_config``): the pool serves any experiment.
    ``executor``: None or ``"process"`` for ``workers`` processes here (1: in this process), or
    ``"dask://HOST:PORT"`` for the Dask cluster whose scheduler listens there."""
    runs, seed = settings["runs"], settings["seed"]
    jobs = [(i, (kwargs_of or run_kwargs)(settings, seed + i)) for i in range(runs)]
    summaries: list[dict | None] = [None] * runs
    progress = progress or Progress(runs)

    def take(index, summary, error):
        if error is not None:
            raise RunFailed(index, seed + index, error)
        summaries[index] = summary
        progress.step()

    workers = min(workers, runs)
    remote = executor not in (None, "process")
    if workers <= 1 and not remote:
        for i, kw in jobs:
            take(*run_one(i, kw, build))
        return summaries
    executors.check_executor(executor)
    _load_plugins(jobs[0][1], build)  # once, here: forked workers start with them, none imports them per run
    results = (executors.dask_results(jobs, executor, build) if remote
               else executors.local_results(jobs, workers, build, _worker_start))
    old_term = _raise_on_sigterm()
    try:
        for chunk in results:
            for result in chunk:
                take(*result)
    except (KeyboardInterrupt, RunFailed, Terminated, executors.ExecutorError):
        raise
    except Exception as exc:
        # the worker process itself died (BrokenProcessPool and friends), or the cluster failed a task
        done = [i for i, s in enumerate(summaries) if s is None]
        i = done[0] if done else 0
        raise RunFailed(i, seed + i, f"{type(exc).__name__}: {exc}") from exc
    finally:
        results.close()  # stops the workers when the sweep ends early
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    return summaries


def _load_plugins(kwargs: dict, build=None) -> None:
    """Import the driver and algorithm the runs use (validating one configuration loads them)."""
    import hail

    hail.parse_config((build or scenario_config)(**kwargs))


def _worker_start() -> None:
    # Ctrl-C is the parent's to handle: it stops the workers (a worker busy in a run would not see it soon)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler, inherited through fork
    # What the worker starts with (modules, plugins: all of it lives as long as the worker) is left out
    # of the garbage collector's passes, which would walk it again in every full collection of every
    # run. Only what exists now, for good: each run's own garbage is collected as ever. (Not in a
    # sweep's own process: frozen again at each sweep, cycles from before would never be collected.)
    gc.freeze()


def _raise_on_sigterm():
    """SIGTERM raises ``Terminated`` in the sweep, so its workers are stopped, not orphaned."""
    def terminated(signum, frame):
        raise Terminated
    try:
        return signal.signal(signal.SIGTERM, terminated)
    except ValueError:  # not the main thread: leave SIGTERM alone
        return None


def make_plot(settings: dict, path: str, units: dict) -> dict:
    """Run the first seed in-process and plot every ferry's requested speed over time."""
    from .plot import plot_speeds, speed_series

    kwargs = run_kwargs(settings, settings["seed"])
    result = simulate(kwargs)
    problem = _failure(result)
    if problem:
        raise RunFailed(0, settings["seed"], problem)
    series = speed_series(result, list(result.vehicles))
    n = settings["ferries"]
    s_star = (result.algorithm.get("predicted") or {}).get("final_speed")
    title = (f"Requested speed, {n} ferr{'y' if n == 1 else 'ies'}, "
             f"P = {sum(edge_lengths(settings['polygon'])):.6g} {units['length']}, seed {settings['seed']}")
    plot_speeds(path, series, result.run_time_s, units, title, s_star)
    return {"file": str(path), "seed": settings["seed"]}


# -- the command -------------------------------------------------------------------------


def _fail(message: str, code: int) -> int:
    message = " ".join(str(message).split())
    if len(message) > 300:  # an option's value can be huge
        message = f"{message[:270]}... ({len(message)} characters)"
    print(f"hail: error: {message}", file=sys.stderr)
    return code


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(argv)
    except UsageError as exc:
        return _fail(str(exc), 2)
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    try:
        settings, pre, overridden = resolve(args)
    except UsageError as exc:
        return _fail(str(exc), 2)
    except ValueError as exc:
        return _fail(str(exc), 2)
    units = pre.units if pre is not None else SI_UNITS
    workers = args.workers or os.cpu_count() or 1
    try:
        executors.check_executor(args.executor)
    except executors.ExecutorError as exc:
        return _fail(str(exc), 2)

    plot_info = None
    try:
        if args.plot:
            from .plot import PlotUnavailable, require_matplotlib

            try:
                require_matplotlib()
            except PlotUnavailable as exc:
                return _fail(str(exc), 2)
            try:
                plot_info = make_plot(settings, args.plot, units)
            except OSError as exc:
                return _fail(f"cannot write the plot {args.plot}: {exc.strerror or exc}", 2)
        summaries = sweep(settings, workers, executor=args.executor)
    except RunFailed as exc:
        return _fail(str(exc), 1)
    except executors.ExecutorError as exc:
        return _fail(str(exc), 2)
    except Terminated:
        return _fail("terminated", 143)

    polygon = [list(p) for p in settings["polygon"]]
    parameters = {
        "ferries": settings["ferries"], "s_min": settings["s_min"], "s_max": settings["s_max"],
        "decay": settings["decay"], "side": settings["side"], "polygon": polygon,
        "perimeter": sum(edge_lengths(settings["polygon"])), "duration": settings["duration"],
        "runs": settings["runs"], "seed": settings["seed"], "profile": settings["profile"],
        "contact_range": settings["contact_range"], "start": settings["start"], "near_m": settings["near_m"],
    }
    predicted = summaries[0].get("predicted") or predict(settings["polygon"], settings["ferries"], settings["s_min"],
                                                         settings["s_max"], settings["decay"]).as_dict()
    rep = report.build(parameters, units, summaries, predicted, pre, overridden)
    rep["workers"] = min(workers, settings["runs"])
    if args.executor not in (None, "process"):
        rep["executor"] = args.executor
    rep["plot"] = plot_info
    if args.json:
        print(report.to_json(rep))
    else:
        print(report.table(rep, pre))
        if plot_info:
            print(f"plot: {plot_info['file']} (requested speeds, run 1, seed {plot_info['seed']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
