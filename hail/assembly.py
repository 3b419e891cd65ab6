"""``build_run(config)``: everything a run is made of, before it starts.

A ``Run`` holds the swarm (one ``Vehicle`` per configured vehicle, its driver
created but not connected), the algorithm and the context it will see, and the
run's one event stream that the run log, the terminal reporter, the benchmarks,
the GUI and the swarm bus follow. ``hail.run`` / ``run_async`` execute one, once: its
drivers are closed at the end.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any


from . import registry
from .algorithm import Algorithm, AlgorithmContext
from .bounds import Bounds
from .config import Config, load_config
from .driver import RunContext, VehicleSpec
from .events import EventStream
from .frames import Frame
from .recorder import Recorder
from .safety_monitor import SafetySettings
from .seeding import generator
from .swarm import Swarm
from .types import Vec3
from .vehicle import Vehicle
from .world import bounds_of, frame_of, medium_of


@dataclass
class Run:
    config: Config
    frame: Frame
    bounds: Bounds
    events: EventStream
    swarm: Swarm
    drivers: RunContext  # what the run's drivers share (the sim world, a MAVSDK link, a radio dongle)
    algorithm: Algorithm
    context: AlgorithmContext
    recorder: Recorder
    params: Any


def build_run(config: Config | str | Path) -> Run:
    cfg = load_config(config) if isinstance(config, (str, Path)) else config
    frame = frame_of(cfg)
    bounds = bounds_of(cfg, frame)
    events = EventStream()
    recorder = Recorder(events)
    drivers = RunContext(frame=frame, seed=cfg.run.seed)
    safety = SafetySettings(**cfg.world.safety.model_dump())
    vehicles = []
    for i, vc in enumerate(cfg.vehicles):
        cls = registry.load_driver(cfg.driver_of(vc), f"vehicles[{i}].driver")
        spec = VehicleSpec(vc.id, cfg.driver_of(vc), vc.address, Vec3(*vc.start) if vc.start else None,
                           cfg.options_of(vc))
        vehicles.append(Vehicle(cls(spec, drivers), frame, bounds, cfg.world.readiness.max_telemetry_age_s, events,
                                readiness_hold_off_s=cfg.world.readiness.hold_off_s, safety=safety))
    swarm = Swarm(vehicles)
    algo_cls = registry.load_algorithm(cfg.algorithm.name)
    params_model = getattr(algo_cls, "Params", None)
    params = params_model.model_validate(cfg.algorithm.params) if params_model else dict(cfg.algorithm.params)
    algorithm = algo_cls(params)
    rng = generator(cfg.run.seed)  # np.random.default_rng's stream; its state kept from the scenario's
    context = AlgorithmContext(swarm.agents, tuple(cfg.ground_nodes), frame, bounds, recorder, rng,
                               cfg.run.duration_s, params, medium_of(cfg, swarm, rng, events))
    return Run(cfg, frame, bounds, events, swarm, drivers, algorithm, context, recorder, params)
