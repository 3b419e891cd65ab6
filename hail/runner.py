"""``hail.run(config)``: connect the vehicles, launch, run the algorithm for the
configured duration, and always end with every vehicle holding (or landing),
every driver closed and the log flushed, whether the run finished, failed or
was interrupted.

The loop follows the drivers: virtual time when every vehicle's driver is
virtual (sim, mock), the ordinary real-time loop otherwise. An unpaced virtual-time
run in the main thread runs on a loop kept from the last run and reset to time 0
(``hail.vloop.run_reusing``): a sweep of many short runs builds one loop, not one a run.
"""

from __future__ import annotations

import asyncio
import signal
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from . import clock, collector, registry
from .assembly import Run, build_run
from .config import Config, load_config
from .errors import ConfigError, HailError
from .recorder import Recorder
from .runlog import RunLog, open_run_log
from .swarm import Swarm
from .vehicle import Vehicle
from .vloop import VirtualTimeLoop, run_reusing

STOP_TIMEOUT_S = 10.0  # bound on the final hold/land so a dead link cannot hang shutdown
LAND_TIMEOUT_S = 120.0  # with on_stop: land, how long to wait for touchdown before closing the links


class Reporter(Protocol):
    """What the runner tells a display (the CLI's terminal reporter implements it)."""

    def started(self, run: Run, virtual: bool) -> None: ...
    def tick(self, now_s: float, force: bool = False) -> None: ...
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


def run(config: Config | Run | str | Path, *, log_dir: str | Path | None = None, reporter: Reporter | None = None,
        console: Any = None, stop_on_signals: bool = True, rate: float | None = None) -> RunResult:
    """Run a configuration (or a ``Run`` from ``build_run``) to the end on the loop its drivers need.
    Ctrl-C and SIGTERM stop it cleanly (``stop_on_signals``; a sweep of many short runs turns it
    off and handles Ctrl-C itself). ``rate``: a virtual-time run paced to ``rate`` x the wall clock
    (someone is watching); real-time runs ignore it."""
    if isinstance(config, (str, Path)):
        config = load_config(config)
    virtual = uses_virtual_time(config.config if isinstance(config, Run) else config)
    main = run_async(config, log_dir=log_dir, reporter=reporter, console=console, stop_on_signals=stop_on_signals)
    if virtual and rate is None:  # a sweep's many short runs: one loop, reset between them
        return run_reusing(main)
    factory = (lambda: VirtualTimeLoop(rate=rate)) if virtual else asyncio.new_event_loop
    with asyncio.Runner(loop_factory=factory) as runner:
        return runner.run(main)


class _StopSignals:
    """Ctrl-C and SIGTERM cancel the run's task, and remember that they did: only that
    cancellation ends the run as an interrupt; any other propagates to the caller. The handlers
    stay through the stop phase: a signal then escalates, ending the wait for the final hold or
    touchdown (the vehicles have their last command) so the links and the log are closed now."""

    def __init__(self, task: asyncio.Task | None, install: bool):
        self.task = task
        self.received = False
        self.cancels = 0  # cancellations of ``task`` made here, each to be uncancelled
        self.stop_phase: asyncio.Task | None = None
        self._installed: list[int] = []
        if task is None or not install:
            return
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, self.stop)
                self._installed.append(sig)
            except (NotImplementedError, RuntimeError, ValueError):
                pass  # not the main thread, or no signal support

    def stop(self) -> None:
        if self.stop_phase is not None:
            self.stop_phase.cancel()  # escalate: stop waiting for the vehicles
            return
        self.received = True
        if self.task is not None and not self.task.done():
            self.task.cancel()
            self.cancels += 1

    def uncancel(self) -> None:
        while self.cancels and self.task is not None and self.task.cancelling():
            self.task.uncancel()
            self.cancels -= 1

    def remove(self) -> None:
        loop = asyncio.get_running_loop()
        for sig in self._installed:
            loop.remove_signal_handler(sig)
        self._installed.clear()


