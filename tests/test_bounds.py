"""Geofence geometry (point in polygon, paths, altitude band, exit time, clip) and the Bounds checks."""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hail import Bounds, CommandRejected, Geofence, Limits, Reason, Vec3

SQUARE = Geofence(((0, 0), (10, 0), (10, 10), (0, 10)))
# A "U": two arms (x in [0, 10] and [20, 30]) joined by a base (y in [0, 10]); the notch is x in (10, 20), y > 10.
U = Geofence(((0, 0), (30, 0), (30, 30), (20, 30), (20, 10), (10, 10), (10, 30), (0, 30)), 0.0, 50.0)
U_CW = Geofence(tuple(reversed(U.polygon)), 0.0, 50.0)  # orientation must not matter
# A concave "L" in a geographic setting, anticlockwise.
L = Geofence(((-10, -10), (50, -10), (50, 5), (5, 5), (5, 40), (-10, 40)))


def winding_inside(x, y, poly) -> bool:
    """Reference point-in-polygon by winding number (for points off the boundary)."""
    total = 0.0
    n = len(poly)
    for i in range(n):
        (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % n]
        a1, a2 = math.atan2(y1 - y, x1 - x), math.atan2(y2 - y, x2 - x)
        d = a2 - a1
        while d > math.pi:
            d -= 2 * math.pi
        while d < -math.pi:
            d += 2 * math.pi
        total += d
    return abs(total) > math.pi


def dist_to_boundary(x, y, poly) -> float:
    best = math.inf
    n = len(poly)
    for i in range(n):
        (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % n]
        dx, dy = x2 - x1, y2 - y1
        ll = dx * dx + dy * dy
        t = max(0.0, min(1.0, ((x - x1) * dx + (y - y1) * dy) / ll)) if ll else 0.0
        best = min(best, math.hypot(x - (x1 + t * dx), y - (y1 + t * dy)))
    return best


# -- point in polygon ---------------------------------------------------------------


@pytest.mark.parametrize("fence", [U, U_CW], ids=["ccw", "cw"])
def test_point_in_concave_polygon(fence):
    inside = [(5, 5), (5, 25), (25, 25), (15, 5), (29.9, 29.9), (0.1, 0.1)]
    outside = [(15, 15), (15, 29), (15, 10.001), (-1, 5), (31, 5), (5, 31), (25, -0.1)]
    for x, y in inside:
        assert fence.contains((x, y, 10)), (x, y)
    for x, y in outside:
        assert not fence.contains((x, y, 10)), (x, y)


def test_points_on_the_boundary_count_as_inside():
    for p in [(0, 0), (10, 5), (5, 10), (15, 10), (10, 20), (20, 30), (30, 30)]:
        assert U.contains((*p, 1.0)), p


@settings(max_examples=300)
@given(st.floats(-15, 45), st.floats(-15, 45))
def test_point_in_polygon_matches_winding_number(x, y):
    for fence in (U, U_CW, L, SQUARE):
        assume(dist_to_boundary(x, y, fence.polygon) > 1e-6)
        z = (fence.altitude_min_m + 1) if math.isfinite(fence.altitude_min_m) else 0.0
        assert fence.contains((x, y, z)) == winding_inside(x, y, fence.polygon)


def test_altitude_band():
    assert U.contains((5, 5, 0.0)) and U.contains((5, 5, 50.0)) and U.contains((5, 5, 25.0))
    assert not U.contains((5, 5, -0.01))
    assert not U.contains((5, 5, 50.01))
    assert not U.contains((15, 15, 25.0))  # in the band, outside the polygon
    assert SQUARE.contains((5, 5, -1e9)) and SQUARE.contains((5, 5, 1e9))  # no band: unbounded


# -- paths --------------------------------------------------------------------------


@pytest.mark.parametrize("fence", [U, U_CW], ids=["ccw", "cw"])
def test_contains_path_rejects_a_path_across_the_notch(fence):
    a, b = Vec3(5, 20, 10), Vec3(25, 20, 10)
    assert fence.contains(a) and fence.contains(b)
    assert not fence.contains_path(a, b)
    assert not fence.contains_path(b, a)
    # The same two arms joined through the base are fine, leg by leg.
    assert fence.contains_path(a, Vec3(5, 5, 10))
    assert fence.contains_path(Vec3(5, 5, 10), Vec3(25, 5, 10))
    assert fence.contains_path(Vec3(25, 5, 10), b)


