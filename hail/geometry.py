"""Plane polygons: validation, area, convexity and point containment.

One helper for every polygon in the SDK (the geofence, the experiments' user
layouts), so that they all agree on what a valid polygon is.

A valid polygon here is *simple*: at least three finite, distinct vertices, not all
on one line, and no two edges that cross or touch except neighbouring edges at their
shared vertex. A vertex in the middle of a straight edge is allowed.

Tolerance: a length below ``EPS`` times the polygon's size (the larger side of its
bounding box) counts as zero, so a vertex that close to another is the same vertex,
and a vertex that close to a line is on it. Orientation tests (which side of a line a
vertex lies on, or on it) are evaluated in floating point when the answer is clear by
more than the rounding error (Shewchuk's bound) and in exact rational arithmetic
otherwise, so the verdict never depends on rounding. Coordinates are first
scaled by a power of two (exact), so huge or tiny polygons neither overflow nor
underflow.

Verdicts are remembered per distinct polygon (its float vertices): a sweep validates the same
fence for every run once.
"""

from __future__ import annotations

import functools
import math
from fractions import Fraction
from typing import Iterable, Sequence

Point = tuple[float, float]

#: Lengths below this fraction of the polygon's size count as zero.
EPS = 1e-9

# Shewchuk's bound on the rounding error of the floating-point 2D orientation determinant.
_ORIENT_ERR = (3.0 + 16.0 * 2.0**-53) * 2.0**-53


def polygon_problem(points) -> str | None:
    """None for a valid simple polygon, else one line stating the rule that failed."""
    pts, problem = _as_points(points)
    if problem:
        return problem
    if _is_valid(tuple(pts)):
        return None
    return _Checker(pts).problem()  # the message names the input's own coordinates (a zero's sign too)


@functools.lru_cache(maxsize=256)
def _is_valid(pts: tuple[Point, ...]) -> bool:
    """The verdict of the rules on these float vertices, once per distinct polygon (a sweep builds the
    same fence and users' polygon for every run). The verdict is a function of the values: a zero's
    sign, which the tuple key does not tell apart, changes no comparison of the rules."""
    return _Checker(list(pts)).problem() is None


@functools.lru_cache(maxsize=256)
def _is_convex(pts: tuple[Point, ...]) -> bool:
    checker = _Checker(list(pts))
    return checker.problem() is None and checker.convex()


def check_polygon(points, what: str = "polygon") -> tuple[Point, ...]:
    """The points as float tuples, or ``ValueError("<what>: <problem>")``."""
    problem = polygon_problem(points)
    if problem:
        raise ValueError(f"{what}: {problem}")
    return tuple((float(x), float(y)) for x, y in points)


def is_convex(points) -> bool:
    """A valid simple polygon whose turns all go the same way (straight vertices allowed)."""
    pts, problem = _as_points(points)
    if problem:
        return False
    return _is_convex(tuple(pts))


def signed_area(points) -> float:
    """Shoelace area: positive when the vertices go counter-clockwise."""
    pts = [(float(x), float(y)) for x, y in points]
    n = len(pts)
    if n < 3:
        return 0.0
    x0, y0 = pts[0]  # relative to a vertex: fewer cancellations far from the origin
    twice = math.fsum((pts[i][0] - x0) * (pts[(i + 1) % n][1] - y0) - (pts[(i + 1) % n][0] - x0) * (pts[i][1] - y0)
                      for i in range(n))
    return twice / 2.0


def contains(points: Sequence[Point], xy) -> bool:
    """Point in polygon by even-odd ray casting; a point on an edge counts as inside."""
    # ``on_segment`` inline (the same comparisons, in the same arithmetic): a point on any edge
    # answers True whatever the order the edges are visited in, so each edge is visited once, from
    # the last vertex round, and still from its first vertex to its second.
    x, y = xy[0], xy[1]
    eps = 1e-9
    inside = False
    x1, y1 = points[-1]
    for x2, y2 in points:
        lo_x, hi_x = (x1, x2) if x1 < x2 else (x2, x1)  # min and max (equal values when equal)
        lo_y, hi_y = (y1, y2) if y1 < y2 else (y2, y1)
        if lo_x - eps <= x <= hi_x + eps and lo_y - eps <= y <= hi_y + eps:
            cross = (x2 - x1) * (y - y1) - (y2 - y1) * (x - x1)
            if not abs(cross) > eps * max(1.0, math.hypot(x2 - x1, y2 - y1)):
                return True
        if (y1 > y) != (y2 > y):
            x_cross = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if x < x_cross:
                inside = not inside
        x1, y1 = x2, y2
    return inside


