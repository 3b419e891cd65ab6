"""Speed limits and the geofence: checked before any command reaches a driver.

A command outside the bounds is rejected with a reason, never silently clipped,
unless the configuration sets ``clip``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import CommandRejected, Reason
from .types import Vec3


def _point_in_polygon(x: float, y: float, poly: tuple[tuple[float, float], ...]) -> bool:
    """Even-odd ray casting; points on an edge count as inside."""
    inside = False
    n = len(poly)
    for i in range(n):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % n]
        if _on_segment(x, y, x1, y1, x2, y2):
            return True
        if (y1 > y) != (y2 > y):
            x_cross = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if x < x_cross:
                inside = not inside
    return inside


def _on_segment(px, py, x1, y1, x2, y2, eps=1e-9) -> bool:
    cross = (x2 - x1) * (py - y1) - (y2 - y1) * (px - x1)
    if abs(cross) > eps * max(1.0, math.hypot(x2 - x1, y2 - y1)):
        return False
    return min(x1, x2) - eps <= px <= max(x1, x2) + eps and min(y1, y2) - eps <= py <= max(y1, y2) + eps


def _segments_cross(a, b, c, d) -> bool:
    """True when segment ab properly crosses segment cd (touching does not count)."""

    def orient(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    return o1 * o2 < 0 and o3 * o4 < 0


def _closest_on_segment(px, py, x1, y1, x2, y2) -> tuple[float, float]:
    dx, dy = x2 - x1, y2 - y1
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0 else max(0.0, min(1.0, ((px - x1) * dx + (py - y1) * dy) / length2))
    return x1 + t * dx, y1 + t * dy


@dataclass(frozen=True)
class Geofence:
    """A horizontal polygon (local ENU metres) and an altitude band (local up, metres)."""

    polygon: tuple[tuple[float, float], ...]
    altitude_min_m: float = -math.inf
    altitude_max_m: float = math.inf

    @classmethod
    def from_geodetic(cls, frame, polygon_deg, altitude_min_m=-math.inf, altitude_max_m=math.inf) -> "Geofence":
        """Polygon vertices as (lat, lon) degrees; converted to the frame's local plane."""
        alt = frame.origin.alt_m
        pts = tuple(frame.to_enu((lat, lon, alt))[:2] for lat, lon in polygon_deg)
        return cls(pts, altitude_min_m, altitude_max_m)

    def contains(self, p) -> bool:
        return self.altitude_min_m <= p[2] <= self.altitude_max_m and _point_in_polygon(p[0], p[1], self.polygon)

    def contains_geodetic(self, frame, point) -> bool:
        return self.contains(frame.to_enu(point))

    def contains_path(self, a, b) -> bool:
        """Both ends inside and the straight path never crosses the boundary."""
        if not (self.contains(a) and self.contains(b)):
            return False
        n = len(self.polygon)
        return not any(_segments_cross(a, b, self.polygon[i], self.polygon[(i + 1) % n]) for i in range(n))

    def clip(self, p) -> Vec3:
        """The nearest point inside the fence (for configurations that ask for clipping)."""
        z = min(max(p[2], self.altitude_min_m), self.altitude_max_m)
        if _point_in_polygon(p[0], p[1], self.polygon):
            return Vec3(p[0], p[1], z)
        n = len(self.polygon)
        best = min(
            (_closest_on_segment(p[0], p[1], *self.polygon[i], *self.polygon[(i + 1) % n]) for i in range(n)),
            key=lambda q: (q[0] - p[0]) ** 2 + (q[1] - p[1]) ** 2,
        )
        return Vec3(best[0], best[1], z)

    def exit_time_s(self, p, v) -> float:
        """How long a vehicle at ``p`` moving at constant ``v`` stays inside (inf if forever, 0 if outside)."""
        if not self.contains(p):
            return 0.0
        t_exit = math.inf
        if v[2] > 0:
            t_exit = (self.altitude_max_m - p[2]) / v[2]
        elif v[2] < 0:
            t_exit = (self.altitude_min_m - p[2]) / v[2]
        if v[0] or v[1]:
            n = len(self.polygon)
            for i in range(n):
                (x1, y1), (x2, y2) = self.polygon[i], self.polygon[(i + 1) % n]
                ex, ey = x2 - x1, y2 - y1
                denom = v[0] * ey - v[1] * ex
                if denom == 0:
                    continue
                t = ((x1 - p[0]) * ey - (y1 - p[1]) * ex) / denom
                u = ((x1 - p[0]) * v[1] - (y1 - p[1]) * v[0]) / denom
                if t > 1e-12 and -1e-12 <= u <= 1 + 1e-12:
                    t_exit = min(t_exit, t)
        return max(0.0, t_exit)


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
        """Return the (possibly clipped) target and speed, or raise ``CommandRejected``."""
        lim = self.limits
        if speed_m_s > lim.max_speed_m_s:
            if not lim.clip:
                raise CommandRejected(
                    Reason.SPEED_LIMIT, f"speed {speed_m_s:g} m/s above limit {lim.max_speed_m_s:g} m/s", "goto"
                )
            speed_m_s = lim.max_speed_m_s
        fence = self.geofence
        if fence is not None:
            if lim.clip and not fence.contains(target):
                target = fence.clip(target)
            if not fence.contains(target):
                raise CommandRejected(Reason.OUT_OF_BOUNDS, f"target {_fmt(target)} outside the geofence", "goto")
            if origin is not None and fence.contains(origin) and not fence.contains_path(origin, target):
                raise CommandRejected(Reason.OUT_OF_BOUNDS, f"path to {_fmt(target)} leaves the geofence", "goto")
        return target, speed_m_s

    def check_velocity(self, v: Vec3) -> Vec3:
        lim = self.limits
        speed = v.norm()
        if speed > lim.max_speed_m_s or abs(v[2]) > lim.max_vertical_speed_m_s:
            if not lim.clip:
                raise CommandRejected(
                    Reason.SPEED_LIMIT,
                    f"velocity {_fmt(v)} m/s above limit {lim.max_speed_m_s:g} m/s "
                    f"(vertical {lim.max_vertical_speed_m_s:g})",
                    "set_velocity",
                )
            vz = max(-lim.max_vertical_speed_m_s, min(lim.max_vertical_speed_m_s, v[2]))
            v = Vec3(v[0], v[1], vz)
            k = min(1.0, lim.max_speed_m_s / v.norm()) if v.norm() > 0 else 1.0
            v = v.scale(k)
        return v


def _fmt(p) -> str:
    return "(" + ", ".join(f"{c:.2f}" for c in p) + ")"
