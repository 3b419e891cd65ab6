"""The polygon helper: each validity rule, convexity, area, containment; and against shapely as an oracle."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hail.geometry import check_polygon, contains, is_convex, polygon_problem, signed_area

SQUARE = [(0, 0), (10, 0), (10, 10), (0, 10)]
U = [(0, 0), (30, 0), (30, 30), (20, 30), (20, 10), (10, 10), (10, 30), (0, 30)]
PENTAGRAM = [(math.cos(math.pi / 2 + k * 4 * math.pi / 5), math.sin(math.pi / 2 + k * 4 * math.pi / 5))
             for k in range(5)]


@pytest.mark.parametrize("points", [SQUARE, U, list(reversed(U)), [(0, 0), (5, 0), (10, 0), (10, 10), (0, 10)],
                                    [(0, 0), (1e200, 0), (0, 1e200)], [(1, 1), (1 + 1e-12, 1), (1, 1 + 1e-12)]])
def test_valid_polygons_have_no_problem(points):
    assert polygon_problem(points) is None
    assert check_polygon(points) == tuple((float(x), float(y)) for x, y in points)


@pytest.mark.parametrize("points, words", [
    ([(0, 0), (1, 1)], "has 2 vertices (expected at least 3)"),
    ([], "has 0 vertices"),
    ([(0, 0), (math.nan, 1), (1, 1)], "vertex 1 has a non-finite coordinate (nan, 1)"),
    ([(0, 0), (1, 0), (1, math.inf)], "vertex 2 has a non-finite coordinate"),
    ([(0, 0), (0, 0), (0, 0)], "vertices 0 and 1 are the same point (0, 0)"),
    ([(0, 0), (2, 0), (1, 1), (2, 2), (0, 2), (1, 1)], "vertices 2 and 5 are the same point (1, 1)"),
    ([(0, 0), (1, 0), (2, 0)], "has zero area: all its vertices lie on one line"),
    ([(0, 0), (1, 1), (3, 3), (2, 2)], "has zero area"),
    (PENTAGRAM, "edges 0-1 and 2-3 cross (expected a simple polygon"),
    ([(0, 0), (1, 1), (1, 0), (0, 1)], "edges 0-1 and 2-3 cross"),
    ([(0, 0), (4, 0), (4, 4), (2, 0), (0, 4)], "edges 0-1 and 2-3 touch"),
    ([(0, 0), (2, 0), (1, 0), (1, 1)], "edges 0-1 and 1-2 overlap"),
    ([(0, 0), "ab", (1, 1)], "vertex 1 is not a point (x, y)"),
])
def test_each_rule_is_named(points, words):
    problem = polygon_problem(points)
    assert problem is not None and words in problem
    assert "\n" not in problem
    with pytest.raises(ValueError, match=r"^world\.geofence\.polygon: ") as err:
        check_polygon(points, "world.geofence.polygon")
    assert words in str(err.value)


def test_near_duplicate_vertices_count_as_one_relative_to_the_polygon_size():
    assert "same point" in polygon_problem([(0, 0), (1000, 0), (1000, 1e-7), (0, 1000)])
    assert polygon_problem([(0, 0), (1000, 0), (1000, 1e-4), (0, 1000)]) is None


def test_convexity_is_one_rule():
    assert is_convex(SQUARE) and is_convex(list(reversed(SQUARE)))
    assert is_convex([(0, 0), (5, 0), (10, 0), (10, 10), (0, 10)])  # a vertex in the middle of an edge
    assert not is_convex(U)
    assert not is_convex(PENTAGRAM)  # every turn goes the same way, but it winds twice
    assert not is_convex([(0, 0), (0, 0), (0, 0)])
    assert not is_convex([(0, 0), (1, 0), (2, 0)])


def test_signed_area_follows_orientation():
    assert signed_area(SQUARE) == 100.0
    assert signed_area(list(reversed(SQUARE))) == -100.0
    assert signed_area(U) == 700.0
    far = [(x + 1e7, y - 1e7) for x, y in SQUARE]  # cancellation far from the origin
    assert signed_area(far) == pytest.approx(100.0, abs=1e-6)


def test_contains_counts_the_boundary_as_inside():
    assert contains(SQUARE, (5, 5)) and contains(SQUARE, (10, 5)) and contains(SQUARE, (0, 0))
    assert not contains(SQUARE, (10.001, 5))
    assert not contains(U, (15, 20))  # in the notch
    assert contains(U, (15, 10)) and contains(U, (25, 20))


# --- shapely as an exact oracle: integer vertices keep every verdict far from the tolerance ---

shapely = pytest.importorskip("shapely")
from shapely.geometry import Point, Polygon  # noqa: E402

coords = st.integers(-6, 6)
polygons = st.lists(st.tuples(coords, coords), min_size=3, max_size=8, unique=True)


@settings(max_examples=300, deadline=None)
@given(polygons)
def test_validity_agrees_with_shapely(points):
    assert (polygon_problem(points) is None) == Polygon(points).is_valid


@settings(max_examples=200, deadline=None)
@given(polygons, st.tuples(st.integers(-14, 14), st.integers(-14, 14)))
def test_containment_and_convexity_agree_with_shapely(points, half_xy):
    poly = Polygon(points)
    if not poly.is_valid:
        assert not is_convex(points)
        return
    xy = (half_xy[0] / 2, half_xy[1] / 2)  # half-integers land on edges and vertices often
    assert contains(points, xy) == poly.covers(Point(xy))
    assert is_convex(points) == (poly.convex_hull.area == poly.area)
    assert signed_area(points) == pytest.approx(poly.area if poly.exterior.is_ccw else -poly.area)


@settings(max_examples=150, deadline=None)
@given(polygons)
def test_verdict_does_not_depend_on_scale_or_place(points):
    moved = [(x * 1e-3 + 1e3, y * 1e-3 - 1e3) for x, y in points]
    huge = [(x * 2.0**600, y * 2.0**600) for x, y in points]
    verdict = polygon_problem(points) is None
    assert (polygon_problem(moved) is None) == verdict
    assert (polygon_problem(huge) is None) == verdict


def _reference_contains(points, xy):
    """The ray casting as first written (a call of ``on_segment`` per edge), for the inline one."""
    from hail.geometry import on_segment

    x, y = xy[0], xy[1]
    inside = False
    n = len(points)
    for i in range(n):
        x1, y1 = points[i]
        x2, y2 = points[(i + 1) % n]
        if on_segment(x, y, x1, y1, x2, y2):
            return True
        if (y1 > y) != (y2 > y):
            x_cross = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if x < x_cross:
                inside = not inside
    return inside


def test_the_inline_ray_casting_answers_as_the_reference_everywhere():
    import random

    rng = random.Random(31)
    compared = on_boundary = 0
    for _ in range(300):
        n = rng.randint(3, 9)
        scale = rng.choice([1e-3, 1.0, 300.0, 1e6])
        cx, cy = rng.uniform(-2, 2) * scale, rng.uniform(-2, 2) * scale
        angles = sorted(rng.uniform(0, 2 * math.pi) for _ in range(n))
        pts = [(cx + scale * rng.uniform(0.2, 1) * math.cos(a), cy + scale * rng.uniform(0.2, 1) * math.sin(a))
               for a in angles]
        if rng.random() < 0.3:
            pts = [(round(x), round(y)) for x, y in pts]  # integer grid: exact vertices, edges on the axes
        if polygon_problem(pts):
            continue
        for _ in range(60):
            i = rng.randrange(len(pts))
            (x1, y1), (x2, y2) = pts[i], pts[(i + 1) % len(pts)]
            f = rng.choice([0.0, 0.5, 1.0, rng.random()])
            off = rng.choice([0.0, 0.0, 1e-10, -1e-10, 1e-9, -1e-9, 2e-9, 1e-6, scale * rng.uniform(-1, 1)])
            p = (x1 + f * (x2 - x1) + off, y1 + f * (y2 - y1) + rng.choice([0.0, off]))
            if rng.random() < 0.2:
                p = (p[0], float(y1))  # level with a vertex: the half-open rule of the crossing count
            want = _reference_contains(pts, p)
            assert contains(pts, p) == want, (pts, p)
            compared += 1
            on_boundary += want
    assert compared > 10000 and on_boundary > 2000


def test_remembered_verdicts_are_the_rules_verdicts():
    """Validity and convexity are remembered per polygon: the answer from the memory (second ask)
    is the rules' own, on valid, crossing, repeated-vertex and collinear polygons."""
    import random

    from hail.geometry import _Checker

    rng = random.Random(77)
    kinds = set()
    for _ in range(400):
        n = rng.randint(3, 7)
        pts = [(float(rng.randint(-4, 4)), float(rng.randint(-4, 4))) for _ in range(n)]
        checker = _Checker(list(pts))
        want_problem = checker.problem()
        want_convex = want_problem is None and checker.convex()
        for _ in range(2):
            assert polygon_problem(pts) == want_problem, pts
            assert is_convex(pts) == want_convex, pts
        kinds.add((want_problem or "valid").split(" ")[0] + str(want_convex))
    assert len(kinds) >= 4  # valid convex, valid concave and several kinds of problem


def test_a_remembered_polygon_names_the_callers_own_coordinates():
    # The same values twice, a zero's sign apart: each message shows the vertices as given.
    assert polygon_problem([(0.0, 0.0), (0.0, 0.0), (1.0, 1.0)]).endswith("same point (0, 0) (expected distinct vertices)")
    assert "same point (-0, 0)" in polygon_problem([(-0.0, 0.0), (-0.0, 0.0), (1.0, 1.0)])