def on_segment(px, py, x1, y1, x2, y2, eps: float = 1e-9) -> bool:
    """Is (px, py) on segment (x1, y1)-(x2, y2), within ``eps`` metres (relative to the edge past 1 m)?"""
    # The cheap bounding-box test first: most edges fail it, and skip the hypot.
    if not (min(x1, x2) - eps <= px <= max(x1, x2) + eps and min(y1, y2) - eps <= py <= max(y1, y2) + eps):
        return False
    cross = (x2 - x1) * (py - y1) - (y2 - y1) * (px - x1)
    return not abs(cross) > eps * max(1.0, math.hypot(x2 - x1, y2 - y1))


def orient(p, q, r) -> float:
    """Twice the signed area of triangle pqr: > 0 when r is left of pq (floating point)."""
    return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])


def closest_on_boundary(points: Sequence[Point], xy) -> Point:
    """The point of the polygon's boundary nearest to ``xy``."""
    n = len(points)
    return min((_closest_on_segment(xy, points[i], points[(i + 1) % n]) for i in range(n)),
               key=lambda q: math.hypot(q[0] - xy[0], q[1] - xy[1]))


def _closest_on_segment(p, a, b) -> Point:
    dx, dy = b[0] - a[0], b[1] - a[1]
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / length2))
    return a[0] + t * dx, a[1] + t * dy


def _as_points(points) -> tuple[list[Point], str | None]:
    try:
        raw = list(points)
    except TypeError:
        return [], f"is not a list of points (got {type(points).__name__})"
    pts = []
    for i, p in enumerate(raw):
        try:
            x, y = p
            pt = (float(x), float(y))
        except (TypeError, ValueError):
            return [], f"vertex {i} is not a point (x, y): {_short(p)}"
        if not (math.isfinite(pt[0]) and math.isfinite(pt[1])):
            return [], f"vertex {i} has a non-finite coordinate {_fmt(pt)} (expected finite numbers)"
        pts.append(pt)
    if len(pts) < 3:
        return [], f"has {len(pts)} vertices (expected at least 3)"
    return pts, None


