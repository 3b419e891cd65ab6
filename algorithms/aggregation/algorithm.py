"""``Aggregation``: aggregation-based data ferrying (section IV of the paper) as a HAIL algorithm.

Vehicle i is assigned to ground node i and held at its vertex (``altitude_m`` above it) by the attractive
field; pairs on adjacent vertices meet in turn at points of the edge's ellipsoid that a keyed schedule
picks, swap their data and go back. See ``docs/aggregation.md`` for the equations and the chosen gains.
"""

from __future__ import annotations

import asyncio
import math

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, model_validator

from hail import Algorithm, AlgorithmContext, clock, geometry
from hail.config import MAX_COORD_M, MAX_WAIT_S

from ..stigmergy.datastore import DeliveryLog
from . import field, metrics
from .node import DATA, DATA_REPLY, SwarmNode, point_of
from .schedule import Schedule, extremes
from .secret import DEFAULT_ENV, SecretUnavailable, load_secret
from .tracker import Tracker
from .watch import SafetyWatch


class AggregationParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    # the paper's constants
    kappa_per_m2: float = Field(default=0.001, gt=0, allow_inf_nan=False)  # eq. (5)
    epsilon: float = Field(default=0.0001, gt=0, lt=0.5)  # eqs. (6), (7)
    ellipsoid_abc: tuple[float, float, float] = (1.0, 0.5, 0.2)  # eq. (9)
    control_rate_hz: float = Field(default=10.0, gt=0, le=1000)
    altitude_m: float = Field(default=1.5, gt=0, le=MAX_COORD_M)  # vertices above their user nodes
    # the open parameters (docs/aggregation.md): the field's gains and the speed bounds
    attraction_gain: float = Field(default=440.0, gt=0, allow_inf_nan=False)  # m^2/s per unit gradient
    repulsion_gain: float = Field(default=440.0, ge=0, allow_inf_nan=False)
    max_speed_m_s: float = Field(default=2.0, gt=0, allow_inf_nan=False)
    max_vertical_speed_m_s: float = Field(default=1.0, gt=0, allow_inf_nan=False)
    # the thresholds
    exchange_range_m: float = Field(default=0.35, gt=0, le=MAX_COORD_M)  # met: the pair this close
    return_tolerance_m: float = Field(default=0.035, gt=0, le=MAX_COORD_M)  # back: this near the vertex
    safety_distance_m: float = Field(default=0.25, gt=0, le=MAX_COORD_M)  # never closer (measured)
    rendezvous_timeout_s: float = Field(default=60.0, gt=0, le=MAX_WAIT_S)  # a cycle ends after this anyway
    exchange_wait_s: float = Field(default=0.05, gt=0, le=MAX_WAIT_S)  # one data request's wait
    # the schedule
    secret_file: str | None = Field(default=None, min_length=1)  # else the variable secret_env
    secret_env: str = Field(default=DEFAULT_ENV, min_length=1)
    r_scale_min: float = Field(default=0.5, gt=0, le=1)  # r = scale x half the edge, scale in [min, 1]
    wait_min_s: float = Field(default=0.0, ge=0, le=MAX_WAIT_S)
    wait_max_s: float = Field(default=1.0, ge=0, le=MAX_WAIT_S)
    rendezvous: int | None = Field(default=None, ge=1, le=100_000)  # cycles, then hold (None: until the run ends)
    packet_period_s: float = Field(default=0.1, ge=1e-3, le=3600)  # every user generates a packet this often

    @model_validator(mode="after")
    def _consistent(self):
        if self.wait_min_s > self.wait_max_s:
            raise ValueError("wait_min_s must not exceed wait_max_s")
        near = field.near_cutoff_m(self.kappa_per_m2, self.epsilon)
        if not self.safety_distance_m < near < self.exchange_range_m:
            raise ValueError(f"expected safety_distance_m ({self.safety_distance_m:g}) < the repulsion's reach "
                             f"({near:.3g} m, from kappa and epsilon) < exchange_range_m "
                             f"({self.exchange_range_m:g}): the pair must be able to meet, and stay apart")
        return self

    @model_validator(mode="after")
    def _fits_the_world(self, info: ValidationInfo):
        cfg = (info.context or {}).get("config")
        if cfg is None:
            return self
        limits = cfg.world.limits
        if self.max_speed_m_s > limits.max_speed_m_s and not limits.clip:
            raise ValueError(f"max_speed_m_s ({self.max_speed_m_s:g}) is above world.limits.max_speed_m_s "
                             f"({limits.max_speed_m_s:g})")
        if self.max_vertical_speed_m_s > limits.max_vertical_speed_m_s and not limits.clip:
            raise ValueError(f"max_vertical_speed_m_s ({self.max_vertical_speed_m_s:g}) is above "
                             f"world.limits.max_vertical_speed_m_s ({limits.max_vertical_speed_m_s:g})")
        users = [tuple(node.position) for node in cfg.ground_nodes]
        if len(users) < 3:
            raise ValueError(f"aggregation needs ground_nodes, the users' polygon: at least three (got {len(users)})")
        if len(cfg.vehicles) != len(users):
            raise ValueError(f"aggregation assigns one vehicle to each ground node: {len(cfg.vehicles)} vehicles "
                             f"for {len(users)} ground_nodes")
        problem = geometry.polygon_problem([u[:2] for u in users])
        if problem:
            raise ValueError(f"the ground_nodes, in order, must form a simple polygon: it {problem}")
        vertices = vertices_of(users, self.altitude_m)
        shortest = min(math.dist(vertices[i], vertices[(i + 1) % len(vertices)]) for i in range(len(vertices)))
        longest = max(math.dist(vertices[i], vertices[(i + 1) % len(vertices)]) for i in range(len(vertices)))
        far = field.far_cutoff_m(self.kappa_per_m2, self.epsilon)
        if not longest < far:
            raise ValueError(f"the longest edge ({longest:g} m) must be shorter than the attraction's reach "
                             f"({far:.3g} m, from kappa and epsilon): a meeting point at the far vertex would not "
                             "attract")
        if not 2 * self.exchange_range_m < shortest:
            raise ValueError(f"exchange_range_m ({self.exchange_range_m:g}) must be below half the shortest edge "
                             f"({shortest:g} m): a pair would count as met at its vertices")
        if cfg.world.comms.range_m < self.exchange_range_m:
            raise ValueError(f"world.comms.range_m ({cfg.world.comms.range_m:g}) is below exchange_range_m "
                             f"({self.exchange_range_m:g}): a pair in exchange range could not hear each other")
        fence = cfg.world.geofence
        if fence is not None and fence.frame == "local":
            from hail.bounds import Geofence

            gf = Geofence([tuple(p) for p in fence.polygon], fence.altitude_min_m, fence.altitude_max_m)
            n = len(vertices)
            for i in range(n):
                a, b = vertices[i], vertices[(i + 1) % n]
                out = [p for p in extremes(a, b, math.dist(a, b) / 2, self.ellipsoid_abc) + [a]
                       if not gf.contains(p)]
                if out:
                    p = out[0]
                    raise ValueError(f"the rendezvous ellipsoid of edge {i} reaches ({p[0]:.2f}, {p[1]:.2f}, "
                                     f"{p[2]:.2f}), outside world.geofence: enlarge the fence")
        return self