def test_contains_path_accepts_paths_along_the_boundary_and_inside():
    assert U.contains_path(Vec3(0, 0, 1), Vec3(30, 0, 1))  # along an edge
    assert U.contains_path(Vec3(5, 10, 1), Vec3(25, 10, 1))  # along the notch floor, on the boundary
    assert U.contains_path(Vec3(1, 1, 1), Vec3(9, 29, 40))  # inside the left arm, climbing


def test_contains_path_needs_both_ends_inside():
    assert not U.contains_path(Vec3(5, 5, 10), Vec3(15, 15, 10))  # target in the notch
    assert not U.contains_path(Vec3(5, 5, 10), Vec3(5, 5, 60))  # target above the band
    assert not U.contains_path(Vec3(-5, 5, 10), Vec3(5, 5, 10))  # start outside


def test_contains_path_rejects_a_path_leaving_through_a_reflex_vertex():
    # From a corner, through the reflex vertex (10, 10) and the notch, to a point on the far arm's edge:
    # no edge is crossed properly, yet the middle of the path is outside.
    a, b = Vec3(0, 0, 5), Vec3(20, 20, 5)
    assert U.contains(a) and U.contains(b) and not U.contains(Vec3(15, 15, 5))
    assert not U.contains_path(a, b)


def test_contains_path_rejects_a_path_between_the_lips_of_the_notch():
    a, b = Vec3(10, 20, 5), Vec3(20, 20, 5)  # both on the boundary, the segment between them outside
    assert U.contains(a) and U.contains(b)
    assert not U.contains_path(a, b)


@settings(max_examples=300)
@given(st.tuples(st.floats(-12, 52), st.floats(-12, 42)), st.tuples(st.floats(-12, 52), st.floats(-12, 42)))
def test_contains_path_matches_dense_sampling(pa, pb):
    a, b = Vec3(*pa, 0.0), Vec3(*pb, 0.0)
    # A path between inside points can only leave L through its concave corner (5, 5), along a chord at least
    # twice as long as its distance to that corner: keep that distance well above the sample spacing.
    assume(dist_to_boundary(5.0, 5.0, ((a.x, a.y), (b.x, b.y))) > 0.5)
    samples = [Vec3(a.x + (b.x - a.x) * k / 500, a.y + (b.y - a.y) * k / 500, 0.0) for k in range(501)]
    assert L.contains_path(a, b) == all(L.contains(s) for s in samples)


# -- exit time ----------------------------------------------------------------------


def test_exit_time_for_axis_rays():
    box = Geofence(((-10, -10), (50, -10), (50, 40), (-10, 40)), -1.0, 30.0)
    assert box.exit_time_s((0, 0, 10), (2, 0, 0)) == pytest.approx(25.0)
    assert box.exit_time_s((0, 0, 10), (-2, 0, 0)) == pytest.approx(5.0)
    assert box.exit_time_s((0, 0, 10), (0, 4, 0)) == pytest.approx(10.0)
    assert box.exit_time_s((0, 0, 10), (0, 0, 1)) == pytest.approx(20.0)  # the ceiling
    assert box.exit_time_s((0, 0, 10), (0, 0, -0.5)) == pytest.approx(22.0)  # the floor
    assert box.exit_time_s((0, 0, 10), (2, 0, 1)) == pytest.approx(20.0)  # whichever comes first
    assert box.exit_time_s((0, 0, 10), (1, 1, 0)) == pytest.approx(40.0)  # diagonal: the north edge


def test_exit_time_special_cases():
    assert SQUARE.exit_time_s((5, 5, 0), (0, 0, 0)) == math.inf  # still: stays forever
    assert SQUARE.exit_time_s((5, 5, 0), (0, 0, 3)) == math.inf  # no altitude band: climb forever
    assert SQUARE.exit_time_s((15, 5, 0), (-1, 0, 0)) == 0.0  # already outside
    assert U.exit_time_s((5, 5, 60), (0, 0, -1)) == 0.0  # above the band
    assert SQUARE.exit_time_s((10, 5, 0), (-1, 0, 0)) == pytest.approx(10.0)  # on the edge, heading in


def test_exit_time_on_the_boundary_heading_out_is_zero():
    # A vehicle holding exactly on the fence (allowed: the boundary is inside) must not fly out unguarded.
    assert SQUARE.exit_time_s((10, 5, 0), (1, 0, 0)) == 0.0
    assert SQUARE.exit_time_s((10, 10, 0), (1, 1, 0)) == 0.0  # at a corner
    assert U.exit_time_s((10, 20, 5), (1, 0, 0)) == 0.0  # on the notch's lip, heading into the notch


