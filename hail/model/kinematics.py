"""Analytic motion: piecewise constant-acceleration segments and the planners that build them.

Pure functions of time with no event loop, so the simulator evaluates a vehicle
only when asked and the mock and the vehicle emulators use the same planners. Every
planner ends its Motion with an open-ended segment (the steady state that follows the
manoeuvre); ``end_time_s`` is when that steady state begins. ``until_ground`` cuts a
Motion where it meets the ground.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from hail.types import Vec3

INF = math.inf
_STILL = Vec3()
_object_new = object.__new__
_tuple_new = tuple.__new__  # _tuple_new(Vec3, (x, y, z)) is Vec3(x, y, z) without NamedTuple's Python-level __new__


class Segment(NamedTuple):
    """Constant acceleration ``a`` from ``t0_s`` (at ``p0`` moving at ``v0``) until ``t1_s``.

    A named tuple: immutable, and built at the cost of a tuple (planners build one per phase).
    """

    t0_s: float
    p0: Vec3
    v0: Vec3
    a: Vec3
    t1_s: float = INF

    def _dt(self, t_s: float) -> float:
        return min(max(t_s, self.t0_s), self.t1_s) - self.t0_s

    def position_at(self, t_s: float) -> Vec3:
        dt = self._dt(t_s)
        # With v0 = a = 0 this returns p0 bit-for-bit, which makes arrivals exact.
        (px, py, pz), (vx, vy, vz), (ax, ay, az) = self.p0, self.v0, self.a
        h = 0.5 * dt * dt
        return Vec3(px + vx * dt + ax * h, py + vy * dt + ay * h, pz + vz * dt + az * h)

    def velocity_at(self, t_s: float) -> Vec3:
        dt = self._dt(t_s)
        (vx, vy, vz), (ax, ay, az) = self.v0, self.a
        return Vec3(vx + ax * dt, vy + ay * dt, vz + az * dt)

    def state_at(self, t_s: float) -> tuple[Vec3, Vec3]:
        """``(position_at(t_s), velocity_at(t_s))``, the same arithmetic done once."""
        dt = self._dt(t_s)
        (px, py, pz), (vx, vy, vz), (ax, ay, az) = self.p0, self.v0, self.a
        h = 0.5 * dt * dt
        return (Vec3(px + vx * dt + ax * h, py + vy * dt + ay * h, pz + vz * dt + az * h),
                Vec3(vx + ax * dt, vy + ay * dt, vz + az * dt))


_NEVER = math.nan  # an instant no reading equals: nothing evaluated yet


class Motion:
    """Contiguous segments, earliest first. Before the first one the vehicle is at its start;
    after a finite last one it stays still at that segment's end.

    Immutable (``segments`` is read-only), so the state at the latest instant evaluated is kept:
    a driver reads its vehicle several times per instant (the sample, then the next command's start).
    """

    __slots__ = ("_segments", "_at_s", "_at_p", "_at_v")

    def __init__(self, segments: tuple[Segment, ...]):
        if not segments:
            raise ValueError("a Motion needs at least one segment")
        self._segments = segments
        self._at_s = _NEVER  # the instant of _at_p (and of _at_v, unless that is None)
        self._at_p: Vec3 | None = None
        self._at_v: Vec3 | None = None

    @property
    def segments(self) -> tuple[Segment, ...]:
        return self._segments

    def __eq__(self, other):
        if type(other) is not Motion:
            return NotImplemented
        return self._segments == other._segments

    def __hash__(self) -> int:
        return hash((self._segments,))

    def __repr__(self) -> str:
        return f"Motion(segments={self._segments!r})"

    @property
    def start_time_s(self) -> float:
        return self._segments[0].t0_s

    @property
    def end_time_s(self) -> float:
        last = self._segments[-1]
        t1_s = last.t1_s
        return last.t0_s if t1_s == INF or t1_s == -INF else t1_s  # math.isinf, without the call

    def _segment(self, t_s: float, left: bool) -> Segment:
        # Plans hold a handful of segments: a backwards scan beats bisect with a key.
        segments = self._segments
        for seg in reversed(segments):
            if seg.t0_s < t_s or (not left and seg.t0_s == t_s):
                return seg
        return segments[0]

    def _evaluate(self, t_s: float, with_velocity: bool) -> tuple[Vec3, Vec3 | None]:
        """Position (and velocity) at ``t_s``: ``Segment.state_at`` of ``_segment(t_s, left=False)``,
        the same arithmetic inline, kept as the latest instant evaluated."""
        segments = self._segments
        for seg in reversed(segments):
            if seg.t0_s <= t_s:  # _segment's "t0 < t or t0 == t"
                break
        else:
            seg = segments[0]
        t0_s, (px, py, pz), v0, a, t1_s = seg
        (vx, vy, vz), (ax, ay, az) = v0, a
        tc_s = t0_s if t0_s > t_s else t_s  # max(t_s, t0_s), ties and NaN resolved as max does
        dt = (t1_s if t1_s < tc_s else tc_s) - t0_s  # min(.., t1_s) - t0_s: Segment._dt
        h = 0.5 * dt * dt
        p = _tuple_new(Vec3, (px + vx * dt + ax * h, py + vy * dt + ay * h, pz + vz * dt + az * h))
        if not with_velocity:
            v = None
        elif t_s >= t1_s:
            v = _STILL  # past a finite final segment
        elif v0 is _STILL and a is _STILL and -INF < dt < INF:
            v = _STILL  # at rest: 0.0 + 0.0 * dt is 0.0 for any finite dt (the arrival, a hold)
        else:
            v = _tuple_new(Vec3, (vx + ax * dt, vy + ay * dt, vz + az * dt))
        self._at_s, self._at_p, self._at_v = t_s, p, v
        return p, v

    def position_at(self, t_s: float) -> Vec3:
        if t_s == self._at_s:
            return self._at_p  # type: ignore[return-value]
        return self._evaluate(t_s, False)[0]

    def state_at(self, t_s: float) -> tuple[Vec3, Vec3]:
        """``(position_at(t_s), velocity_at(t_s))`` with one segment lookup (every driver sample needs both)."""
        v = self._at_v
        if t_s == self._at_s and v is not None:
            return self._at_p, v  # type: ignore[return-value]
        return self._evaluate(t_s, True)  # type: ignore[return-value]

    def velocity_at(self, t_s: float, left: bool = False) -> Vec3:
        """Velocity at ``t_s``; ``left=True`` gives the limit from before ``t_s``, which
        differs only where the plan changes speed instantly (e.g. an instant stop)."""
        seg = self._segment(t_s, left)
        if t_s > seg.t1_s or (not left and t_s == seg.t1_s):
            return _STILL  # past a finite final segment
        return seg.velocity_at(t_s)


def _positive(value: float, name: str) -> float:
    if not (value > 0 and math.isfinite(value)):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def _still(t0_s: float, p: Vec3) -> Motion:
    return Motion((Segment(t0_s, p, _STILL, _STILL),))


def _along_line(t0_s: float, p0: Vec3, u: Vec3, s0: float, phases, target: Vec3) -> Motion:
    """Consecutive (duration_s, accel_m_s2) phases along unit ``u`` from speed ``s0``, then still at ``target``."""
    # Plain floats, and a phase's start point is built only when a phase follows (the last
    # one ends at the exact target); the arithmetic is that of Vec3's + and scale().
    segs, t, s = [], t0_s, s0
    ux, uy, uz = u
    px, py, pz = p0
    p = p0  # this phase's start point; None until a following phase needs it built
    for dt, acc in phases:
        if dt <= 0:
            continue
        if p is None:
            p = Vec3(px, py, pz)
        segs.append(Segment(t, p, Vec3(ux * s, uy * s, uz * s), Vec3(ux * acc, uy * acc, uz * acc), t + dt))
        k = s * dt + 0.5 * acc * dt * dt
        p, px, py, pz = None, px + ux * k, py + uy * k, pz + uz * k
        s, t = s + acc * dt, t + dt
    segs.append(Segment(t, target, _STILL, _STILL))  # the exact target, not the integrated end
    return Motion(tuple(segs))


def _cruise(t0_s: float, p0: Vec3, ux: float, uy: float, uz: float, vc: float, dt: float, target: Vec3) -> Motion:
    """``_along_line(t0_s, p0, u, vc, [(dt, 0.0)], target)``, the simulator's usual goto: one phase
    at cruise ``vc`` along unit ``(ux, uy, uz)``, then still at ``target``; the same floats, built
    without the loop and its unused integrated end point."""
    if dt <= 0:  # the phase is skipped, as _along_line skips it
        return Motion((_tuple_new(Segment, (t0_s, target, _STILL, _STILL, INF)),))
    t1_s = t0_s + dt
    v = _tuple_new(Vec3, (ux * vc, uy * vc, uz * vc))
    a = _tuple_new(Vec3, (ux * 0.0, uy * 0.0, uz * 0.0))  # signed zeros, as Vec3.scale(0.0) gives
    still = _tuple_new(Segment, (t1_s, target, _STILL, _STILL, INF))  # the exact target
    return Motion((_tuple_new(Segment, (t0_s, p0, v, a, t1_s)), still))


def plan_goto(
    t0_s: float,
    p0: Vec3,
    v0: Vec3,
    target: Vec3,
    speed_m_s: float,
    max_accel_m_s2: float | None = None,
    stop_at_target: bool = True,
) -> Motion:
    """Straight line from ``p0`` to ``target`` at cruise ``speed_m_s``, then still at the target.

    Without an acceleration limit the speed jumps to cruise and back to zero.
    With one, a 1-D trapezoidal (triangular when the line is short) speed profile
    along the line. Simplification: only the along-line part of ``v0`` (clamped to
    >= 0) is kept; the cross-track part vanishes instantly. When the vehicle is too
    fast to stop within the line, it brakes past the target and comes back. With
    ``stop_at_target=False`` it arrives at cruise speed (or as close as the line
    allows) and then holds still at the target.
    """
    # _vec of each, inline (a planner runs per command)
    p0 = p0 if type(p0) is Vec3 else Vec3(*p0)
    v0 = v0 if type(v0) is Vec3 else Vec3(*v0)
    target = target if type(target) is Vec3 else Vec3(*target)
    px, py, pz = p0
    tx, ty, tz = target
    d = math.hypot(px - tx, py - ty, pz - tz)  # p0.dist(target)
    if d == 0.0:
        return _still(t0_s, target)
    # _positive, without the call for the usual positive finite float
    vc = speed_m_s if type(speed_m_s) is float and 0.0 < speed_m_s < INF else _positive(speed_m_s, "speed_m_s")
    k = 1.0 / d  # u = (target - p0).scale(1 / d), in plain floats
    ux, uy, uz = (tx - px) * k, (ty - py) * k, (tz - pz) * k
    if max_accel_m_s2 is None:
        return _cruise(t0_s, p0, ux, uy, uz, vc, d / vc, target)
    u = _tuple_new(Vec3, (ux, uy, uz))
    acc = _positive(max_accel_m_s2, "max_accel_m_s2")
    s0 = max(0.0, sum(a * b for a, b in zip(v0, u)))
    ve = 0.0 if stop_at_target else vc
    a1 = acc if vc >= s0 else -acc  # first ramp speeds up or slows down to cruise
    d1 = abs(vc * vc - s0 * s0) / (2 * acc)
    d3 = (vc * vc - ve * ve) / (2 * acc)
    if d1 + d3 <= d:  # trapezoid: ramp to cruise, cruise, brake
        phases = [(abs(vc - s0) / acc, a1), ((d - d1 - d3) / vc, 0.0), ((vc - ve) / acc, -acc)]
    elif not stop_at_target:  # line too short to reach cruise: the ramp is cut at the target
        s_end = math.sqrt(max(0.0, s0 * s0 + 2 * a1 * d))
        phases = [(abs(s_end - s0) / acc, a1)]
    elif s0 * s0 <= 2 * acc * d:  # triangular: the peak speed stays below cruise
        vp = math.sqrt(acc * d + s0 * s0 / 2)
        phases = [((vp - s0) / acc, acc), (vp / acc, -acc)]
    else:  # cannot stop in time: brake to rest past the target, then come back from rest
        t_stop = s0 / acc
        brake = Segment(t0_s, p0, u.scale(s0), u.scale(-acc), t0_s + t_stop)
        back = plan_goto(t0_s + t_stop, p0 + u.scale(s0 * s0 / (2 * acc)), _STILL, target, vc, acc)
        return Motion((brake,) + back.segments)
    return _along_line(t0_s, p0, u, s0, phases, target)


def plan_velocity(t0_s: float, p0: Vec3, v0: Vec3, velocity: Vec3, max_accel_m_s2: float | None = None) -> Motion:
    """Ramp ``v0`` to ``velocity`` as a vector at ``max_accel_m_s2`` (instantly if None), then keep it."""
    p0 = p0 if type(p0) is Vec3 else Vec3(*p0)
    v0 = v0 if type(v0) is Vec3 else Vec3(*v0)
    velocity = velocity if type(velocity) is Vec3 else Vec3(*velocity)
    if max_accel_m_s2 is None:  # the speed jumps: the plan does not depend on v0
        return Motion((_tuple_new(Segment, (t0_s, p0, velocity, _STILL, INF)),))
    dv = velocity - v0
    dv_m_s = dv.norm()
    if dv_m_s == 0.0:
        return Motion((Segment(t0_s, p0, velocity, _STILL),))
    acc = _positive(max_accel_m_s2, "max_accel_m_s2")
    t1_s = t0_s + dv_m_s / acc
    ramp = Segment(t0_s, p0, v0, dv.scale(acc / dv_m_s), t1_s)
    return Motion((ramp, Segment(t1_s, ramp.position_at(t1_s), velocity, _STILL)))


def plan_steady(t0_s: float, p0: Vec3, velocity: Vec3) -> Motion:
    """``plan_velocity(t0_s, p0, v0, velocity)`` without an acceleration limit, for a ``Vec3`` ``p0`` and
    ``velocity``: one open segment from ``p0`` at ``velocity``, with its state at ``t0_s`` evaluated
    already (a driver reports it at once), in ``Motion._evaluate``'s arithmetic for that instant."""
    motion = _object_new(Motion)  # Motion((segment,)) without __init__'s frame (one segment: not empty)
    motion._segments = (_tuple_new(Segment, (t0_s, p0, velocity, _STILL, INF)),)
    if not -INF < t0_s < INF:  # dt is not 0.0 below: the general evaluation
        motion._evaluate(t0_s, True)
        return motion
    # _evaluate at t0_s: the segment found is this one, dt = t0_s - t0_s = 0.0, h = 0.5 * 0.0 * 0.0 = 0.0
    # and the acceleration is _STILL's 0.0, so each coordinate is p + v * 0.0 + 0.0 * 0.0 and each
    # velocity component v + 0.0 * 0.0 (a -0.0 becomes 0.0, as there), unless it is _STILL itself
    (px, py, pz), (vx, vy, vz) = p0, velocity
    dt = h = a = 0.0
    motion._at_s = t0_s
    motion._at_p = _tuple_new(Vec3, (px + vx * dt + a * h, py + vy * dt + a * h, pz + vz * dt + a * h))
    motion._at_v = _STILL if velocity is _STILL else _tuple_new(Vec3, (vx + a * dt, vy + a * dt, vz + a * dt))
    return motion


def plan_hold(t0_s: float, p0: Vec3, v0: Vec3, max_accel_m_s2: float | None = None) -> Motion:
    """Brake to a stop at ``max_accel_m_s2`` (instantly if None), then stay still."""
    return plan_velocity(t0_s, p0, v0, _STILL, max_accel_m_s2)


def plan_vertical(t0_s: float, p0: Vec3, target_z: float, rate_m_s: float) -> Motion:
    """Climb or descend straight to ``target_z`` at constant ``rate_m_s``, then stay still."""
    p0 = Vec3(*p0)
    end = Vec3(p0.x, p0.y, float(target_z))
    dz = end.z - p0.z
    if dz == 0.0:
        return _still(t0_s, end)
    rate = _positive(rate_m_s, "rate_m_s")
    t1_s = t0_s + abs(dz) / rate
    climb = Segment(t0_s, p0, Vec3(0.0, 0.0, math.copysign(rate, dz)), _STILL, t1_s)
    return Motion((climb, Segment(t1_s, end, _STILL, _STILL)))



def _contact(segments: tuple[Segment, ...], ground_z: float) -> tuple[int, float] | None:
    """(index of the segment, instant) where the motion first rests on or sinks to ``ground_z``."""
    for i, seg in enumerate(segments):
        vz, az = seg.v0.z, seg.a.z
        h = seg.p0.z - ground_z  # height above the ground at the segment's start
        if vz >= 0.0 and az >= 0.0:  # level or climbing (the usual case: level flight)
            if h <= 0.0 and vz == 0.0 and az == 0.0:
                return i, seg.t0_s  # level on (or under) the ground
            continue
        if h <= 0.0:
            if vz > 0.0:
                continue  # still climbing away, though slowing
            return i, seg.t0_s
        # h + vz dt + az dt^2 / 2 = 0: the smallest dt >= 0, in a form without a division by az
        disc = vz * vz - 2.0 * az * h
        if disc < 0.0:
            continue  # a descent that slows to a stop above the ground
        t_s = seg.t0_s + 2.0 * h / (math.sqrt(disc) - vz)
        if t_s <= seg.t1_s:
            return i, t_s
    return None


def ground_contact_s(motion: Motion, ground_z: float) -> float | None:
    """The first instant the motion is on (or under) ``ground_z`` without climbing, or None.

    A plan that reaches the ground only at its end (a landing, a goto to ground level)
    meets it there: its final still segment starts on the ground.
    """
    found = _contact(motion.segments, ground_z)
    return None if found is None else found[1]


def until_ground(motion: Motion, ground_z: float) -> tuple[Motion, float | None]:
    """``motion`` stopped where it meets the ground: from then on still, exactly at ``ground_z``.

    Returns the motion (the same object when it never meets the ground, or already rests
    exactly on it) and the contact time (None: no contact).
    """
    segments = motion.segments
    found = _contact(segments, ground_z)
    if found is None:
        return motion, None
    i, t_s = found
    seg = segments[i]
    if t_s == seg.t0_s and seg.v0 == _STILL and seg.a == _STILL and seg.p0.z == ground_z \
            and i == len(segments) - 1:
        return motion, t_s  # already ends resting on the ground
    head = segments[:i]
    if t_s > seg.t0_s:
        head += (Segment(seg.t0_s, seg.p0, seg.v0, seg.a, t_s),)
        p = seg.position_at(t_s)
    else:
        p = seg.p0
    return Motion(head + (Segment(t_s, Vec3(p.x, p.y, ground_z), _STILL, _STILL),)), t_s
