"""The rendezvous schedule, derived by every vehicle from a shared secret alone (no message).

Rendezvous k is drawn from ``HMAC-SHA256(secret, "hail.aggregation/1" || k)``: a keyed pseudo-random
function, so a vehicle holding the secret computes the same (edge, theta, phi, r scale, wait) as every
other, and an observer without the secret cannot predict where or when the next meeting is (unlike a
seeded generator, whose seed can be guessed or searched). The 32 bytes of one rendezvous give five
independent 48-bit uniforms.

- the edges are taken in turn around the polygon of user nodes, from a first edge drawn for k = 0, so a
  packet born at an edge's first vertex reaches every vertex (long side, short side, long side on a
  rectangle);
- theta in [-pi/2, pi/2) and phi in [-pi, pi) place the meeting point on the ellipsoid of eq. (9);
- r = scale x (half the edge), scale in [r_scale_min, 1]: the paper's r (the distance from a vehicle at
  its vertex to the point halfway to its counterpart), altered over time;
- wait in [wait_min_s, wait_max_s]: how long after the previous pair is back at its vertices (which every
  vehicle sees: positions are known to all, as by the paper's motion capture) the pair sets off.
"""

from __future__ import annotations

import hashlib
import hmac
import math
from dataclasses import dataclass

DOMAIN = b"hail.aggregation/1"
_UNIT = float(1 << 48)


@dataclass(frozen=True)
class Rendezvous:
    index: int
    edge: int  # the pair: vertices edge and edge + 1 (cyclic)
    theta: float
    phi: float
    r_scale: float
    wait_s: float


def uniforms(secret: bytes, index: int) -> list[float]:
    """Five uniforms in [0, 1) for rendezvous ``index``, from the keyed PRF."""
    digest = hmac.new(secret, DOMAIN + index.to_bytes(8, "big"), hashlib.sha256).digest()
    return [int.from_bytes(digest[6 * i: 6 * i + 6], "big") / _UNIT for i in range(5)]


class Schedule:
    """Rendezvous k of a polygon of ``edges`` edges; computed on demand, cached."""

    def __init__(self, secret: bytes, edges: int, r_scale_min: float = 1.0, wait_min_s: float = 0.0,
                 wait_max_s: float = 0.0):
        if not secret:
            raise ValueError("the rendezvous secret is empty")
        if edges < 2:
            raise ValueError(f"a schedule needs at least two edges (got {edges})")
        self._secret = bytes(secret)
        self.edges = edges
        self.r_scale_min = r_scale_min
        self.wait_min_s = wait_min_s
        self.wait_max_s = wait_max_s
        self._first_edge = int(uniforms(self._secret, 0)[4] * edges) % edges
        self._cache: dict[int, Rendezvous] = {}

    def __getitem__(self, index: int) -> Rendezvous:
        rv = self._cache.get(index)
        if rv is None:
            u = uniforms(self._secret, index)
            rv = self._cache[index] = Rendezvous(
                index=index,
                edge=(self._first_edge + index) % self.edges,
                theta=-math.pi / 2 + math.pi * u[0],
                phi=-math.pi + 2 * math.pi * u[1],
                r_scale=self.r_scale_min + (1.0 - self.r_scale_min) * u[2],
                wait_s=self.wait_min_s + (self.wait_max_s - self.wait_min_s) * u[3],
            )
        return rv

    def first(self, count: int) -> list[Rendezvous]:
        return [self[k] for k in range(count)]


def edge_frame(a, b) -> tuple[tuple, tuple, tuple]:
    """Unit axes of an edge's ellipsoid: x along the edge (a to b), y horizontal across it, z completing
    the right-handed frame (up for a level edge)."""
    ex = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
    n = math.hypot(*ex)
    if n == 0:
        raise ValueError("the two vertices of an edge coincide")
    ex = (ex[0] / n, ex[1] / n, ex[2] / n)
    h = math.hypot(ex[0], ex[1])
    ey = (-ex[1] / h, ex[0] / h, 0.0) if h > 1e-12 else (0.0, 1.0, 0.0)  # up x ex, normalised
    ez = (ex[1] * ey[2] - ex[2] * ey[1], ex[2] * ey[0] - ex[0] * ey[2], ex[0] * ey[1] - ex[1] * ey[0])
    return ex, ey, ez


def meeting_point(a, b, theta: float, phi: float, r_m: float, axes=(1.0, 0.5, 0.2)):
    """Eq. (9): the point on the ellipsoid centred halfway between vertices ``a`` and ``b``, the major
    axis along the edge: offsets r a cos(theta) sin(phi), r b sin(theta) sin(phi), r c cos(phi)."""
    ex, ey, ez = edge_frame(a, b)
    ka, kb, kc = axes
    u = r_m * ka * math.cos(theta) * math.sin(phi)
    v = r_m * kb * math.sin(theta) * math.sin(phi)
    w = r_m * kc * math.cos(phi)
    c = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, (a[2] + b[2]) / 2)
    return tuple(c[i] + u * ex[i] + v * ey[i] + w * ez[i] for i in range(3))


def extremes(a, b, r_m: float, axes=(1.0, 0.5, 0.2)) -> list[tuple]:
    """The corners of the box around an edge's ellipsoid (for checking it against the geofence)."""
    ex, ey, ez = edge_frame(a, b)
    c = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, (a[2] + b[2]) / 2)
    out = []
    for su in (-1, 1):
        for sv in (-1, 1):
            for sw in (-1, 1):
                u, v, w = su * r_m * axes[0], sv * r_m * axes[1], sw * r_m * axes[2]
                out.append(tuple(c[i] + u * ex[i] + v * ey[i] + w * ez[i] for i in range(3)))
    return out
