"""Speed limits and the geofence: checked before any command reaches a driver.

A command outside the bounds is rejected with a reason, never silently clipped,
unless the configuration sets ``clip``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

from . import geometry
from .errors import CommandRejected, Reason
from .geometry import orient as _orient
from .types import Vec3

_point_in_polygon = geometry.contains


def _pieces_inside(a, b, poly) -> bool:
    """Is every piece of segment ab between its contacts with the boundary inside (tested at its middle)?"""
    dx, dy = b[0] - a[0], b[1] - a[1]
    ss = {0.0, 1.0}
    n = len(poly)
    for i in range(n):
        (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % n]
        ex, ey = x2 - x1, y2 - y1
        wx, wy = x1 - a[0], y1 - a[1]
        denom = dx * ey - dy * ex
        if denom != 0:
            if -1e-9 <= (wx * dy - wy * dx) / denom <= 1 + 1e-9:
                ss.add((wx * ey - wy * ex) / denom)
        elif dx or dy:  # parallel: split where the edge's ends project onto the path
            ll = dx * dx + dy * dy
            ss.add((wx * dx + wy * dy) / ll)
            ss.add(((x2 - a[0]) * dx + (y2 - a[1]) * dy) / ll)
    ts = sorted(s for s in ss if 0.0 <= s <= 1.0)
    return all(_point_in_polygon(poly, (a[0] + dx * (s0 + s1) / 2, a[1] + dy * (s0 + s1) / 2))
               for s0, s1 in zip(ts, ts[1:]))


_UNROLL_EDGES = 64  # a convex fence of at most this many edges gets its exit time and containment as generated code

# A point this far inside every edge of a convex fence (relative to the fence's largest coordinate)
# is inside by the ray casting too: far beyond the rounding of either test.
_DEEP = 1e-8


def _side(det: float, tol: float) -> int:
    return 0 if abs(det) <= tol else (1 if det > 0 else -1)


def _literal(value: float) -> str:
    """A finite float as source text that reads back as that very float (its ``repr``)."""
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"no literal for {value!r}")
    return f"({value!r})"


@dataclass(frozen=True)
class Geofence:
    """A horizontal polygon (local ENU metres) and an altitude band (local up, metres)."""

    polygon: tuple[tuple[float, float], ...]
    altitude_min_m: float = -math.inf
    altitude_max_m: float = math.inf

    def __post_init__(self):
        # A degenerate or self-crossing polygon would contain everything, or the convex and the general
        # containment tests would disagree: refuse it here, whoever builds the fence.
        object.__setattr__(self, "polygon", geometry.check_polygon(self.polygon, "geofence polygon"))
        lo, hi = self.altitude_min_m, self.altitude_max_m
        if math.isnan(lo) or math.isnan(hi) or not lo < hi:
            raise ValueError(f"geofence altitude band: altitude_min_m {lo:g} must be below altitude_max_m {hi:g}")

    @classmethod
    def from_geodetic(cls, frame, polygon_deg, altitude_min_m=-math.inf, altitude_max_m=math.inf) -> "Geofence":
        """Polygon vertices as (lat, lon) degrees; converted to the frame's local plane at the origin's altitude."""
        # Simplicity is checked on the local plane (by the constructor): in degrees a fence across the
        # antimeridian would look self-crossing. Degrees are checked here only for what projection hides.
        for i, vertex in enumerate(polygon_deg):
            lat, lon = vertex
            if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
                raise ValueError(f"geofence polygon: vertex {i} ({lat:g}, {lon:g}) is not a latitude and "
                                 "longitude in degrees (expected finite, lat in [-90, 90], lon in [-180, 180])")
        alt = frame.origin.alt_m
        pts = tuple(frame.to_enu((lat, lon, alt))[:2] for lat, lon in polygon_deg)
        return cls(pts, altitude_min_m, altitude_max_m)

    @functools.cached_property
    def _convex_edges(self) -> tuple | None:
        """For a convex fence: (x1, y1, dx, dy, tolerance) per edge, oriented so inside is >= 0."""
        if not self.convex:
            return None
        poly, n = self.polygon, len(self.polygon)
        sign = 1.0 if geometry.signed_area(poly) >= 0 else -1.0
        edges = []
        for i in range(n):
            (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % n]
            dx, dy = (x2 - x1) * sign, (y2 - y1) * sign
            edges.append((x1, y1, dx, dy, 1e-9 * max(1.0, math.hypot(dx, dy))))
        return tuple(edges)

    @functools.cached_property
    def _edge_vectors(self) -> tuple:
        """(x1, y1, x2 - x1, y2 - y1) per edge, in order (what ``exit_time_s`` intersects with)."""
        poly, n = self.polygon, len(self.polygon)
        return tuple((poly[i][0], poly[i][1], poly[(i + 1) % n][0] - poly[i][0], poly[(i + 1) % n][1] - poly[i][1])
                     for i in range(n))

    def __getstate__(self) -> dict:
        """The fields only: what is derived from them (generated code among it) is derived again."""
        return {f.name: self.__dict__[f.name] for f in dataclasses.fields(self)}

    def contains(self, p) -> bool:
        fn = self._contains_fn
        if fn is not None and type(self).contains is Geofence.contains:
            self.__dict__["contains"] = fn  # shadows this method on the instance: later calls go straight to it
            return fn(p)
        return self._contains(p)

    def _contains(self, p) -> bool:
        """``contains``, the loop (what the generated function unrolls)."""
        if not self.altitude_min_m <= p[2] <= self.altitude_max_m:
            return False
        edges = self._convex_edges
        if edges is None:
            return _point_in_polygon(self.polygon, p)
        x, y = p[0], p[1]
        for x1, y1, dx, dy, tol in edges:  # inside (or on) every edge's left side
            if dx * (y - y1) - dy * (x - x1) < -tol:
                return False
        return True

    def contains_geodetic(self, frame, point) -> bool:
        return self.contains(frame.to_enu(point))

    def contains_path(self, a, b) -> bool:
        """Both ends inside and the straight path never crosses the boundary."""
        if not (self.contains(a) and self.contains(b)):
            return False
        return not self._path_crosses_boundary(a, b)

    @functools.cached_property
    def convex(self) -> bool:
        """A convex fence holds every straight path between two points it holds."""
        return geometry.is_convex(self.polygon)

    @functools.cached_property
    def _tol_m(self) -> float:
        """Distances below this count as zero: a point this close to an edge is on it (as for ``contains``)."""
        xs, ys = [p[0] for p in self.polygon], [p[1] for p in self.polygon]
        return geometry.EPS * max(1.0, max(xs) - min(xs), max(ys) - min(ys))

    def _path_crosses_boundary(self, a, b) -> bool:
        if self.convex:  # callers have checked both ends are inside
            return False
        poly = self.polygon
        n = len(poly)
        tol = self._tol_m
        ab_tol = tol * math.hypot(b[0] - a[0], b[1] - a[1])
        touches = False
        for i in range(n):
            c, d = poly[i], poly[(i + 1) % n]
            # Sides within the tolerance are "on the line": a target on an edge (say, beside a vertex in
            # the middle of a straight edge) must not cross that edge by a rounding error.
            o12 = _side(_orient(a, b, c), ab_tol) * _side(_orient(a, b, d), ab_tol)
            if o12 > 0:
                continue  # the edge lies on one side of the path
            cd_tol = tol * math.hypot(d[0] - c[0], d[1] - c[1])
            o34 = _side(_orient(c, d, a), cd_tol) * _side(_orient(c, d, b), cd_tol)
            if o34 > 0:
                continue
            if o12 < 0 and o34 < 0:
                return True  # a proper crossing
            touches = True  # a vertex on the path, or an end of the path on an edge
        # Without a proper crossing a path can still leave a concave fence through a vertex, or from a
        # point on the boundary: then look at the pieces between its contacts with the boundary.
        return touches and not _pieces_inside(a, b, poly)

    def clip(self, p) -> Vec3:
        """The nearest point inside the fence (for configurations that ask for clipping)."""
        z = min(max(p[2], self.altitude_min_m), self.altitude_max_m)
        if _point_in_polygon(self.polygon, p):
            return Vec3(p[0], p[1], z)
        best = geometry.closest_on_boundary(self.polygon, p)
        return Vec3(best[0], best[1], z)

    def exit_time_s(self, p, v) -> float:
        """How long a vehicle at ``p`` moving at constant ``v`` stays inside (inf if forever, 0 if outside)."""
        fn = self._exit_time_fn
        if fn is not None:
            return fn(p, v)
        edges = self._exit_edges
        if edges is not None:
            return self._convex_exit_time_s(edges, p, v)
        if not self.contains(p):
            return 0.0
        return self._exit_time_inside_s(p, v)

    @functools.cached_property
    def _exit_edges(self) -> tuple | None:
        """For a convex fence: (x1, y1, ex, ey, sign, -tolerance) per edge, in order: the edge vector as
        ``_edge_vectors`` has it, and ``_convex_edges``' orientation and tolerance."""
        convex = self._convex_edges
        if convex is None:
            return None
        sign = 1.0 if geometry.signed_area(self.polygon) >= 0 else -1.0  # as _convex_edges orients
        return tuple((x1, y1, ex, ey, sign, -c[4]) for (x1, y1, ex, ey), c in zip(self._edge_vectors, convex))

    @functools.cached_property
    def _contains_fn(self):
        """``contains`` of a convex fence as a function ``(p)`` generated for this fence: the edge loop
        unrolled with each edge's numbers written in (a float's ``repr`` reads back as that float), the same
        expressions in the same order. None for a concave fence, or one of more than ``_UNROLL_EDGES`` edges."""
        edges = self._convex_edges
        if edges is None or len(edges) > _UNROLL_EDGES:
            return None
        scope = {"lo_m": self.altitude_min_m, "hi_m": self.altitude_max_m}
        tests = "".join(f"    if {_literal(dx)} * (y - {_literal(y1)}) - {_literal(dy)} * (x - {_literal(x1)}) < "
                        f"{_literal(-tol)}:\n        return False\n" for x1, y1, dx, dy, tol in edges)
        src = ("def contains(p):\n"
               "    if not lo_m <= p[2] <= hi_m:\n"
               "        return False\n"
               "    x, y = p[0], p[1]\n" + tests +
               "    return True\n")
        exec(src, scope)
        return scope["contains"]

    @functools.cached_property
    def _exit_time_fn(self):
        """``exit_time_s`` of a convex fence as a function ``(p, v)`` generated for this fence:
        ``_convex_exit_time_s`` over ``_exit_edges`` and ``_deep_edges`` unrolled, each edge's numbers
        written in as constants. The same expressions in the same order (a float's ``repr`` reads back
        as that float), without the loops' unpacking. None for a concave fence, or one of more than
        ``_UNROLL_EDGES`` edges (the loop then)."""
        edges, deep = self._exit_edges, self._deep_edges
        if edges is None or len(edges) > _UNROLL_EDGES:
            return None
        scope = {"inf": math.inf, "nan": math.nan, "point_in_polygon": _point_in_polygon,
                 "polygon": self.polygon, "lo_m": self.altitude_min_m, "hi_m": self.altitude_max_m}

        def c(value: float) -> str:  # a constant: the float's repr reads back as that very float
            if not math.isfinite(value):  # inf, -inf, nan: no literal; through the scope
                name = f"k{len(scope)}"
                scope[name] = value
                return name
            return _literal(value)

        def crossing(x1, y1, ex, ey, sign, neg_tol) -> str:
            return (f"        wx, wy = {c(x1)} - x, {c(y1)} - y\n"
                    f"        num = wx * {c(ey)} - wy * {c(ex)}\n"
                    f"        if {c(sign)} * num < {c(neg_tol)}:\n"
                    f"            return 0.0\n"
                    f"        denom = vx * {c(ey)} - vy * {c(ex)}\n"
                    f"        if denom:\n"
                    f"            t = num / denom\n"
                    f"            if 1e-12 < t < t_xy and -1e-12 <= (wx * vy - wy * vx) / denom <= 1 + 1e-12:\n"
                    f"                t_xy = t\n")

        def inside(x1, y1, ex, ey, sign, neg_tol) -> str:
            return (f"        if {c(sign)} * (({c(x1)} - x) * {c(ey)} - ({c(y1)} - y) * {c(ex)}) < {c(neg_tol)}:\n"
                    f"            return 0.0\n")

        deep_test = " and ".join(f"{c(dx)} * (qy - {c(y1)}) - {c(dy)} * (qx - {c(x1)}) >= {c(m)}"
                                 for x1, y1, dx, dy, m in deep)
        src = ("def exit_time_s(p, v):\n"
               "    x, y, z = p[0], p[1], p[2]\n"
               "    if not lo_m <= z <= hi_m:\n"
               "        return 0.0\n"
               "    vx, vy, vz = v[0], v[1], v[2]\n"
               "    t_exit = inf\n"
               "    if vz > 0:\n"
               "        t_exit = (hi_m - z) / vz\n"
               "    elif vz < 0:\n"
               "        t_exit = (lo_m - z) / vz\n"
               "    t_xy = inf\n"
               "    if vx or vy:\n"
               + "".join(crossing(*e) for e in edges) +
               "        probe_s = t_xy / 2 if t_xy != inf else 1.0\n"
               "        qx, qy = x + vx * probe_s, y + vy * probe_s\n"
               f"        if not ({deep_test}):\n"
               "            if not point_in_polygon(polygon, (qx, qy)):\n"
               "                return 0.0\n"
               "        if t_xy < t_exit:\n"
               "            t_exit = t_xy\n"
               "    else:\n"
               + "".join(inside(*e) for e in edges) +
               "    return t_exit if t_exit > 0.0 else 0.0\n")
        exec(src, scope)
        return scope["exit_time_s"]

    def _convex_exit_time_s(self, edges, p, v) -> float:
        """``contains(p)`` and ``_exit_time_inside_s`` in one pass over a convex fence's edges.

        ``contains`` tests ``dx * (y - y1) - dy * (x - x1) < -tol`` with (dx, dy) the edge vector times the
        orientation's sign; that is ``sign * num`` bit for bit, num being the crossing's numerator
        ``(x1 - x) * ey - (y1 - y) * ex`` (a difference's negation and a product's order are exact in
        floating point), so the same test and the same crossings in the same arithmetic."""
        x, y, z = p[0], p[1], p[2]
        lo_m, hi_m = self.altitude_min_m, self.altitude_max_m
        if not lo_m <= z <= hi_m:
            return 0.0
        vx, vy, vz = v[0], v[1], v[2]
        t_exit = math.inf
        if vz > 0:
            t_exit = (hi_m - z) / vz
        elif vz < 0:
            t_exit = (lo_m - z) / vz
        t_xy = math.inf
        if vx or vy:
            for x1, y1, ex, ey, sign, neg_tol in edges:
                wx, wy = x1 - x, y1 - y
                num = wx * ey - wy * ex
                if sign * num < neg_tol:
                    return 0.0  # outside this edge: contains(p) is False
                denom = vx * ey - vy * ex
                if denom:
                    t = num / denom
                    if 1e-12 < t < t_xy and -1e-12 <= (wx * vy - wy * vx) / denom <= 1 + 1e-12:
                        t_xy = t
            probe_s = t_xy / 2 if t_xy != math.inf else 1.0  # (t_xy is inf or a finite t > 1e-12)
            qx, qy = x + vx * probe_s, y + vy * probe_s
            for x1, y1, dx, dy, margin in self._deep_edges:  # _xy_inside(qx, qy), inline
                if not dx * (qy - y1) - dy * (qx - x1) >= margin:
                    if not _point_in_polygon(self.polygon, (qx, qy)):
                        return 0.0
                    break
            if t_xy < t_exit:  # min(t_exit, t_xy): t_exit unless t_xy is smaller
                t_exit = t_xy
        else:
            for x1, y1, ex, ey, sign, neg_tol in edges:
                if sign * ((x1 - x) * ey - (y1 - y) * ex) < neg_tol:
                    return 0.0
        return t_exit if t_exit > 0.0 else 0.0  # max(0.0, t_exit): 0.0 also for -0.0 and NaN

    def _exit_time_inside_s(self, p, v) -> float:
        """``exit_time_s`` for a ``p`` known to be inside (``contains(p)``)."""
        t_exit = math.inf
        vz = v[2]
        if vz > 0:
            t_exit = (self.altitude_max_m - p[2]) / vz
        elif vz < 0:
            t_exit = (self.altitude_min_m - p[2]) / vz
        vx, vy = v[0], v[1]
        if vx or vy:
            px, py = p[0], p[1]
            t_xy = math.inf
            for x1, y1, ex, ey in self._edge_vectors:
                denom = vx * ey - vy * ex
                if denom == 0:
                    continue
                wx, wy = x1 - px, y1 - py
                t = (wx * ey - wy * ex) / denom
                # Only a nearer crossing can lower the minimum: the edge's parameter u is needed only then.
                if 1e-12 < t < t_xy and -1e-12 <= (wx * vy - wy * vx) / denom <= 1 + 1e-12:
                    t_xy = t
            # The edge the vehicle sits on is skipped above (t = 0): on the boundary heading out, it leaves now.
            probe_s = t_xy / 2 if math.isfinite(t_xy) else 1.0
            if not self._xy_inside(px + vx * probe_s, py + vy * probe_s):
                return 0.0
            t_exit = min(t_exit, t_xy)
        return max(0.0, t_exit)

    def _xy_inside(self, x: float, y: float) -> bool:
        """``geometry.contains(self.polygon, (x, y))`` (ray casting), answered at once for a point deep
        inside a convex fence."""
        deep = self._deep_edges
        if deep is not None:
            for x1, y1, dx, dy, margin in deep:
                if not dx * (y - y1) - dy * (x - x1) >= margin:
                    break
            else:
                return True
        return _point_in_polygon(self.polygon, (x, y))

    @functools.cached_property
    def _deep_edges(self) -> tuple | None:
        """For a convex fence: (x1, y1, dx, dy, margin) per edge, inside >= 0 as in ``_convex_edges``, and
        margin the edge's length times ``_DEEP_M``: a point that far inside every edge's line is in the
        polygon's kernel (every simple polygon holds its kernel), at least that far from every edge, so
        the ray casting's crossing count (whose rounding is ~1e-15 of the coordinates) finds it inside."""
        edges = self._convex_edges
        if edges is None:
            return None
        deep_m = _DEEP * max(1.0, max(max(abs(x), abs(y)) for x, y in self.polygon))
        return tuple((x1, y1, dx, dy, deep_m * math.hypot(dx, dy)) for x1, y1, dx, dy, _ in edges)


