"""The high-level commander's trajectories as shared-model Motions.

The firmware plans takeoff, land and go_to as one 7th-order polynomial per axis
(``piecewise_plan_7th_order_no_jerk``): from the current position, velocity and
acceleration (jerk 0) to the target at rest (velocity, acceleration and jerk 0) in
exactly the commanded duration. Here that polynomial is cut into constant-acceleration
segments (``hail.model.kinematics.Segment``) whose knots lie on it, one per 50 ms, so the
vehicle model, ground contact included, flies it unchanged; the last segment starts at
``t0 + duration`` exactly on the target, so a go_to of duration d arrives at d. The
``linear`` go_to flag is a straight line at constant speed.
"""

from __future__ import annotations

import math

from hail.model.kinematics import Motion, Segment, plan_goto
from hail.types import Vec3

_STILL = Vec3()
SEGMENT_S = 0.05  # one segment per 50 ms of trajectory
MAX_SEGMENTS = 400


def _inverse4(m: list[list[float]]) -> list[list[float]]:
    n = 4
    a = [row[:] + [1.0 if i == j else 0.0 for j in range(n)] for i, row in enumerate(m)]
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(a[r][c]))
        a[c], a[p] = a[p], a[c]
        k = a[c][c]
        a[c] = [x / k for x in a[c]]
        for r in range(n):
            if r != c:
                f = a[r][c]
                a[r] = [x - f * y for x, y in zip(a[r], a[c])]
    return [row[n:] for row in a]


# rows: the value and first three derivatives at tau = 1 of tau^4 .. tau^7
_END = _inverse4([[1.0, 1.0, 1.0, 1.0], [4.0, 5.0, 6.0, 7.0], [12.0, 20.0, 30.0, 42.0],
                  [24.0, 60.0, 120.0, 210.0]])


def _coefficients(p0: float, v0: float, a0: float, p1: float, duration_s: float) -> list[float]:
    """Coefficients c0..c7 of x(tau), tau = t / duration in [0, 1]."""
    d = duration_s
    c0, c1, c2, c3 = p0, v0 * d, 0.5 * a0 * d * d, 0.0
    # at tau = 1 the known low-order part contributes to each of the four end conditions
    rhs = [p1 - (c0 + c1 + c2 + c3), -(c1 + 2 * c2 + 3 * c3), -(2 * c2 + 6 * c3), -(6 * c3)]
    high = [sum(_END[i][j] * rhs[j] for j in range(4)) for i in range(4)]
    return [c0, c1, c2, c3, *high]


def _eval(c: list[float], tau: float, d: float) -> tuple[float, float]:
    p = v = 0.0
    for k in range(7, -1, -1):
        p = p * tau + c[k]
    for k in range(7, 0, -1):
        v = v * tau + k * c[k]
    return p, v / d


class Polynomial:
    """The 3-axis 7th-order trajectory from (p0, v0, a0) to ``target`` at rest in ``duration_s``."""

    def __init__(self, p0: Vec3, v0: Vec3, a0: Vec3, target: Vec3, duration_s: float):
        if not (duration_s > 0 and math.isfinite(duration_s)):
            raise ValueError(f"duration must be positive, got {duration_s!r}")
        self.duration_s = duration_s
        self.target = Vec3(*target)
        self._c = [_coefficients(p0[i], v0[i], a0[i], target[i], duration_s) for i in range(3)]

    def state(self, dt_s: float) -> tuple[Vec3, Vec3]:
        tau = min(max(dt_s / self.duration_s, 0.0), 1.0)
        (px, vx), (py, vy), (pz, vz) = (_eval(c, tau, self.duration_s) for c in self._c)
        return Vec3(px, py, pz), Vec3(vx, vy, vz)

    def motion(self, t0_s: float) -> Motion:
        d = self.duration_s
        n = max(4, min(MAX_SEGMENTS, math.ceil(d / SEGMENT_S)))
        h = d / n
        k = 2.0 / (h * h)
        segs = []
        p, v = self.state(0.0)
        for i in range(n):
            p1, v1 = self.state((i + 1) * h) if i < n - 1 else (self.target, _STILL)
            # the acceleration that lands exactly on the next knot: the positions at the knots are
            # the polynomial's; in between they stray from it by micrometres
            a = Vec3((p1.x - p.x - v.x * h) * k, (p1.y - p.y - v.y * h) * k, (p1.z - p.z - v.z * h) * k)
            segs.append(Segment(t0_s + i * h, p, v, a, t0_s + (i + 1) * h))
            p, v = p1, v1
        segs.append(Segment(t0_s + d, self.target, _STILL, _STILL))
        return Motion(tuple(segs))


def smooth(t0_s: float, p0: Vec3, v0: Vec3, target: Vec3, duration_s: float, a0: Vec3 = _STILL) -> Motion:
    """The firmware's go_to / takeoff / land shape, arriving at ``target`` at ``t0_s + duration_s``."""
    if Vec3(*p0).dist(target) == 0.0 and Vec3(*v0).norm() == 0.0:
        return Motion((Segment(t0_s, Vec3(*target), _STILL, _STILL),))
    return Polynomial(p0, v0, a0, target, duration_s).motion(t0_s)


def linear(t0_s: float, p0: Vec3, target: Vec3, duration_s: float) -> Motion:
    """The ``linear`` go_to: constant speed along the line, arriving at ``t0_s + duration_s``."""
    d = Vec3(*p0).dist(target)
    if d == 0.0:
        return Motion((Segment(t0_s, Vec3(*target), _STILL, _STILL),))
    return plan_goto(t0_s, p0, _STILL, target, d / duration_s)
