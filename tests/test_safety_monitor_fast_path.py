"""The safety monitor's quick answers agree with its general judgement: a sample the calm fast path
lets go (core disc, or a convex fence's half-planes) is one the general path finds neither out nor
too fast, on random convex and concave fences, margins and points (inside, on edges and vertices,
a hair across an edge, outside). And the cached disc about the last tested point is sized with the
trip distance of its instant: once that distance drops (a recovery ends), the disc is forgotten."""

from __future__ import annotations

import math
import random

import hail
from hail import run_virtual
from hail.bounds import Geofence
from hail.safety_monitor import SafetySettings, _half_planes, _least_distance_m
from hail.testing import MockDriver
from hail.types import Telemetry, Vec3
from hail.vehicle import Vehicle


def _star_polygon(rng: random.Random) -> tuple[tuple[float, float], ...]:
    """A random simple polygon, star-shaped about a centre: convex or concave, some edges with a
    vertex in their middle."""
    while True:
        n = rng.randint(3, 9)
        cx, cy = rng.uniform(-50, 50), rng.uniform(-50, 50)
        angles = sorted(rng.uniform(0, 2 * math.pi) for _ in range(n))
        radius = rng.uniform(2, 40)
        pts = []
        for a in angles:
            r = radius * (1.0 if rng.random() < 0.6 else rng.uniform(0.3, 1.0))
            pts.append((cx + r * math.cos(a), cy + r * math.sin(a)))
        out = []
        for i, p in enumerate(pts):
            out.append(p)
            q = pts[(i + 1) % n]
            if rng.random() < 0.2:
                out.append(((p[0] + q[0]) / 2, (p[1] + q[1]) / 2))
        try:
            return Geofence(tuple(out), 0.0, 30.0).polygon
        except ValueError:
            continue


def _points(rng: random.Random, poly, n: int):
    xs, ys = [p[0] for p in poly], [p[1] for p in poly]
    for _ in range(n):
        kind = rng.random()
        i = rng.randrange(len(poly))
        (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % len(poly)]
        if kind < 0.15:
            x, y = x1, y1
        elif kind < 0.35:  # on an edge, or a hair to either side of it
            f = rng.random()
            ex, ey = x2 - x1, y2 - y1
            length = (ex * ex + ey * ey) ** 0.5
            off = rng.choice([0.0, 1e-12, -1e-12, 1e-10, -1e-10, 1e-8, -1e-8, 0.3, -0.3])
            x, y = x1 + f * ex - ey / length * off, y1 + f * ey + ex / length * off
        else:
            x = rng.uniform(min(xs) - 3, max(xs) + 3)
            y = rng.uniform(min(ys) - 3, max(ys) + 3)
        z = rng.choice([5.0, 0.0, 30.0, -0.2, 30.2, rng.uniform(-2, 32)])
        yield x, y, z


def test_the_calm_fast_path_lets_go_only_what_the_general_path_finds_within_bounds():
    rng = random.Random(20261223)
    let_go = judged = convex_seen = 0

    async def main():
        nonlocal let_go, judged, convex_seen
        for _ in range(60):
            poly = _star_polygon(rng)
            margin = rng.choice([0.0, 0.0, 0.5])
            fence = Geofence(poly, 0.0, 30.0)
            convex_seen += fence.convex
            bounds = hail.Bounds(hail.bounds.Limits(3.0, 1.0), fence)
            v = Vehicle(MockDriver.create(start=(0, 0, 5)), None, bounds, safety=SafetySettings(fence_margin_m=margin))
            mon = v.safety_monitor
            mon.start()
            calls = []
            general = mon._judge
            mon._judge = lambda tel, now_s: calls.append(tel)  # record; judge nothing (windows stay shut)
            for x, y, z in _points(rng, poly, 80):
                vel = Vec3(rng.choice([0.0, 1.0, 3.2]), 0.0, rng.choice([0.0, 0.5, 1.2]))
                tel = Telemetry(0.0, Vec3(x, y, z), vel, armed=True, in_air=True)
                before = len(calls)
                mon._calm = True
                mon.on_sample(tel)
                if len(calls) > before:
                    judged += 1
                    continue
                let_go += 1
                mon._safe_xy = None  # the general path from scratch
                assert not mon._too_fast(vel, False), (poly, tel)
                assert not mon._outside(tel.position, False), (poly, margin, tel)
            mon._judge = general
            await mon.stop()

    run_virtual(main())
    assert convex_seen >= 10 and let_go > 500 and judged > 500  # both kinds of fence and of answer


def test_the_least_distance_is_the_builtin_min():
    rng = random.Random(5)
    for _ in range(200):
        planes = _half_planes(_star_polygon(rng))
        for _ in range(20):
            x, y = rng.uniform(-100, 100), rng.uniform(-100, 100)
            assert _least_distance_m(planes, x, y) == min(nx * x + ny * y - k for nx, ny, k in planes)


def test_the_disc_about_the_last_tested_point_is_forgotten_when_the_trip_distance_drops():
    async def main():
        fence = Geofence(((-10.0, -10.0), (20.0, -10.0), (20.0, 20.0), (-10.0, 20.0)), 0.0, 30.0)
        v = Vehicle(MockDriver.create(start=(0, 0, 5)), None, hail.Bounds(hail.bounds.Limits(2.0, 1.0), fence),
                    safety=SafetySettings())
        mon = v.safety_monitor
        mon.start()
        mon._set_fence_trip_m(3.0)  # recovering: only a vehicle pushed 3 m out trips again
        # 1 m inside, beyond the core disc: the disc of 1 + 3 m about it is cached
        assert not mon._outside(Vec3(19.0, 19.0, 5.0), False) and mon._safe_xy is not None
        assert not mon._outside(Vec3(21.5, 19.0, 5.0), False)  # 1.5 m out: within the recovery's slack
        mon._cancel_recovery()  # the trip distance is the margin (0) again
        assert mon._outside(Vec3(21.5, 19.0, 5.0), False)  # so 1.5 m out is out, whatever was cached
        assert mon._fence_value == 1.5
        await mon.stop()

    run_virtual(main())


def test_the_fence_shape_is_remembered_per_polygon_and_zero_sign():
    """The monitor's per-fence geometry comes from a cache: the same values as computed afresh, and a
    polygon differing only in a zero's sign is a polygon of its own."""
    from hail.safety_monitor import _core_disc, _fence_shape

    square = ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0))
    planes, core = _fence_shape(square, True)
    assert planes == _half_planes(square) and core == _core_disc(square)
    assert _fence_shape(list(square), True)[0] is planes  # remembered, whatever the sequence type
    negative = ((-0.0, -0.0), (10.0, -0.0), (10.0, 10.0), (-0.0, 10.0))
    planes_neg, _ = _fence_shape(negative, True)
    assert planes_neg is not planes and planes_neg == _half_planes(negative)
    assert _fence_shape(square, False)[0] is None  # a concave (or unknown) fence has no half-planes
