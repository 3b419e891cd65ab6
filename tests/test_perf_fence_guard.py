"""The fence guard's fast paths give exactly what its general path gives: the inline ramp check for a
convex fence, and the instant velocity change, against the plan-and-sample reference (seeded cases
on convex and concave fences, inside, on and near the boundary)."""

from __future__ import annotations

import math
import random

from hail import Geofence, Vec3
from hail.fence_guard import RAMP_SAMPLES, _ramp_check, last_safe_hold_s, stop_point
from hail.model.kinematics import plan_velocity

CONVEX = Geofence(polygon=((-60.0, -40.0), (80.0, -50.0), (120.0, 10.0), (90.0, 70.0), (20.0, 95.0),
                           (-50.0, 60.0), (-75.0, 10.0)), altitude_min_m=-1.0, altitude_max_m=60.0)
SQUARE = Geofence(polygon=((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)), altitude_min_m=0.0,
                  altitude_max_m=5.0)
CONCAVE = Geofence(polygon=((0.0, 0.0), (40.0, 0.0), (40.0, 40.0), (20.0, 15.0), (0.0, 40.0)),
                   altitude_min_m=-1.0, altitude_max_m=30.0)


def reference(fence, p0, v0, v1, accel):
    """The guard's answer computed the general way: plan, then sample the plan."""
    motion = plan_velocity(0.0, p0, v0, v1, accel)
    ramp_s = motion.end_time_s

    def safe(t_s):
        p, v = motion.state_at(t_s)
        return fence.contains_path(p, stop_point(p, v, accel))

    if not safe(0.0):
        return 0.0
    last = 0.0
    for k in range(1, RAMP_SAMPLES + 1 if ramp_s > 0 else 1):
        t_s = ramp_s * k / RAMP_SAMPLES
        if not safe(t_s):
            return last
        last = t_s
    if v1.norm() == 0:
        return math.inf
    p, v = motion.state_at(ramp_s)
    return ramp_s + fence.exit_time_s(stop_point(p, v, accel), v1)


def _cases(fence, rng, n):
    xs = [p[0] for p in fence.polygon]
    ys = [p[1] for p in fence.polygon]
    for _ in range(n):
        p0 = Vec3(rng.uniform(min(xs) - 2, max(xs) + 2), rng.uniform(min(ys) - 2, max(ys) + 2),
                  rng.uniform(fence.altitude_min_m - 0.5, fence.altitude_max_m + 0.5))
        if rng.random() < 0.2:  # on a vertex or an edge
            i = rng.randrange(len(fence.polygon))
            (x1, y1), (x2, y2) = fence.polygon[i], fence.polygon[(i + 1) % len(fence.polygon)]
            f = rng.choice([0.0, 0.5, rng.random()])
            p0 = Vec3(x1 + f * (x2 - x1), y1 + f * (y2 - y1), p0.z)
        v0 = Vec3(rng.uniform(-8, 8), rng.uniform(-8, 8), rng.uniform(-2, 2))
        v1 = Vec3(rng.uniform(-8, 8), rng.uniform(-8, 8), rng.uniform(-2, 2)) if rng.random() < 0.9 else Vec3()
        accel = rng.choice([None, 0.5, 2.0, 9.0])
        yield p0, v0, v1, accel


def test_the_fast_paths_agree_with_the_general_one_bit_for_bit():
    rng = random.Random(20261215)
    compared = 0
    for fence in (CONVEX, SQUARE, CONCAVE):
        for p0, v0, v1, accel in _cases(fence, rng, 400):
            got, want = last_safe_hold_s(fence, p0, v0, v1, accel), reference(fence, p0, v0, v1, accel)
            assert got == want or (math.isnan(got) and math.isnan(want)), (fence.polygon, p0, v0, v1, accel)
            compared += 1
    assert compared == 1200


def test_the_inline_ramp_check_answers_as_contains_path_at_every_sample():
    rng = random.Random(7)
    disagreements = 0
    unsafe_seen = safe_seen = 0
    for fence in (CONVEX, SQUARE):
        for p0, v0, v1, accel in _cases(fence, rng, 200):
            if accel is None:
                continue
            motion = plan_velocity(0.0, p0, v0, v1, accel)
            fast = _ramp_check(fence, motion, accel)
            ramp_s = motion.end_time_s
            for k in range(RAMP_SAMPLES + 1):
                t_s = ramp_s * k / RAMP_SAMPLES
                p, v = motion.state_at(t_s)
                want = fence.contains_path(p, stop_point(p, v, accel))
                disagreements += fast(t_s) != want
                safe_seen += want
                unsafe_seen += not want
    assert disagreements == 0
    assert safe_seen and unsafe_seen  # both answers were exercised