class _Checker:
    """The validity rules over one polygon, in coordinates scaled by a power of two."""

    def __init__(self, pts: list[Point]):
        biggest = max(max(abs(x), abs(y)) for x, y in pts)
        shift = -math.frexp(biggest)[1] if biggest > 0 else 0
        self.pts = [(math.ldexp(x, shift), math.ldexp(y, shift)) for x, y in pts]  # all in [-1, 1]
        self.orig = pts
        xs, ys = [p[0] for p in self.pts], [p[1] for p in self.pts]
        self.size = max(max(xs) - min(xs), max(ys) - min(ys))
        self.tol_len = EPS * self.size
        self.n = len(pts)

    def problem(self) -> str | None:
        return self._repeated() or self._collinear() or self._crossing()

    def side(self, p, q, r) -> int:
        """Which side of line pq r lies on: 1 left, -1 right, 0 within the tolerance of the line."""
        dx, dy = q[0] - p[0], q[1] - p[1]
        left = dx * (r[1] - p[1])
        right = dy * (r[0] - p[0])
        det = left - right  # |det| / |pq| is r's distance from the line
        err = _ORIENT_ERR * (abs(left) + abs(right))
        limit = self.tol_len * math.hypot(dx, dy)
        if abs(det) > limit * (1 + 1e-12) + err:
            return 1 if det > 0 else -1
        if abs(det) < limit * (1 - 1e-12) - err:
            return 0
        fx, fy = Fraction(q[0]) - Fraction(p[0]), Fraction(q[1]) - Fraction(p[1])
        exact = fx * (Fraction(r[1]) - Fraction(p[1])) - fy * (Fraction(r[0]) - Fraction(p[0]))
        if exact * exact <= Fraction(self.tol_len) ** 2 * (fx * fx + fy * fy):
            return 0
        return 1 if exact > 0 else -1

    def _repeated(self) -> str | None:
        order = sorted(range(self.n), key=lambda i: self.pts[i])
        for k, i in enumerate(order):  # sweep in x: only neighbours within the tolerance can match
            for j in order[k + 1:]:
                if self.pts[j][0] - self.pts[i][0] > self.tol_len:
                    break
                if abs(self.pts[j][1] - self.pts[i][1]) <= self.tol_len:
                    a, b = sorted((i, j))
                    return f"vertices {a} and {b} are the same point {_fmt(self.orig[a])} (expected distinct vertices)"
        return None

    def _collinear(self) -> str | None:
        p0 = self.pts[0]
        far = max(self.pts, key=lambda p: abs(p[0] - p0[0]) + abs(p[1] - p0[1]))
        if all(self.side(p0, far, p) == 0 for p in self.pts):
            return "has zero area: all its vertices lie on one line (expected a polygon with area)"
        return None

    def _edge(self, i) -> tuple[Point, Point]:
        return self.pts[i], self.pts[(i + 1) % self.n]

    def _name(self, i) -> str:
        return f"{i}-{(i + 1) % self.n}"

    def _crossing(self) -> str | None:
        n = self.n
        # Neighbouring edges share a vertex; they must not fold back over each other there.
        for i in range(n):
            a, b = self._edge(i)
            c = self.pts[(i + 2) % n]
            if self.side(a, b, c) == 0 and (b[0] - a[0]) * (c[0] - b[0]) + (b[1] - a[1]) * (c[1] - b[1]) < 0:
                return (f"edges {self._name(i)} and {self._name((i + 1) % n)} overlap "
                        f"(expected a simple polygon: it turns back on itself at vertex {(i + 1) % n})")
        boxes = [self._box(i) for i in range(n)]
        for i in range(n):
            for j in range(i + 2, n):
                if i == 0 and j == n - 1:
                    continue  # neighbours through vertex 0
                bi, bj = boxes[i], boxes[j]
                if bi[0] > bj[2] or bj[0] > bi[2] or bi[1] > bj[3] or bj[1] > bi[3]:
                    continue
                how = self._meet(*self._edge(i), *self._edge(j))
                if how:
                    return (f"edges {self._name(i)} and {self._name(j)} {how} "
                            "(expected a simple polygon: edges meet only at a shared vertex of neighbouring edges)")
        return None

    def _box(self, i) -> tuple[float, float, float, float]:
        (x1, y1), (x2, y2) = self._edge(i)
        t = self.tol_len
        return min(x1, x2) - t, min(y1, y2) - t, max(x1, x2) + t, max(y1, y2) + t

    def _meet(self, a, b, c, d) -> str | None:
        """'cross', 'touch' or None for two segments that share no vertex."""
        o1, o2 = self.side(a, b, c), self.side(a, b, d)
        o3, o4 = self.side(c, d, a), self.side(c, d, b)
        if o1 * o2 < 0 and o3 * o4 < 0:
            return "cross"
        if (o1 == 0 and self._within(c, a, b)) or (o2 == 0 and self._within(d, a, b)) \
                or (o3 == 0 and self._within(a, c, d)) or (o4 == 0 and self._within(b, c, d)):
            return "touch"
        return None

    def _within(self, p, a, b) -> bool:
        """p (known to be on line ab, within the tolerance) lies between a and b."""
        t = self.tol_len
        return min(a[0], b[0]) - t <= p[0] <= max(a[0], b[0]) + t and min(a[1], b[1]) - t <= p[1] <= max(a[1], b[1]) + t

    def convex(self) -> bool:
        n, turns = self.n, set()
        for i in range(n):
            s = self.side(self.pts[i], self.pts[(i + 1) % n], self.pts[(i + 2) % n])
            if s:
                turns.add(s)
        return len(turns) == 1


def _fmt(p) -> str:
    return "(" + ", ".join(f"{c:g}" for c in p) + ")"


def _short(value, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


__all__: Iterable[str] = ["EPS", "polygon_problem", "check_polygon", "is_convex", "signed_area", "contains",
                          "on_segment", "orient", "closest_on_boundary"]
