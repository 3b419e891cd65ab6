"""The potential fields of section IV: the bivariate normal hill (eq. 5), its tails cut off
(eqs. 6 and 7), and the commanded velocity as the scaled, limited sum of gradients (eq. 8).

The hill centred on c, ``f(p) = exp(-kappa |p - c|^2)``, has the gradient
``grad f = -2 kappa (p - c) f``. With the paper's kappa = 0.001 m^-2 the hill is about 22 m wide,
so on a rectangle of a few metres ``grad f`` is nearly ``-2 kappa (p - c)``: a proportional
field, which is why a gain (``attraction_gain``) is needed to turn it into a velocity.

The tails are cut off at the hill's values eps and 1 - eps (eps = 0.0001):
- attraction (the user node's vertex, or the meeting point) acts wherever f > eps, i.e. within
  ``far_cutoff_m(kappa, eps)`` (96 m for the paper's values) and not beyond;
- repulsion between vehicles acts only where the neighbour's hill is above 1 - eps, i.e. within
  ``near_cutoff_m(kappa, eps)`` (0.316 m for the paper's values): vehicles at their vertices do
  not push each other, and two vehicles closing in on a meeting point cannot come nearer than
  about that distance.
The eq. (8) factor (S_out - S_in) = 1 - 2 eps weighs every neighbour term.
"""

from __future__ import annotations

import math

Vec = tuple[float, float, float]


def hill(p: Vec, c: Vec, kappa: float) -> float:
    """Eq. (5): the bivariate normal hill centred on ``c``, at ``p``."""
    dx, dy, dz = p[0] - c[0], p[1] - c[1], p[2] - c[2]
    return math.exp(-kappa * (dx * dx + dy * dy + dz * dz))


def hill_gradient(p: Vec, c: Vec, kappa: float) -> tuple[float, Vec]:
    """The hill's value and its partial derivatives (d_x, d_y, d_z) at ``p``."""
    dx, dy, dz = p[0] - c[0], p[1] - c[1], p[2] - c[2]
    f = math.exp(-kappa * (dx * dx + dy * dy + dz * dz))
    k = -2.0 * kappa * f
    return f, (k * dx, k * dy, k * dz)


def near_cutoff_m(kappa: float, eps: float) -> float:
    """Distance at which the hill falls to 1 - eps: repulsion acts only nearer than this."""
    return math.sqrt(-math.log1p(-eps) / kappa)


def far_cutoff_m(kappa: float, eps: float) -> float:
    """Distance at which the hill falls to eps: attraction acts only nearer than this."""
    return math.sqrt(math.log(1.0 / eps) / kappa)


def attraction(p: Vec, goal: Vec, kappa: float, eps: float) -> Vec:
    """Climb the goal's hill: its gradient, zero in the far tail (f <= eps)."""
    f, g = hill_gradient(p, goal, kappa)
    return g if f > eps else (0.0, 0.0, 0.0)


def repulsion(p: Vec, other: Vec, kappa: float, eps: float) -> Vec:
    """Descend a neighbour's hill: minus its gradient, only where f >= 1 - eps (near tail)."""
    f, g = hill_gradient(p, other, kappa)
    if f < 1.0 - eps:
        return (0.0, 0.0, 0.0)
    w = 1.0 - 2.0 * eps  # eq. (8): S_out - S_in
    return (-w * g[0], -w * g[1], -w * g[2])


def field_velocity(p: Vec, goal: Vec | None, others, kappa: float, eps: float, attraction_gain: float,
                   repulsion_gain: float) -> Vec:
    """The unlimited velocity: ``attraction_gain`` x the goal's gradient plus ``repulsion_gain`` x the
    sum of the neighbours' cut-off gradients (``goal`` None: no attraction, as while a user node's
    force is zero and no meeting point exists)."""
    vx = vy = vz = 0.0
    if goal is not None:
        a = attraction(p, goal, kappa, eps)
        vx, vy, vz = attraction_gain * a[0], attraction_gain * a[1], attraction_gain * a[2]
    for q in others:
        r = repulsion(p, q, kappa, eps)
        vx += repulsion_gain * r[0]
        vy += repulsion_gain * r[1]
        vz += repulsion_gain * r[2]
    return (vx, vy, vz)


def limit(v: Vec, max_speed_m_s: float, max_vertical_speed_m_s: float = math.inf) -> Vec:
    """Scale ``v`` down (its direction kept) until its speed and its vertical part are within the bounds."""
    speed = math.hypot(*v)
    k = 1.0
    if speed > max_speed_m_s:
        k = max_speed_m_s / speed
    if abs(v[2]) * k > max_vertical_speed_m_s:
        k = max_vertical_speed_m_s / abs(v[2])
    if k == 1.0:
        return v
    # a hair under: the bounds recompute the norm, and rounding must not exceed the limit
    k *= 1 - 1e-12
    return (v[0] * k, v[1] * k, v[2] * k)
