"""Velocity and goto sequences on the simulator with an acceleration limit inside a fence: the
true trajectory (sampled densely from the sim world's analytic motion) never leaves the fence,
whatever the commands (rejections are fine)."""

from __future__ import annotations

import random

from hail_drivers.sim import SimDriver
from hypothesis import given, settings
from hypothesis import strategies as st

from hail import (
    Bounds,
    CommandRejected,
    Geofence,
    Limits,
    Vec3,
    Vehicle,
    clock,
    run_virtual,
)
from hail.driver import RunContext, VehicleSpec

FENCES = [Geofence(((-50.0, -50.0), (50.0, -50.0), (50.0, 50.0), (-50.0, 50.0)), 2, 30),
          Geofence(((-100.0, -3.0), (300.0, -3.0), (300.0, 3.0), (-100.0, 3.0)), 2, 30),  # a corridor
          Geofence(((0.0, 0.0), (60.0, 0.0), (60.0, 20.0), (20.0, 20.0), (20.0, 60.0), (0.0, 60.0)), 2, 30)]
STARTS = [(0.0, 0.0, 10.0), (0.0, 0.0, 10.0), (10.0, 10.0, 10.0)]
SAMPLE_S = 0.05


async def _one(rng: random.Random, out: dict) -> None:
    k = rng.randrange(len(FENCES))
    fence, start = FENCES[k], STARTS[k]
    accel = rng.choice([0.5, 1.0, 2.0, 4.0])
    drv = SimDriver(VehicleSpec("m1", "sim", start=Vec3(*start), options={"max_accel_m_s2": accel}),
                    RunContext(frame=None))
    plans: list = []  # every plan the vehicle adopts, from the instant it adopts it
    drv.world.on_motion_change(lambda vid, m: plans.append((clock.now(), m)) if m is not None else None)
    v = Vehicle(drv, bounds=Bounds(Limits(max_speed_m_s=8), fence))
    await v.connect()
    v.set_autonomy(True)
    for _ in range(rng.randint(1, 6)):
        out["cases"] += 1
        try:
            if rng.random() < 0.6:
                await v.agent.set_velocity((rng.uniform(-6, 6), rng.uniform(-6, 6), rng.uniform(-2, 2)))
            else:
                p = v.state.position
                target = (p.x + rng.uniform(-30, 30), p.y + rng.uniform(-30, 30), rng.uniform(1, 31))
                await v.agent.goto(target, rng.uniform(0.5, 8))
        except CommandRejected:
            pass
        except Exception:
            out["tracebacks"] += 1
        await clock.sleep(rng.uniform(0.1, 15))
        if not v.autonomy:
            try:
                v.set_autonomy(True)
            except CommandRejected:
                break
    await clock.sleep(20)  # any braking ends
    t_end = clock.now()
    await v.close()
    for (t_a, m), (t_b, _) in zip(plans, plans[1:] + [(t_end, None)]):
        n = max(1, int((t_b - t_a) / SAMPLE_S))
        for i in range(n + 1):
            if not fence.contains(m.position_at(t_a + (t_b - t_a) * i / n)):
                out["escapes"] += 1
                return


def campaign(examples: int, seed: int) -> dict:
    rng = random.Random(seed)
    out = {"cases": 0, "tracebacks": 0, "hangs": 0, "accepted_bad": 0, "escapes": 0}

    async def run():
        for _ in range(examples):
            await _one(rng, out)

    run_virtual(run())
    return out


@settings(max_examples=25, deadline=None, derandomize=True)
@given(st.integers(0, 2**32 - 1))
def test_the_vehicle_never_leaves_the_fence(seed):
    out = campaign(1, seed)
    assert out["tracebacks"] == out["escapes"] == 0, out