def test_exit_time_in_a_concave_fence_stops_at_the_notch():
    assert U.exit_time_s((5, 20, 5), (1, 0, 0)) == pytest.approx(5.0)  # not 25: the notch is outside
    assert U.exit_time_s((5, 5, 5), (1, 0, 0)) == pytest.approx(25.0)  # the base runs through
    assert U.exit_time_s((25, 25, 5), (-2, 0, 0)) == pytest.approx(2.5)


@settings(max_examples=300)
@given(st.floats(-9.5, 49.5), st.floats(-9.5, 39.5), st.floats(-5, 5), st.floats(-5, 5))
def test_exit_time_is_the_first_boundary_crossing(x, y, vx, vy):
    p, v = Vec3(x, y, 0.0), Vec3(vx, vy, 0.0)
    assume(L.contains(p) and dist_to_boundary(x, y, L.polygon) > 1e-3 and v.norm() > 1e-2)
    t = L.exit_time_s(p, v)
    assert 0 < t < math.inf
    for k in range(1, 50):  # inside all the way
        s = t * k / 50
        assert L.contains(p + v.scale(s))
    exit_point = p + v.scale(t)
    assert dist_to_boundary(exit_point.x, exit_point.y, L.polygon) < 1e-6
    after = p + v.scale(t + 1e-3 / v.norm())
    if dist_to_boundary(after.x, after.y, L.polygon) > 1e-6:  # not grazing along an edge
        assert not L.contains(after)


def _reference_exit_time_s(fence, p, v) -> float:
    """``Geofence.exit_time_s`` as first written: every edge's crossing, and the ray casting at the probe."""
    from hail import geometry

    if not fence.contains(p):
        return 0.0
    t_exit = math.inf
    if v[2] > 0:
        t_exit = (fence.altitude_max_m - p[2]) / v[2]
    elif v[2] < 0:
        t_exit = (fence.altitude_min_m - p[2]) / v[2]
    if v[0] or v[1]:
        t_xy = math.inf
        poly, n = fence.polygon, len(fence.polygon)
        for i in range(n):
            (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % n]
            ex, ey = x2 - x1, y2 - y1
            denom = v[0] * ey - v[1] * ex
            if denom == 0:
                continue
            t = ((x1 - p[0]) * ey - (y1 - p[1]) * ex) / denom
            u = ((x1 - p[0]) * v[1] - (y1 - p[1]) * v[0]) / denom
            if t > 1e-12 and -1e-12 <= u <= 1 + 1e-12:
                t_xy = min(t_xy, t)
        probe_s = t_xy / 2 if math.isfinite(t_xy) else 1.0
        if not geometry.contains(poly, (p[0] + v[0] * probe_s, p[1] + v[1] * probe_s)):
            return 0.0
        t_exit = min(t_exit, t_xy)
    return max(0.0, t_exit)


def _random_fence(rng):
    while True:
        n = rng.randint(3, 9)
        scale = rng.choice([0.01, 1.0, 50.0, 400.0, 1e5])
        cx, cy = rng.uniform(-3, 3) * scale, rng.uniform(-3, 3) * scale
        angles = sorted(rng.uniform(0, 2 * math.pi) for _ in range(n))
        deep = rng.random() < 0.5  # on one circle (convex) or not (often concave)
        pts = [(cx + scale * (1.0 if deep else rng.uniform(0.3, 1.0)) * math.cos(a),
                cy + scale * (1.0 if deep else rng.uniform(0.3, 1.0)) * math.sin(a)) for a in angles]
        if rng.random() < 0.3:
            pts = [(float(round(x)), float(round(y))) for x, y in pts]
        try:
            return Geofence(tuple(pts), -1.0, 60.0), scale
        except ValueError:
            continue


