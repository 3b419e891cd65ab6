"""``hail.run(config)``: connect the vehicles, launch, run the algorithm for the
configured duration, and always end with every vehicle holding (or landing),
every driver closed and the log flushed, whether the run finished, failed or
was interrupted.

The loop follows the drivers: virtual time when every vehicle's driver is
virtual (sim, mock), the ordinary real-time loop otherwise.
"""

from __future__ import annotations

import asyncio
import signal
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from . import clock, registry
from .algorithm import AlgorithmContext
from .config import Config, load_config
from .driver import RunContext, VehicleSpec
from .errors import ConfigError, HailError
from .recorder import Recorder
from .runlog import RunLog
from .swarm import Swarm
from .types import Vec3
from .vehicle import Vehicle
from .vloop import VirtualTimeLoop
from .world import bounds_of, frame_of, medium_of

STOP_TIMEOUT_S = 10.0  # bound on the final hold/land so a dead link cannot hang shutdown
LAND_TIMEOUT_S = 120.0  # with on_stop: land, how long to wait for touchdown before closing the links


class Reporter(Protocol):
    """What the runner tells a display (the CLI's terminal reporter implements it)."""

    def started(self, swarm: Swarm, virtual: bool, duration_s: float) -> None: ...
    def tick(self, now_s: float, swarm: Swarm, force: bool = False) -> None: ...
    def finished(self) -> None: ...


@dataclass
class RunResult:
    stopped_by: str  # "duration", "algorithm", "operator", "interrupt", "error"
    clock: str  # "virtual" or "real"
    run_time_s: float  # on the run's clock
    wall_time_s: float
    # repr=False: summaries can be large, and asyncio reprs the finished main task (and so this result)
    # whenever the runner restores its Ctrl-C handler
    vehicles: dict[str, dict] = field(default_factory=dict, repr=False)
    algorithm: dict = field(default_factory=dict, repr=False)
    log_dir: str | None = None
    error: str | None = None
    recorder: Recorder | None = field(default=None, repr=False)


def uses_virtual_time(cfg: Config) -> bool:
    virtual = all(getattr(registry.load_driver(cfg.driver_of(v)), "virtual", False) for v in cfg.vehicles)
    if cfg.run.clock == "virtual" and not virtual:
        raise ConfigError("run.clock", "virtual time needs every driver to be virtual", "virtual",
                          "'auto' or 'real' with real-time drivers")
    return virtual if cfg.run.clock == "auto" else cfg.run.clock == "virtual"


def run(config: Config | str | Path, *, log_dir: str | Path | None = None, reporter: Reporter | None = None,
        console: Any = None, stop_on_signals: bool = True) -> RunResult:
    """Run a configuration to the end on the loop its drivers need. Ctrl-C and SIGTERM stop it
    cleanly (``stop_on_signals``; a sweep of many short runs turns it off and handles Ctrl-C itself)."""
    cfg = load_config(config) if isinstance(config, (str, Path)) else config
    virtual = uses_virtual_time(cfg)
    factory = VirtualTimeLoop if virtual else asyncio.new_event_loop
    with asyncio.Runner(loop_factory=factory) as runner:
        return runner.run(run_async(cfg, log_dir=log_dir, reporter=reporter, console=console,
                                    stop_on_signals=stop_on_signals))


def _install_stop_signals(task: asyncio.Task) -> list[int]:
    loop = asyncio.get_running_loop()
    installed = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, task.cancel)
            installed.append(sig)
        except (NotImplementedError, RuntimeError, ValueError):
            pass  # not the main thread, or no signal support
    return installed


