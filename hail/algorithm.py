"""What an algorithm is: a class with ``Params`` (optional pydantic model) and ``async run(ctx)``.

It sees the mobility agents, the world and a recorder; it reads time only
through ``hail.clock``. It may return a summary dict, or run until the run's
duration ends (the runner then cancels it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .agent import MobilityAgent
from .bounds import Bounds
from .comms import Medium, Radio
from .errors import ConfigError
from .frames import Frame
from .recorder import Recorder


@dataclass
class AlgorithmContext:
    agents: tuple[MobilityAgent, ...]
    ground_nodes: tuple  # hail.config.GroundNodeConfig items
    frame: Frame
    bounds: Bounds
    recorder: Recorder
    rng: np.random.Generator
    duration_s: float
    params: Any
    comms: Medium | None = None  # radios for ground nodes and vehicles; node programs use ``radio(id)``

    def agent(self, vehicle_id: str) -> MobilityAgent:
        for a in self.agents:
            if a.id == vehicle_id:
                return a
        raise KeyError(vehicle_id)

    def radio(self, node_id: str) -> Radio:
        """The radio of a ground node or vehicle: how a node program reaches the medium."""
        if self.comms is None:
            raise ConfigError("world.comms", "this run has no radio medium")
        return self.comms.radio(node_id)


class Algorithm:
    #: pydantic model validating ``algorithm.params`` (None: params passed as a dict)
    Params: ClassVar[type | None] = None

    def __init__(self, params: Any = None):
        self.params = params

    async def run(self, ctx: AlgorithmContext) -> dict | None:
        raise NotImplementedError

    def summary(self) -> dict:
        """Figures for the end-of-run summary (called after ``run`` ends or is cancelled)."""
        return {}