def test_exit_time_answers_bit_for_bit_as_first_written():
    """The deep-inside answer of the probe and the skipped edge parameters change nothing: random
    convex and concave fences at several scales and places, starts inside, on edges and vertices
    and a hair off them, any heading (along the edges too)."""
    import random

    rng = random.Random(1223)
    compared = convex = 0
    for _ in range(300):
        fence, scale = _random_fence(rng)
        convex += fence.convex
        poly = fence.polygon
        xs, ys = [q[0] for q in poly], [q[1] for q in poly]
        for _ in range(40):
            i = rng.randrange(len(poly))
            (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % len(poly)]
            kind = rng.random()
            if kind < 0.4:
                p = (rng.uniform(min(xs), max(xs)), rng.uniform(min(ys), max(ys)))
            else:
                f = rng.choice([0.0, 0.5, rng.random()])
                off = rng.choice([0.0, 1e-12 * scale, -1e-12 * scale, 1e-9 * scale, -1e-9 * scale])
                p = (x1 + f * (x2 - x1) + off, y1 + f * (y2 - y1) - off)
            z = rng.choice([10.0, -1.0, 60.0, rng.uniform(-2, 61)])
            if rng.random() < 0.3:  # along an edge, or straight at a vertex
                dx, dy = (x2 - x1, y2 - y1) if rng.random() < 0.5 else (x1 - p[0], y1 - p[1])
                k = rng.uniform(0.1, 5) / max(1e-300, math.hypot(dx, dy))
                v = (dx * k, dy * k, rng.choice([0.0, 0.5, -0.5]))
            else:
                v = (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.choice([0.0, 0.0, rng.uniform(-1, 1)]))
            if rng.random() < 0.05:
                v = (0.0, 0.0, v[2])
            got, want = fence.exit_time_s(Vec3(*p, z), Vec3(*v)), _reference_exit_time_s(fence, Vec3(*p, z), v)
            assert got == want, (poly, p, z, v)
            compared += 1
    assert compared == 12000 and convex > 50


# -- clip -----------------------------------------------------------------------------


def test_clip_moves_outside_points_to_the_nearest_boundary_point():
    assert U.clip((40, 5, 10)) == pytest.approx((30, 5, 10))
    assert U.clip((-3, -4, 10)) == pytest.approx((0, 0, 10))
    assert U.clip((14, 25, 10)) == pytest.approx((10, 25, 10))  # in the notch, nearer the left arm
    assert U.clip((16, 25, 10)) == pytest.approx((20, 25, 10))
    assert U.clip((15, 11, 10)) == pytest.approx((15, 10, 10))  # nearer the floor
    assert U.clip((5, 5, 80)) == pytest.approx((5, 5, 50))  # altitude clamped
    assert U.clip((40, 5, -3)) == pytest.approx((30, 5, 0))
    assert U.clip((5, 6, 7)) == (5, 6, 7)  # inside: unchanged
    assert isinstance(U.clip((40, 5, 10)), Vec3)


@given(st.floats(-100, 100), st.floats(-100, 100), st.floats(-20, 80))
def test_clip_always_lands_inside_and_is_idempotent(x, y, z):
    c = U.clip((x, y, z))
    assert U.contains(c)
    assert U.clip(c) == pytest.approx(c)
    if U.contains((x, y, z)):
        assert c == (x, y, z)


# -- Bounds: limits and geofence checks --------------------------------------------------


BOX = Geofence(((-10, -10), (50, -10), (50, 40), (-10, 40)), -1.0, 30.0)


def test_goto_speed_limit_rejects_unless_clipping():
    b = Bounds(Limits(max_speed_m_s=5.0), BOX)
    with pytest.raises(CommandRejected) as info:
        b.check_goto(Vec3(0, 0, 10), Vec3(10, 0, 10), 6.0)
    assert info.value.reason is Reason.SPEED_LIMIT and "6" in info.value.detail and "5" in info.value.detail
    assert b.check_goto(Vec3(0, 0, 10), Vec3(10, 0, 10), 5.0) == (Vec3(10, 0, 10), 5.0)
    clipping = Bounds(Limits(max_speed_m_s=5.0, clip=True), BOX)
    assert clipping.check_goto(Vec3(0, 0, 10), Vec3(10, 0, 10), 6.0) == (Vec3(10, 0, 10), 5.0)


def test_goto_outside_the_fence_is_rejected_never_clipped_by_default():
    b = Bounds(Limits(), BOX)
    for target in [Vec3(60, 0, 10), Vec3(0, 0, 31), Vec3(0, 0, -2)]:
        with pytest.raises(CommandRejected) as info:
            b.check_goto(Vec3(0, 0, 10), target, 2.0)
        assert info.value.reason is Reason.OUT_OF_BOUNDS and "outside" in info.value.detail


