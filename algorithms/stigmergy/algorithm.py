"""``Stigmergy``: the stigmergic data-ferrying algorithm as a HAIL algorithm."""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, model_validator

from hail import Algorithm, AlgorithmContext, clock, geometry, together
from hail.config import MAX_COORD_M, MAX_DURATION_S, MAX_WAIT_S

from . import metrics
from .analysis import predict
from .datastore import DeliveryLog
from .nodes import Ferry, UserNode


class StigmergyParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    s_min: float = Field(gt=0, allow_inf_nan=False)  # m/s (units per step in the paper's simulation)
    s_max: float = Field(gt=0, allow_inf_nan=False)
    decay_s: float = Field(gt=0, le=MAX_DURATION_S)  # T: pheromone decays from 1 to 0 in this time
    # every user generates a packet this often (at most 1000 a second: the logs hold them all)
    packet_period_s: float = Field(default=1.0, ge=1e-3, le=MAX_DURATION_S)
    initial_speeds: list[float] | None = None  # per ferry; None: uniform in [s_min, s_max]
    tail_fraction: float = Field(default=0.1, gt=0, le=1)  # "final" values over this end of the run
    convergence_tolerance_s: float = Field(default=1.0, gt=0, le=MAX_DURATION_S)  # service-time rule (1 s in the flights)
    speed_tolerance: float | None = Field(default=None, ge=0, allow_inf_nan=False)  # speed-convergence band (default 2% of s_max - s_min)
    arrival_tolerance_m: float | None = Field(default=None, gt=0, allow_inf_nan=False)  # horizontal; default: the radio range
    vertical_tolerance_m: float = Field(default=0.5, gt=0, le=MAX_COORD_M)  # arrival, in altitude (GPS wanders)
    leg_timeout_s: float = Field(default=3600.0, gt=0, le=MAX_WAIT_S)
    exchange_timeout_s: float = Field(default=30.0, gt=0, le=MAX_WAIT_S)
    exchange_retry_s: float = Field(default=1.0, gt=0, le=MAX_WAIT_S)  # a lost visit is retried (after the association delay)
    gate_retry_s: float = Field(default=1.0, gt=0, le=MAX_WAIT_S)  # a leg refused while Autonomy Mode still reads on: retry after

    @model_validator(mode="after")
    def _order(self):
        if self.s_min > self.s_max:
            raise ValueError("s_min must not exceed s_max")
        if self.initial_speeds is not None and not all(self.s_min <= s <= self.s_max for s in self.initial_speeds):
            raise ValueError(f"initial_speeds must lie in [s_min, s_max] ({self.s_min:g} to {self.s_max:g})")
        return self

    @model_validator(mode="after")
    def _fits_the_world(self, info: ValidationInfo):
        """What the run would refuse or never finish on: checked against the configuration."""
        cfg = (info.context or {}).get("config")
        if cfg is None:
            return self
        limits = cfg.world.limits
        if self.s_max > limits.max_speed_m_s and not limits.clip:
            raise ValueError(f"s_max ({self.s_max:g}) is above world.limits.max_speed_m_s ({limits.max_speed_m_s:g})")
        users = [tuple(node.position[:2]) for node in cfg.ground_nodes]
        if len(users) < 3:
            raise ValueError(f"stigmergy needs ground_nodes, the users' polygon: at least three (got {len(users)})")
        problem = geometry.polygon_problem(users)
        if problem:
            raise ValueError(f"the ground_nodes, in order, must form a simple polygon: it {problem}")
        if self.initial_speeds is not None and len(self.initial_speeds) != len(cfg.vehicles):
            raise ValueError(f"initial_speeds has {len(self.initial_speeds)} entries for {len(cfg.vehicles)} vehicles")
        # A radio that reaches two users at once, or an arrival tolerance that spans a whole edge,
        # would let a ferry visit users without moving: the run would never advance its clock.
        shortest_m = min(math.dist(users[i], users[(i + 1) % len(users)]) for i in range(len(users)))
        range_m = cfg.world.comms.range_m
        if not range_m < shortest_m / 2:
            raise ValueError(f"world.comms.range_m ({range_m:g}) must be below half the shortest distance between "
                             f"successive ground_nodes ({shortest_m:g} m)")
        if self.arrival_tolerance_m is not None and not self.arrival_tolerance_m < shortest_m / 2:
            raise ValueError(f"arrival_tolerance_m ({self.arrival_tolerance_m:g}) must be below half the shortest "
                             f"distance between successive ground_nodes ({shortest_m:g} m)")
        return self


def first_user(polygon, xy) -> int:
    """The user a ferry at ``xy`` heads for: the end of the route edge it is on (nearest edge)."""
    n = len(polygon)
    best = None
    for i in range(n):
        a, b = polygon[i], polygon[(i + 1) % n]
        dx, dy = b[0] - a[0], b[1] - a[1]
        length2 = dx * dx + dy * dy
        t = 0.0 if length2 == 0 else max(0.0, min(1.0, ((xy[0] - a[0]) * dx + (xy[1] - a[1]) * dy) / length2))
        d = math.hypot(a[0] + t * dx - xy[0], a[1] + t * dy - xy[1])
        key = (round(d, 9), math.dist(b, xy))  # tie (at a vertex): the edge ending there
        if best is None or key < best[0]:
            best = (key, (i + 1) % n)
    return best[1]