async def run_async(cfg: Config, *, log_dir: str | Path | None = None, reporter: Reporter | None = None,
                    console: Any = None, stop_on_signals: bool = True) -> RunResult:
    loop = asyncio.get_running_loop()
    virtual = bool(getattr(loop, "virtual", False))
    wall0 = time.perf_counter()
    clock.set_epoch()
    frame = frame_of(cfg)
    bounds = bounds_of(cfg, frame)
    folder = log_dir or cfg.run.log.dir
    log = RunLog(folder, cfg.run.log.format, cfg.run.log.states) if folder else None
    sink = log.write if log else None
    recorder = Recorder(sink)
    context = RunContext(frame=frame, seed=cfg.run.seed)

    vehicles = []
    for i, vc in enumerate(cfg.vehicles):
        cls = registry.load_driver(cfg.driver_of(vc), f"vehicles[{i}].driver")
        spec = VehicleSpec(vc.id, cfg.driver_of(vc), vc.address, Vec3(*vc.start) if vc.start else None,
                           cfg.options_of(vc))
        vehicles.append(Vehicle(cls(spec, context), frame, bounds, cfg.world.readiness.max_telemetry_age_s, sink))
    swarm = Swarm(vehicles)
    algo_cls = registry.load_algorithm(cfg.algorithm.name)
    params_model = getattr(algo_cls, "Params", None)
    params = params_model.model_validate(cfg.algorithm.params) if params_model else dict(cfg.algorithm.params)
    algorithm = algo_cls(params)
    rng = np.random.default_rng(cfg.run.seed)
    ctx = AlgorithmContext(swarm.agents, tuple(cfg.ground_nodes), frame, bounds, recorder, rng,
                           cfg.run.duration_s, params, medium_of(cfg, swarm, rng))

    result = RunResult("error", "virtual" if virtual else "real", 0.0, 0.0, recorder=recorder,
                       log_dir=str(folder) if folder else None)
    main = asyncio.current_task()
    signals = _install_stop_signals(main) if main is not None and stop_on_signals else []
    algo_task: asyncio.Task | None = None
    side_tasks: list[asyncio.Task] = []
    try:
        await swarm.connect(cfg.run.connect_timeout_s)
        if reporter is not None:
            reporter.started(swarm, virtual, cfg.run.duration_s)
            side_tasks.append(loop.create_task(_report(reporter, swarm, cfg.run.duration_s, virtual)))
        if console is not None:
            console.attach(swarm, cfg, stop=main.cancel if main is not None else None)
        if cfg.run.autonomy == "when_ready":
            launch = cfg.run.launch
            await swarm.launch(launch.altitude_m, launch.separation_m, launch.stagger_s, launch.highest_first,
                               launch.timeout_s, launch.tolerance_m)
        algo_task = loop.create_task(algorithm.run(ctx), name="hail-algorithm")
        remaining_s = max(0.0, cfg.run.duration_s - clock.now())
        done, _ = await asyncio.wait({algo_task}, timeout=remaining_s)
        if done:
            algo_task.result()  # re-raise an algorithm failure
            result.stopped_by = "algorithm"
        else:
            result.stopped_by = "duration"
    except asyncio.CancelledError:
        result.stopped_by = "operator" if getattr(console, "stop_requested", False) else "interrupt"
        if main is not None:
            main.uncancel()
    except HailError as exc:
        result.stopped_by = "error"
        result.error = str(exc)
    except Exception as exc:  # an algorithm bug: still stop the vehicles, close and flush, and report it
        result.stopped_by = "error"
        where = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        result.error = f"{type(exc).__name__}: {exc}" + (f" ({where.filename}:{where.lineno})" if where else "")
    finally:
        for sig in signals:
            loop.remove_signal_handler(sig)
        if console is not None:
            console.detach()
        if algo_task is not None and not algo_task.done():
            algo_task.cancel()
            await asyncio.gather(algo_task, return_exceptions=True)
        result.run_time_s = clock.now()
        await _stop_all(swarm, cfg.run.on_stop)
        for t in side_tasks:
            t.cancel()
        await asyncio.gather(*side_tasks, return_exceptions=True)
        if reporter is not None:
            reporter.tick(clock.now(), swarm, force=True)
            reporter.finished()
        await swarm.close()
        await context.close_shared()
        result.algorithm = _safe_summary(algorithm)
        result.vehicles = {v.id: _vehicle_summary(v) for v in swarm}
        if log is not None:
            log.close()
        result.wall_time_s = time.perf_counter() - wall0
    return result


async def _stop_all(swarm: Swarm, on_stop: str) -> None:
    for v in swarm:
        v.set_autonomy(False)
    try:
        async with clock.timeout(STOP_TIMEOUT_S):
            outcomes = await (swarm.land() if on_stop == "land" else swarm.hold())
    except TimeoutError:
        return
    if on_stop == "land":
        # Accepted is not landed: wait (bounded) for touchdown, so the vehicles end on the ground.
        await asyncio.gather(*(_touchdown(v) for v, out in zip(swarm, outcomes) if not isinstance(out, BaseException)))


async def _touchdown(v: Vehicle) -> None:
    try:
        await v.wait_until(lambda s: not s.in_air, LAND_TIMEOUT_S)
    except (TimeoutError, HailError):
        pass


def _safe_summary(algorithm) -> dict:
    try:
        return dict(algorithm.summary() or {})
    except Exception as exc:  # a summary bug must not lose the run's result
        return {"summary_error": repr(exc)}


def _vehicle_summary(v: Vehicle) -> dict:
    tel = v._tel
    return {"accepted": v.counts["accepted"], "rejected": v.counts["rejected"],
            "position": [round(c, 3) for c in tel.position] if tel else None,
            "in_air": tel.in_air if tel else None}


async def _report(reporter: Reporter, swarm: Swarm, duration_s: float, virtual: bool) -> None:
    period_s = duration_s / 200 if virtual else 1.0
    while True:
        reporter.tick(clock.now(), swarm)
        await asyncio.sleep(period_s)