async def run_async(config: Config | Run, *, log_dir: str | Path | None = None, reporter: Reporter | None = None,
                    console: Any = None, stop_on_signals: bool = True) -> RunResult:
    """Execute a run. Ends with every vehicle holding (or landing), every driver closed, the log
    flushed and no task of the run left. A cancellation from outside (a caller's timeout) does
    the same, then propagates."""
    loop = asyncio.get_running_loop()
    virtual = bool(getattr(loop, "virtual", False))
    wall0 = time.perf_counter()
    clock.set_epoch()
    the_run = config if isinstance(config, Run) else build_run(config)
    cfg, swarm, algorithm = the_run.config, the_run.swarm, the_run.algorithm
    folder = log_dir or cfg.run.log.dir
    log = open_run_log(folder, cfg.run.log.format, cfg.run.log.states) if folder else None
    stop_logging = the_run.events.listen(log.write) if log else None
    if log is not None:  # the map a replay shows (hail replay)
        _write_scene(folder, the_run, log)

    result = RunResult("error", "virtual" if virtual else "real", 0.0, 0.0, recorder=the_run.recorder,
                       log_dir=str(folder) if folder else None)
    main = asyncio.current_task()
    stops = _StopSignals(main, stop_on_signals)
    algo_task: asyncio.Task | None = None
    side_tasks: list[asyncio.Task] = []
    cancelled_from_outside = False
    restore_collector = None
    try:
        restore_collector = collector.tune_for_run()
        await swarm.connect(cfg.run.connect_timeout_s)
        for v in swarm:  # bounds on telemetry from the first sample of the run (the launch included)
            if v.safety_monitor is not None:
                v.safety_monitor.start()
        if reporter is not None:
            reporter.started(the_run, virtual)
            side_tasks.append(loop.create_task(_report(reporter, cfg.run.duration_s, virtual),
                                               name="hail-reporter"))
        if console is not None:
            console.attach(swarm, cfg, stop=stops.stop)
        if cfg.run.autonomy == "when_ready":
            launch = cfg.run.launch
            await swarm.launch(launch.altitude_m, launch.separation_m, launch.stagger_s, launch.highest_first,
                               launch.timeout_s, launch.tolerance_m, arm_timeout_s=launch.arm_timeout_s)
        algo_task = loop.create_task(algorithm.run(the_run.context), name="hail-algorithm")
        remaining_s = max(0.0, cfg.run.duration_s - clock.now())
        done, _ = await asyncio.wait({algo_task}, timeout=remaining_s)
        if done:
            algo_task.result()  # re-raise an algorithm failure
            result.stopped_by = "algorithm"
        else:
            result.stopped_by = "duration"
    except asyncio.CancelledError:
        if stops.received:
            result.stopped_by = "operator" if getattr(console, "stop_requested", False) else "interrupt"
            stops.uncancel()
        else:
            cancelled_from_outside = True
            result.stopped_by = "cancelled"
    except HailError as exc:
        result.stopped_by = "error"
        result.error = str(exc)
    except Exception as exc:  # an algorithm bug: still stop the vehicles, close and flush, and report it
        result.stopped_by = "error"
        where = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        result.error = f"{type(exc).__name__}: {exc}" + (f" ({where.filename}:{where.lineno})" if where else "")
    finally:
        try:
            if console is not None:
                await console.detach()
            if algo_task is not None and not algo_task.done():
                algo_task.cancel()
                await asyncio.gather(algo_task, return_exceptions=True)
            result.run_time_s = clock.now()
            # From here a signal cancels only the stop phase, never this task: the close below always runs.
            stops.stop_phase = loop.create_task(_stop_all(swarm, cfg.run.on_stop), name="hail-stop")
            try:
                await asyncio.wait({stops.stop_phase})
            except asyncio.CancelledError:  # from outside: still end the stop phase's task
                stops.stop_phase.cancel()
                await asyncio.gather(stops.stop_phase, return_exceptions=True)
                raise
            stops.uncancel()  # a signal that landed just before the stop phase began
            for t in side_tasks:
                t.cancel()
            await asyncio.gather(*side_tasks, return_exceptions=True)
            if reporter is not None:
                reporter.tick(clock.now(), force=True)
                reporter.finished()
            await swarm.close()
            await the_run.drivers.close_shared()
        finally:
            if restore_collector is not None:
                restore_collector()
            stops.remove()
            the_run.events.close()
            result.algorithm = _safe_summary(algorithm)
            result.vehicles = {v.id: _vehicle_summary(v) for v in swarm}
            if log is not None:
                stop_logging()
                log.close()
                if log.error and not result.error:  # the run went on; the user must still learn of it
                    result.error = f"run log: {log.error}"
            result.wall_time_s = time.perf_counter() - wall0
    if cancelled_from_outside:
        raise asyncio.CancelledError
    return result


async def _stop_all(swarm: Swarm, on_stop: str) -> None:
    # The run's last command is the stop's: no recovery may follow it.
    await asyncio.gather(*(v.safety_monitor.stop() for v in swarm if v.safety_monitor is not None))
    for v in swarm:  # no hold of the gate's own: the hold or land below is the vehicle's next command
        v.end_autonomy("the run is stopping")
    try:
        async with clock.timeout(STOP_TIMEOUT_S):
            outcomes = await (swarm.land() if on_stop == "land" else swarm.hold())
    except TimeoutError:
        return
    if on_stop == "land":
        # Accepted is not landed: wait (bounded) for touchdown, so the vehicles end on the ground.
        await asyncio.gather(*(_touchdown(v) for v, out in zip(swarm, outcomes)
                               if not isinstance(out, BaseException)))


async def _touchdown(v: Vehicle) -> None:
    try:
        await v.wait_until(lambda s: not s.in_air, LAND_TIMEOUT_S)
    except (TimeoutError, HailError):
        pass


def _write_scene(folder, the_run: Run, log) -> None:
    from .gui.scene import scene_of, write_scene

    scene = scene_of(the_run)
    try:
        write_scene(folder, scene)
    except OSError:
        pass  # the log itself reports an unwritable folder
    if hasattr(log, "scene"):  # an MCAP log holds it too
        log.scene(scene)


def _safe_summary(algorithm) -> dict:
    try:
        return dict(algorithm.summary() or {})
    except Exception as exc:  # a summary bug must not lose the run's result
        return {"summary_error": repr(exc)}


def _vehicle_summary(v: Vehicle) -> dict:
    tel = v.telemetry
    return {"accepted": v.counts["accepted"], "rejected": v.counts["rejected"], "cancelled": v.counts["cancelled"],
            "position": [round(c, 3) for c in tel.position] if tel else None,
            "in_air": tel.in_air if tel else None}


async def _report(reporter: Reporter, duration_s: float, virtual: bool) -> None:
    period_s = duration_s / 200 if virtual else 1.0
    while True:
        reporter.tick(clock.now())
        await asyncio.sleep(period_s)