def test_goto_whose_path_leaves_the_fence_is_rejected():
    b = Bounds(Limits(), U)
    with pytest.raises(CommandRejected) as info:
        b.check_goto(Vec3(5, 20, 10), Vec3(25, 20, 10), 2.0)
    assert info.value.reason is Reason.OUT_OF_BOUNDS and "path" in info.value.detail
    with pytest.raises(CommandRejected):  # through the reflex vertex, too
        b.check_goto(Vec3(0, 0, 10), Vec3(20, 20, 10), 2.0)
    assert b.check_goto(Vec3(5, 20, 10), Vec3(5, 5, 10), 2.0)[0] == Vec3(5, 5, 10)
    # From outside the fence (e.g. after a fence change) only the target is checked: the way back is allowed.
    assert b.check_goto(Vec3(15, 15, 10), Vec3(15, 5, 10), 2.0)[0] == Vec3(15, 5, 10)
    assert b.check_goto(None, Vec3(25, 20, 10), 2.0)[0] == Vec3(25, 20, 10)


def test_goto_clipping_when_configured():
    b = Bounds(Limits(clip=True), BOX)
    target, speed = b.check_goto(Vec3(0, 0, 10), Vec3(80, 0, 45), 2.0)
    assert target == pytest.approx((50, 0, 30)) and speed == 2.0


def test_velocity_limits():
    b = Bounds(Limits(max_speed_m_s=5.0, max_vertical_speed_m_s=2.0))
    assert b.check_velocity(Vec3(3, 4, 0)) == Vec3(3, 4, 0)
    for v in [Vec3(4, 4, 0), Vec3(0, 0, 2.5), Vec3(0, 0, -2.5)]:
        with pytest.raises(CommandRejected) as info:
            b.check_velocity(v)
        assert info.value.reason is Reason.SPEED_LIMIT
    c = Bounds(Limits(max_speed_m_s=5.0, max_vertical_speed_m_s=2.0, clip=True))
    out = c.check_velocity(Vec3(8, 0, -6))
    assert out.norm() == pytest.approx(5.0) and abs(out.z) <= 2.0 + 1e-12 and out.x > 0 and out.z < 0
    assert Bounds().check_velocity(Vec3(1e3, 0, 1e3)) == Vec3(1e3, 0, 1e3)  # no limits configured


# -- the vertical part of a goto -------------------------------------------------------


def test_a_straight_climb_above_the_vertical_limit_is_rejected():
    b = Bounds(Limits(max_speed_m_s=10.0, max_vertical_speed_m_s=1.0), BOX)
    for target in [Vec3(0, 0, 20), Vec3(0, 0, 0)]:  # up and down
        with pytest.raises(CommandRejected) as info:
            b.check_goto(Vec3(0, 0, 10), target, 5.0)
        assert info.value.reason is Reason.SPEED_LIMIT
        assert "vertical speed 5 m/s above limit 1 m/s" in info.value.detail
    assert b.check_goto(Vec3(0, 0, 10), Vec3(0, 0, 20), 1.0) == (Vec3(0, 0, 20), 1.0)


def test_the_vertical_part_of_a_slanted_goto_is_what_counts():
    b = Bounds(Limits(max_vertical_speed_m_s=1.0))
    here, there = Vec3(0, 0, 10), Vec3(30, 0, 20)  # 10 m up over 31.6 m: vertical part 0.316 of the speed
    assert b.check_goto(here, there, 3.0) == (there, 3.0)
    with pytest.raises(CommandRejected) as info:
        b.check_goto(here, there, 4.0)
    assert info.value.reason is Reason.SPEED_LIMIT and "vertical speed 1.26491 m/s" in info.value.detail
    assert b.check_goto(here, Vec3(30, 0, 10), 50.0) == (Vec3(30, 0, 10), 50.0)  # level: no vertical part


def test_clipping_slows_a_climb_to_the_vertical_limit():
    b = Bounds(Limits(max_speed_m_s=10.0, max_vertical_speed_m_s=1.0, clip=True), BOX)
    target, speed = b.check_goto(Vec3(0, 0, 10), Vec3(0, 0, 20), 5.0)
    assert target == Vec3(0, 0, 20) and speed == pytest.approx(1.0)
    target, speed = b.check_goto(Vec3(0, 0, 10), Vec3(30, 0, 20), 5.0)
    assert speed == pytest.approx(math.sqrt(1000) / 10)  # vertical part exactly 1 m/s
    # The fence clips the target first; the speed follows the path actually flown (to z = 30).
    target, speed = b.check_goto(Vec3(0, 0, 10), Vec3(0, 0, 80), 5.0)
    assert target == Vec3(0, 0, 30) and speed == pytest.approx(1.0)