def vertices_of(users, altitude_m: float) -> list[tuple[float, float, float]]:
    return [(float(u[0]), float(u[1]), float(u[2]) + altitude_m) for u in users]


class Aggregation(Algorithm):
    Params = AggregationParams

    def __init__(self, params: AggregationParams):
        super().__init__(params)
        self.nodes: list[SwarmNode] = []
        self.vertices: list[tuple[float, float, float]] = []
        self.log = DeliveryLog()
        self.watch: SafetyWatch | None = None
        self.medium = None
        self.secret_source = ""

    def schedule(self, secret: bytes) -> Schedule:
        p = self.params
        return Schedule(secret, len(self.vertices), p.r_scale_min, p.wait_min_s, p.wait_max_s)

    async def run(self, ctx: AlgorithmContext) -> None:
        p = self.params
        if len(ctx.ground_nodes) < 3 or len(ctx.ground_nodes) != len(ctx.agents):
            raise ValueError("aggregation needs one vehicle per ground node, at least three")
        if ctx.comms is None:
            raise ValueError("aggregation needs a radio medium (world.comms) for its data exchanges")
        self.medium = ctx.comms
        self.vertices = vertices_of([tuple(n.position) for n in ctx.ground_nodes], p.altitude_m)
        try:
            secret = load_secret(p.secret_file, p.secret_env)
        except SecretUnavailable as exc:
            raise ValueError(str(exc)) from None
        self.secret_source = f"file {p.secret_file}" if p.secret_file else f"environment variable {p.secret_env}"
        agents = list(ctx.agents)
        # Every vehicle derives its own schedule and runs its own tracker: nothing is shared but the secret.
        self.nodes = [
            SwarmNode(i, agent, ctx.radio(agent.id), agents,
                      Tracker(self.schedule(secret), self.vertices, p.exchange_range_m, p.return_tolerance_m,
                              p.rendezvous_timeout_s, p.rendezvous),
                      p, ctx.recorder, self.log)
            for i, agent in enumerate(agents)
        ]
        del secret
        self.watch = SafetyWatch(agents, ctx.bounds.geofence, 1.0 / p.control_rate_hz)
        async with asyncio.TaskGroup() as group:
            background = [group.create_task(n.answer(), name=f"aggregation-radio-{n.agent.id}") for n in self.nodes]
            background.append(group.create_task(self.watch.run(), name="aggregation-watch"))
            try:
                await asyncio.gather(*(group.create_task(n.run(), name=f"aggregation-{n.agent.id}")
                                       for n in self.nodes))
                if all(n.failure is not None for n in self.nodes):
                    raise self.nodes[0].failure
            finally:
                for task in background:
                    task.cancel()

    # -- the summary -----------------------------------------------------------------------

    def rows(self) -> list[dict]:
        if not self.nodes:
            return []
        kinds = metrics.edge_kinds(self.vertices)
        cycles = self.nodes[0].tracker.cycles
        rows = metrics.cycle_rows(cycles, [n.exchanged for n in self.nodes], kinds)
        points = {c.index: point_of(c, self.vertices, self.params.ellipsoid_abc) for c in cycles}
        for row in rows:
            row["meeting_point"] = list(points[row["index"]])
        return rows

    def messages(self) -> dict:
        data = sum(n.sent[DATA] for n in self.nodes)
        replies = sum(n.sent[DATA_REPLY] for n in self.nodes)
        total = getattr(self.medium, "sent", None)  # what the medium carried, whoever sent it
        return {"data": data, "data_reply": replies, "medium_total": total,
                "coordination": None if total is None else total - data - replies}

    def summary(self) -> dict:
        if not self.nodes:
            return {}
        p = self.params
        rows = self.rows()
        diss = metrics.disseminations(rows, self.log, len(self.vertices), p.packet_period_s)
        w = self.watch
        out = {
            **metrics.table_times(rows, diss),
            "cycles": rows,
            "disseminations": diss,
            "min_separation_m": w.min_separation_m if w and math.isfinite(w.min_separation_m) else None,
            "closest": list(w.closest) if w and w.closest else None,
            "safety_distance_m": p.safety_distance_m,
            "outside_fence_samples": w.outside_fence if w else None,
            "max_commanded_speed_m_s": max(n.max_speed_m_s for n in self.nodes),
            "commands": sum(n.commands for n in self.nodes),
            "rejected_commands": sum(sum(n.rejections.values()) for n in self.nodes),
            "messages": self.messages(),
            "timeouts": sum(r["timed_out"] for r in rows),
            "trackers_agree": _same_cycles(self.nodes),
            "secret_source": self.secret_source,
        }
        pauses = {n.agent.id: len(n.pauses) for n in self.nodes if n.pauses}
        if pauses:
            out["pauses"] = pauses
        stopped = {n.agent.id: str(n.failure) for n in self.nodes if n.failure is not None}
        if stopped:
            out["stopped"] = stopped
        return out


def _same_cycles(nodes) -> bool:
    """Whether every vehicle's tracker saw the same cycles at the same ticks."""
    def key(node):
        return [(c.index, c.pair, c.start_s, c.met_s, c.end_s) for c in node.tracker.cycles]
    first = key(nodes[0])
    return all(key(n) == first for n in nodes[1:])
