"""The geofence against an exact oracle (shapely): ``contains`` and ``contains_path`` on random
simple polygons (convex and concave, with collinear vertices) and random points and segments,
including points on edges and vertices.

Polygons have integer vertices and points half-integer coordinates, so every test point is
either exactly on the boundary or clearly off it (far beyond the fence's tolerance): the
oracle's exact answer is the only right one.
"""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

shapely = pytest.importorskip("shapely")
from shapely.geometry import LineString, Point, Polygon

from hail import Geofence


def _polygon(rng: random.Random) -> list[tuple[float, float]]:
    """A random simple polygon on the integer grid: a star-shaped one (concave or convex), with a
    vertex put in the middle of some edges."""
    while True:
        n = rng.randint(3, 8)
        cx, cy = rng.randint(-20, 20), rng.randint(-20, 20)
        dirs = [(1, 0), (2, 1), (1, 1), (1, 2), (0, 1), (-1, 2), (-1, 1), (-2, 1),
                (-1, 0), (-2, -1), (-1, -1), (-1, -2), (0, -1), (1, -2), (1, -1), (2, -1)]
        picks = sorted(rng.sample(range(16), n))
        pts = []
        for k in picks:
            r = rng.randint(1, 6) * 2
            dx, dy = dirs[k]
            pts.append((float(cx + dx * r), float(cy + dy * r)))
        mid = []
        for i, p in enumerate(pts):  # collinear vertices: the middle of some edges
            mid.append(p)
            q = pts[(i + 1) % len(pts)]
            if rng.random() < 0.3:
                mid.append(((p[0] + q[0]) / 2, (p[1] + q[1]) / 2))
        poly = Polygon(mid)
        if poly.is_valid and poly.area > 0:
            try:
                Geofence(tuple(mid), 0, 30)
            except ValueError:
                continue
            return mid


def _point(rng: random.Random, pts) -> tuple[float, float]:
    kind = rng.random()
    if kind < 0.25:  # a vertex
        return rng.choice(pts)
    if kind < 0.5:  # the middle of an edge
        i = rng.randrange(len(pts))
        p, q = pts[i], pts[(i + 1) % len(pts)]
        return (p[0] + q[0]) / 2, (p[1] + q[1]) / 2
    return rng.randint(-80, 80) / 2, rng.randint(-80, 80) / 2


def check_case(rng: random.Random) -> dict:
    """One polygon, a few points and segments; counts of disagreements with the oracle."""
    pts = _polygon(rng)
    fence, exact = Geofence(tuple(pts), 0, 30), Polygon(pts)
    out = {"cases": 0, "tracebacks": 0, "hangs": 0, "accepted_bad": 0, "escapes": 0}
    for _ in range(8):
        a, b = _point(rng, pts), _point(rng, pts)
        out["cases"] += 1
        try:
            got_a = fence.contains((a[0], a[1], 10.0))
            got_path = fence.contains_path((a[0], a[1], 10.0), (b[0], b[1], 10.0))
        except Exception:
            out["tracebacks"] += 1
            continue
        want_a = exact.covers(Point(a))
        want_path = exact.covers(LineString([a, b])) if a != b else exact.covers(Point(a))
        if got_a and not want_a or got_path and not want_path:
            out["escapes"] += 1  # a point or path outside called inside
        elif got_a != want_a or got_path != want_path:
            out["accepted_bad"] += 1  # an inside one refused: wrong too
    return out


def campaign(examples: int, seed: int) -> dict:
    rng = random.Random(seed)
    total = {"cases": 0, "tracebacks": 0, "hangs": 0, "accepted_bad": 0, "escapes": 0}
    for _ in range(examples):
        for k, n in check_case(rng).items():
            total[k] += n
    return total


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.integers(0, 2**32 - 1))
def test_geofence_agrees_with_the_exact_oracle(seed):
    counts = check_case(random.Random(seed))
    assert counts["tracebacks"] == counts["escapes"] == counts["accepted_bad"] == 0, counts
