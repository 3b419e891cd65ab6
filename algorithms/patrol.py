"""Patrol: every vehicle flies the same polygon of waypoints, spread evenly around it.

The smallest complete algorithm: goto, arrival, recorder, and riding out the
gate (when Autonomy Mode goes off it waits and resumes from where it was).
A vehicle whose command is refused for another reason (outside the fence,
refused by the autopilot) stops patrolling; the others carry on, and the run
ends with that error only when no vehicle is left patrolling.
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from hail import Algorithm, AlgorithmContext, CommandRejected, HailError, together
from hail.config import MAX_COORD_M, MAX_WAIT_S, Coord

from .autonomy import gate_closed, layer_of, wait_for_autonomy


class PatrolParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    # tolerance_m first: the waypoints are checked against it
    tolerance_m: float = Field(default=0.2, gt=0, le=MAX_COORD_M)  # arrival, horizontally
    vertical_tolerance_m: float = Field(default=0.5, gt=0, le=MAX_COORD_M)  # arrival, in altitude (GPS wanders)
    waypoints: list[tuple[Coord, Coord]] = Field(min_length=2)  # local (x east, y north) metres
    speed_m_s: float = Field(gt=0, allow_inf_nan=False)
    leg_timeout_s: float = Field(default=600.0, gt=0, le=MAX_WAIT_S)
    gate_retry_s: float = Field(default=1.0, gt=0, le=MAX_WAIT_S)  # a leg refused while Autonomy Mode still reads on: retry after

    @field_validator("waypoints")
    @classmethod
    def _legs(cls, waypoints, info: ValidationInfo):
        # A leg no longer than twice the tolerance arrives as soon as it is sent: a patrol of such
        # legs would go round without the clock ever advancing.
        tolerance_m = info.data.get("tolerance_m", 0.0)
        n = len(waypoints)
        for i in range(n):
            a, b = waypoints[i], waypoints[(i + 1) % n]
            if math.dist(a, b) <= 2 * tolerance_m:
                raise ValueError(f"waypoints {i} {a} and {(i + 1) % n} {b} are {math.dist(a, b):g} m apart "
                                 f"(expected every leg, the last back to the first too, longer than twice "
                                 f"tolerance_m, {2 * tolerance_m:g} m)")
        return waypoints

    @field_validator("speed_m_s")
    @classmethod
    def _within_the_limit(cls, speed_m_s, info: ValidationInfo):
        cfg = (info.context or {}).get("config")
        limit = cfg.world.limits.max_speed_m_s if cfg is not None else math.inf
        if speed_m_s > limit and not cfg.world.limits.clip:
            raise ValueError(f"speed {speed_m_s:g} m/s is above world.limits.max_speed_m_s ({limit:g}): every "
                             "leg would be refused (expected a speed within the limit)")
        return speed_m_s


class Patrol(Algorithm):
    Params = PatrolParams

    def __init__(self, params: PatrolParams):
        super().__init__(params)
        self.arrivals: dict[str, int] = {}
        self.rejections: dict[str, int] = {}
        self.stopped: dict[str, HailError] = {}

    async def run(self, ctx: AlgorithmContext) -> None:
        n = len(ctx.agents)
        await together((f"patrol-{agent.id}", self._patrol_or_stop(ctx, agent, k * len(self.params.waypoints) // n))
                           for k, agent in enumerate(ctx.agents))

    async def _patrol_or_stop(self, ctx: AlgorithmContext, agent, first: int) -> None:
        try:
            await self._patrol(ctx, agent, first)
        except HailError as exc:
            self.stopped[agent.id] = exc
            ctx.recorder.record("patrol_stopped", str(exc), agent.id)
            if len(self.stopped) == len(ctx.agents):
                raise  # nobody left patrolling

    async def _patrol(self, ctx: AlgorithmContext, agent, first: int) -> None:
        p = self.params
        self.arrivals[agent.id] = 0
        i = first
        await agent.wait_autonomous()
        altitude_m = layer_of(agent)
        while True:
            x, y = p.waypoints[i % len(p.waypoints)]
            try:
                cmd = await agent.goto((x, y, altitude_m), speed_m_s=p.speed_m_s)
                ctx.recorder.record("requested_speed_m_s", p.speed_m_s, agent.id)
                await cmd.arrived(timeout_s=p.leg_timeout_s, horizontal_m=p.tolerance_m,
                                  vertical_m=p.vertical_tolerance_m)
            except CommandRejected as exc:
                self.rejections[exc.reason.value] = self.rejections.get(exc.reason.value, 0) + 1
                if not gate_closed(exc):
                    raise
                await wait_for_autonomy(agent, p.gate_retry_s)
                continue  # the same waypoint again
            self.arrivals[agent.id] += 1
            ctx.recorder.record("waypoint", i % len(p.waypoints), agent.id)
            i += 1

    def summary(self) -> dict:
        out = {"arrivals": dict(self.arrivals), "total_arrivals": sum(self.arrivals.values())}
        if self.rejections:
            out["rejections"] = dict(self.rejections)
        if self.stopped:
            out["stopped"] = {vid: str(exc) for vid, exc in self.stopped.items()}
        return out