class Stigmergy(Algorithm):
    Params = StigmergyParams

    def __init__(self, params: StigmergyParams):
        super().__init__(params)
        self.ferries: list[Ferry] = []
        self.users: list[UserNode] = []
        self.log = DeliveryLog()
        self.polygon: list[tuple[float, float]] = []
        self.end_positions: list[float] = []
        self.duration_s = 0.0

    async def run(self, ctx: AlgorithmContext) -> None:
        p = self.params
        if len(ctx.ground_nodes) < 3:
            raise ValueError("stigmergy needs at least three ground nodes (the polygon of users)")
        if ctx.comms is None:
            raise ValueError("stigmergy needs a radio medium (world.comms)")
        self.duration_s = ctx.duration_s
        self.polygon = [tuple(node.position[:2]) for node in ctx.ground_nodes]
        route = [(node.id, tuple(node.position[:2])) for node in ctx.ground_nodes]
        n = len(route)
        self.users = [UserNode(i, n, p.decay_s, p.packet_period_s, self.log) for i in range(n)]
        speeds = p.initial_speeds or [float(ctx.rng.uniform(p.s_min, p.s_max)) for _ in ctx.agents]
        if len(speeds) != len(ctx.agents):
            raise ValueError(f"initial_speeds has {len(speeds)} entries for {len(ctx.agents)} ferries")
        tolerance_m = p.arrival_tolerance_m or ctx.comms.range_m
        self.ferries = [
            Ferry(agent, ctx.radio(agent.id), route, first_user(self.polygon, agent.state.position[:2]),
                  speed, p, ctx.recorder, tolerance_m)
            for agent, speed in zip(ctx.agents, speeds)
        ]
        try:
            await together([(f"stigmergy-{uid}", user.run(ctx.radio(uid)))
                                for user, (uid, _) in zip(self.users, route)]
                               + [(f"stigmergy-{f.agent.id}", self._ferry(f)) for f in self.ferries])
        finally:
            # The run's end: where the ferries are now, before the runner holds them.
            self.end_positions = [metrics.route_position(self.polygon, f.next_user, f.agent.state.position[:2])
                                  for f in self.ferries]
            self.duration_s = clock.now()

    async def _ferry(self, ferry: Ferry) -> None:
        await ferry.run()
        if all(f.failure is not None for f in self.ferries):
            raise ferry.failure  # no ferry left flying: the run ends with the last one's failure

    def prediction(self):
        p = self.params
        return predict(self.polygon, len(self.ferries), p.s_min, p.s_max, p.decay_s)

    def summary(self) -> dict:
        if not self.ferries:
            return {}
        p = self.params
        end = self.duration_s
        start = end * (1 - p.tail_fraction)
        final_speeds = [f.speeds[-1][1] for f in self.ferries if f.speeds]  # none: never had Autonomy Mode
        service = [iv for u in self.users for t, iv in metrics.service_intervals(u.visits) if t >= start]
        if not service:  # fewer visits than the tail holds: take each user's last interval
            service = [ivs[-1][1] for u in self.users if (ivs := metrics.service_intervals(u.visits))]
        diss = metrics.dissemination_times(self.log, len(self.users), p.packet_period_s, start, end)
        gaps = metrics.separations(self.polygon, self.end_positions)
        band = p.speed_tolerance if p.speed_tolerance is not None else 0.02 * (p.s_max - p.s_min)
        return {
            "ferries": len(self.ferries),
            "final_speed": sum(final_speeds) / len(final_speeds) if final_speeds else None,
            "final_speeds": final_speeds,
            "separation": min(gaps) if gaps else None,
            "service_time": sum(service) / len(service) if service else None,
            "dissemination_time": float(diss.mean()) if len(diss) else None,
            "dissemination_times": diss.tolist(),
            "convergence_time": metrics.service_convergence_time([u.visits for u in self.users], len(self.ferries),
                                                                 p.convergence_tolerance_s),
            "speed_convergence_time": metrics.speed_convergence_time([f.speeds for f in self.ferries], band),
            "contacts": sum(len(f.contacts) for f in self.ferries),
            "predicted": self.prediction().as_dict(),
            **self._interruptions(),
        }

    def _interruptions(self) -> dict:
        """Gate closures ridden out and ferries stopped, only when there were any."""
        out = {}
        pauses = {f.agent.id: len(f.pauses) for f in self.ferries if f.pauses}
        if pauses:
            out["pauses"] = pauses
        stopped = {f.agent.id: str(f.failure) for f in self.ferries if f.failure is not None}
        if stopped:
            out["stopped"] = stopped
        return out