@dataclass(frozen=True)
class Limits:
    """Speed limits in m/s; ``clip`` turns rejection into clipping."""

    max_speed_m_s: float = math.inf
    max_vertical_speed_m_s: float = math.inf
    clip: bool = False


@dataclass(frozen=True)
class Bounds:
    limits: Limits = Limits()
    geofence: Geofence | None = None

    def check_goto(self, origin, target: Vec3, speed_m_s: float) -> tuple[Vec3, float]:
        """Return the (possibly clipped) target and speed, or raise ``CommandRejected``.

        ``origin`` is where the straight path starts (None when unknown: then neither the path
        nor the vertical part of the speed can be checked, only the target and the speed).
        """
        lim = self.limits
        fence = self.geofence
        if lim.clip and fence is not None and not fence.contains(target):
            target = fence.clip(target)
        if speed_m_s > lim.max_speed_m_s:
            if not lim.clip:
                raise CommandRejected(
                    Reason.SPEED_LIMIT, f"speed {speed_m_s:g} m/s above limit {lim.max_speed_m_s:g} m/s", "goto"
                )
            speed_m_s = lim.max_speed_m_s
        if origin is not None and math.isfinite(lim.max_vertical_speed_m_s):  # (no vertical limit: no climb check)
            speed_m_s = self._check_climb(origin, target, speed_m_s)
        if fence is not None:
            if not fence.contains(target):
                raise CommandRejected(Reason.OUT_OF_BOUNDS, f"target {_fmt(target)} outside the geofence", "goto")
            # target is inside (checked above), so this is contains_path without re-testing the ends; a
            # convex fence holds every straight path between two points it holds (no test needed at all)
            if origin is not None and not fence.convex and fence.contains(origin) \
                    and fence._path_crosses_boundary(origin, target):
                raise CommandRejected(Reason.OUT_OF_BOUNDS, f"path to {_fmt(target)} leaves the geofence", "goto")
        return target, speed_m_s

    def _check_climb(self, origin, target, speed_m_s: float) -> float:
        """The speed whose vertical part along the straight path respects the vertical limit."""
        lim = self.limits
        dz = abs(target[2] - origin[2])
        if dz == 0 or not math.isfinite(lim.max_vertical_speed_m_s):
            return speed_m_s
        distance_m = math.hypot(target[0] - origin[0], target[1] - origin[1], target[2] - origin[2])
        vertical_m_s = speed_m_s * (dz / distance_m)
        if vertical_m_s <= lim.max_vertical_speed_m_s:
            return speed_m_s
        if not lim.clip:
            raise CommandRejected(
                Reason.SPEED_LIMIT,
                f"vertical speed {vertical_m_s:g} m/s above limit {lim.max_vertical_speed_m_s:g} m/s "
                f"(speed {speed_m_s:g} m/s, {dz:.2f} m up or down over {distance_m:.2f} m)",
                "goto",
            )
        return lim.max_vertical_speed_m_s * (distance_m / dz)

    def check_velocity(self, v: Vec3) -> Vec3:
        lim = self.limits
        speed = math.hypot(*v)  # v.norm(), without its frame (a command checks this once)
        if speed > lim.max_speed_m_s or abs(v[2]) > lim.max_vertical_speed_m_s:
            if not lim.clip:
                detail = (f"vertical speed {abs(v[2]):g} m/s above limit {lim.max_vertical_speed_m_s:g} m/s"
                          if abs(v[2]) > lim.max_vertical_speed_m_s
                          else f"speed {speed:g} m/s above limit {lim.max_speed_m_s:g} m/s")
                raise CommandRejected(Reason.SPEED_LIMIT, f"velocity {_fmt(v)} m/s: {detail}", "set_velocity")
            vz = max(-lim.max_vertical_speed_m_s, min(lim.max_vertical_speed_m_s, v[2]))
            v = Vec3(v[0], v[1], vz)
            k = min(1.0, lim.max_speed_m_s / v.norm()) if v.norm() > 0 else 1.0
            v = v.scale(k)
        return v


def _fmt(p) -> str:
    return "(" + ", ".join(f"{c:.2f}" for c in p) + ")"