@settings(max_examples=200, deadline=None)
@given(st.tuples(st.floats(-10, 50), st.floats(-10, 40), st.floats(-1, 30)),
       st.tuples(st.floats(-10, 50), st.floats(-10, 40), st.floats(-1, 30)), st.floats(0.1, 20))
def test_an_accepted_goto_never_climbs_faster_than_the_limit(a, b, speed):
    limit = 1.5
    for clip in (False, True):
        bounds = Bounds(Limits(max_speed_m_s=8.0, max_vertical_speed_m_s=limit, clip=clip), BOX)
        try:
            target, out = bounds.check_goto(Vec3(*a), Vec3(*b), speed)
        except CommandRejected as exc:
            assert not clip and exc.reason is Reason.SPEED_LIMIT
            continue
        distance = Vec3(*a).dist(target)
        if distance > 0:
            assert out * (abs(target.z - a[2]) / distance) <= limit * (1 + 1e-9)  # no denormal product
            assert out <= 8.0


# -- which polygons make a fence ---------------------------------------------------------

PENTAGRAM = tuple((10 * math.cos(math.pi / 2 + k * 4 * math.pi / 5), 10 * math.sin(math.pi / 2 + k * 4 * math.pi / 5))
                  for k in range(5))


@pytest.mark.parametrize("polygon, rule", [
    (PENTAGRAM, "edges 0-1 and 2-3 cross (expected a simple polygon"),
    (((0, 0), (0, 0), (0, 0)), "vertices 0 and 1 are the same point"),
    (((0, 0), (5, 0), (10, 0)), "has zero area"),
    (((0, 0), (math.nan, 0), (0, 10)), "vertex 1 has a non-finite coordinate"),
    (((0, 0), (10, 0)), "has 2 vertices"),
])
def test_a_fence_that_is_not_a_simple_polygon_is_refused_naming_the_rule(polygon, rule):
    with pytest.raises(ValueError, match="^geofence polygon: ") as info:
        Geofence(polygon)
    assert rule in str(info.value)


def test_a_fence_altitude_band_must_be_a_band():
    for lo, hi in [(10.0, 10.0), (20.0, 10.0), (math.nan, 10.0)]:
        with pytest.raises(ValueError, match="altitude_min_m .* must be below altitude_max_m"):
            Geofence(SQUARE.polygon, lo, hi)


def test_a_geodetic_fence_is_refused_for_the_same_rules():
    from hail.frames import Frame
    from hail.types import Geodetic

    frame = Frame(Geodetic(47.0, 8.0, 400.0))
    star_deg = [frame.to_geodetic(Vec3(x, y, 0))[:2] for x, y in PENTAGRAM]
    with pytest.raises(ValueError, match="edges 0-1 and 2-3 cross"):
        Geofence.from_geodetic(frame, star_deg)
    with pytest.raises(ValueError, match="vertex 1 .* is not a latitude and longitude"):
        Geofence.from_geodetic(frame, [(47.0, 8.0), (math.nan, 8.0), (47.001, 8.001)])
    with pytest.raises(ValueError, match="vertices 0 and 1 are the same point"):
        Geofence.from_geodetic(frame, [(47.0, 8.0)] * 3)


def test_convex_fast_path_and_general_path_agree():
    hexagon = Geofence(tuple((10 * math.cos(k * math.pi / 3), 10 * math.sin(k * math.pi / 3)) for k in range(6)))
    assert hexagon.convex and not U.convex
    from hail.geometry import contains

    for x in range(-12, 13):
        for y in range(-12, 13):
            assert hexagon.contains((x, y, 0)) == contains(hexagon.polygon, (x, y)), (x, y)


def test_a_target_on_an_edge_beside_a_vertex_in_its_middle_is_reachable():
    """The middle vertex was rounded onto its edge; the target is on the edge within the tolerance
    (4e-13 m outside it, exactly): the path to it does not leave the fence."""
    poly = ((-4496.340913883152, -9877.473215437163), (-4496.340915375296, -9877.473204166563),
            (-4496.369425006694, -9877.257862602097), (-4496.590804233511, -9878.157617972158),
            (-4496.5039956324645, -9878.043734904302))
    fence = Geofence(poly, 0, 30)
    origin, target = (-4496.451284688956, -9877.733107728931, 10), (-4496.363413928931, -9877.303266026347, 10)
    assert fence.contains(target)
    assert fence.contains_path(origin, target)
    Bounds(Limits(), fence).check_goto(Vec3(*origin), Vec3(*target), 1.0)
