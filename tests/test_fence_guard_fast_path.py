"""``FenceGuard.watch`` arms its timer for exactly the deadline of the general path: the guard as it
was written before its fast path (``last_safe_hold_s`` through the general ``exit_time_s``: ``contains``
then ``_exit_time_inside_s``), compared bit for bit on the timer's deadline over seeded random
fences (convex, axis-aligned squares, concave), positions (inside, on edges and vertices, outside,
above and below the band), velocities (random, axis-aligned, towards vertices) and sample ages."""

from __future__ import annotations

import math
import random

import hail
from hail import Geofence, Vec3, clock
from hail.bounds import Bounds
from hail.fence_guard import LEAD_S, FenceGuard, accel_m_s2, last_safe_hold_s
from hail.types import Telemetry
from hail.vloop import running_loop


class _Driver:
    def __init__(self, accel_m_s2):
        self.accel = accel_m_s2

    def stopping_time_s(self, speed_m_s):
        return speed_m_s / self.accel if self.accel else 0.0


class _Vehicle:
    """What the guard reads of a ``hail.vehicle.Vehicle``."""

    def __init__(self, fence, tel, accel):
        self.bounds = Bounds(geofence=fence)
        self.driver = _Driver(accel)
        self._tel = tel

    def _telemetry_now(self):
        return self._tel

    def safety_hold(self, event, detail):
        raise AssertionError("the guard's timer is never run here")


def _general_exit_time_s(fence, p, v):
    """``Geofence.exit_time_s`` the general way (the convex single pass must agree with it)."""
    if not fence.contains(p):
        return 0.0
    return fence._exit_time_inside_s(p, v)


def reference_deadline(vehicle, velocity):
    """The deadline the guard armed before its fast path (None: no timer)."""
    fence = vehicle.bounds.geofence
    if velocity.norm() == 0:
        return None
    tel = vehicle._telemetry_now()
    position, vel, age_s = tel.position, tel.velocity, clock.now() - tel.time_s
    here = position + vel.scale(age_s) if age_s > 0 else position
    accel = accel_m_s2(vehicle.driver, max(vel.norm(), velocity.norm()))
    if accel is None:
        if velocity.norm() == 0:
            safe_s = math.inf if fence.contains(here) else 0.0
        else:
            safe_s = 0.0 + _general_exit_time_s(fence, here, velocity)
    else:
        safe_s = last_safe_hold_s(fence, here, vel, velocity, accel)
    if not math.isfinite(safe_s):
        return None
    loop = running_loop()
    return loop.time() + max(0.0, safe_s - LEAD_S)


def _convex(rng):
    n = rng.randrange(3, 9)
    cx, cy, rx, ry = rng.uniform(-500, 500), rng.uniform(-500, 500), rng.uniform(1, 400), rng.uniform(1, 400)
    angles = sorted(rng.uniform(0, 2 * math.pi) for _ in range(n))
    pts = [(cx + rx * math.cos(a), cy + ry * math.sin(a)) for a in angles]
    if rng.random() < 0.5:
        pts.reverse()  # clockwise
    return pts


def _square(rng):
    h = rng.choice([1.0, 10.0, 400.0, rng.uniform(0.5, 1000)])
    cx, cy = rng.choice([(0.0, 0.0), (rng.uniform(-100, 100), rng.uniform(-100, 100))])
    return [(cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h)]


_CONCAVE = [(0.0, 0.0), (40.0, 0.0), (40.0, 40.0), (20.0, 15.0), (0.0, 40.0)]


def _fences(rng, n):
    for _ in range(n):
        kind = rng.random()
        poly = _square(rng) if kind < 0.35 else _CONCAVE if kind < 0.45 else _convex(rng)
        try:
            lo = rng.choice([-math.inf, -1.0, 0.0])
            yield Geofence(tuple(poly), lo, rng.choice([math.inf, 60.0, 30.0]))
        except ValueError:  # a degenerate polygon (points too close): not a fence
            continue


def _position(rng, fence):
    poly = fence.polygon
    xs, ys = [p[0] for p in poly], [p[1] for p in poly]
    z = rng.choice([10.0, 0.0, -1.0, 30.0, 60.0, 70.0, rng.uniform(-2.0, 62.0)])
    r = rng.random()
    if r < 0.3:  # on a vertex or an edge
        i = rng.randrange(len(poly))
        (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % len(poly)]
        f = rng.choice([0.0, 0.5, rng.random()])
        return Vec3(x1 + f * (x2 - x1), y1 + f * (y2 - y1), z), i
    if r < 0.4:  # the centroid
        return Vec3(sum(xs) / len(xs), sum(ys) / len(ys), z), None
    span = max(max(xs) - min(xs), max(ys) - min(ys)) * 0.05 + 1.0
    return Vec3(rng.uniform(min(xs) - span, max(xs) + span), rng.uniform(min(ys) - span, max(ys) + span), z), None


def _velocity(rng, fence, p, edge):
    r = rng.random()
    vz = rng.choice([0.0, 0.0, -0.0, rng.uniform(-2, 2)])
    if r < 0.25:
        return Vec3(rng.choice([1.0, -1.0, 0.0, 5.0]), rng.choice([1.0, -1.0, 0.0, -0.0]), vz)
    if r < 0.45:  # towards a vertex
        x, y = rng.choice(fence.polygon)
        return Vec3((x - p.x) * 0.1, (y - p.y) * 0.1, vz)
    if r < 0.55 and edge is not None:  # along the edge it sits on
        (x1, y1), (x2, y2) = fence.polygon[edge], fence.polygon[(edge + 1) % len(fence.polygon)]
        return Vec3((x2 - x1) * 0.01, (y2 - y1) * 0.01, vz)
    if r < 0.6:
        return Vec3(0.0, 0.0, vz)
    a = rng.uniform(0, 2 * math.pi)
    s = rng.choice([1.0, 5.0, rng.uniform(0.01, 10)])
    return Vec3(s * math.cos(a), s * math.sin(a), vz)


async def _compare(seed, n_fences, per_fence):
    rng = random.Random(seed)
    loop = running_loop()
    await clock.sleep(rng.uniform(1.0, 100.0))  # a clock that is not zero
    compared = armed = fast = 0
    for fence in _fences(rng, n_fences):
        for _ in range(per_fence):
            p, edge = _position(rng, fence)
            vel_now = _velocity(rng, fence, p, edge) if rng.random() < 0.7 else Vec3()
            age_s = rng.choice([0.0, 0.0, 0.05, rng.uniform(0, 0.5)])
            tel = Telemetry(clock.now() - age_s, p, vel_now, in_air=True)
            accel = rng.choice([None, None, None, 0.5, 3.0])
            vehicle = _Vehicle(fence, tel, accel)
            command = _velocity(rng, fence, p, edge) if rng.random() < 0.95 else Vec3()
            guard = FenceGuard(vehicle)
            guard.watch(command)
            got = guard.due_s
            assert got == (None if guard._timer is None else guard._timer.when())  # a fresh guard's own timer
            guard.cancel()
            want = reference_deadline(vehicle, command)
            assert got == want, (fence, p, vel_now, age_s, accel, command, got, want)
            compared += 1
            armed += got is not None
            fast += accel is None and fence.convex
    assert loop is running_loop()
    return compared, armed, fast


def test_the_guard_arms_the_deadline_of_its_general_path_bit_for_bit():
    compared, armed, fast = hail.run_virtual(_compare(20261223, 300, 20))
    assert compared > 5000
    assert armed > compared // 2  # most commands arm a timer, and some do not
    assert armed < compared
    assert fast > compared // 3  # the fast path (instant change, convex fence) is exercised


def test_a_hold_deadline_that_is_zero_arms_a_timer_for_now():
    async def main():
        fence = Geofence(((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)), 0.0, 5.0)
        tel = Telemetry(clock.now(), Vec3(10.0, 5.0, 1.0), Vec3(), in_air=True)  # on the east edge
        guard = FenceGuard(_Vehicle(fence, tel, None))
        guard.watch(Vec3(1.0, 0.0, 0.0))  # heading out: hold now
        when = guard.due_s
        guard.cancel()
        guard.watch(Vec3(-1.0, 0.0, 0.0))  # heading in: 10 s to the west edge, less the lead
        later = guard.due_s
        guard.cancel()
        return when, later, running_loop().time()

    when, later, now = hail.run_virtual(main())
    assert when == now
    assert later == now + (10.0 - LEAD_S)


def _bits(x):
    return x.hex() if isinstance(x, float) else x


def test_a_convex_fences_generated_exit_time_is_its_loop_and_its_general_path_bit_for_bit():
    rng = random.Random(1223)
    odd = [math.inf, -math.inf, math.nan, -0.0, 0.0, 1e300, -1e300, 5e-324]
    compared = generated = 0
    for fence in _fences(rng, 300):
        fn = fence._exit_time_fn
        assert (fn is None) == (not fence.convex)
        for _ in range(20):
            p, edge = _position(rng, fence)
            v = _velocity(rng, fence, p, edge)
            if rng.random() < 0.1:  # non-finite and extreme components
                p = Vec3(*(rng.choice(odd) if rng.random() < 0.3 else c for c in p))
                v = Vec3(*(rng.choice(odd) if rng.random() < 0.3 else c for c in v))
            want = _bits(_general_exit_time_s(fence, p, v)) if all(map(math.isfinite, p)) else None
            if fn is not None:
                got = _bits(fn(p, v))
                assert got == _bits(fence._convex_exit_time_s(fence._exit_edges, p, v)), (fence, p, v)
                assert want is None or got == want, (fence, p, v)
                assert _bits(fence.exit_time_s(p, v)) == got
                generated += 1
            compared += 1
    assert generated > compared // 2


def test_a_convex_fences_generated_containment_is_its_loop():
    rng = random.Random(1224)
    odd = [math.inf, -math.inf, math.nan, -0.0, 0.0, 1e300, -1e300, 5e-324]
    compared = generated = 0
    for fence in _fences(rng, 300):
        assert (fence._contains_fn is None) == (not fence.convex)
        for _ in range(20):
            p, _edge = _position(rng, fence)
            if rng.random() < 0.1:
                p = Vec3(*(rng.choice(odd) if rng.random() < 0.3 else c for c in p))
            want = fence._contains(p)
            assert fence.contains(p) is want, (fence, p)
            compared += 1
        generated += fence.convex
        assert ("contains" in fence.__dict__) == fence.convex  # the generated function, installed
    assert generated > 100 and compared > 5000


def test_a_fence_that_has_been_used_pickles_and_a_subclass_keeps_its_own_containment():
    import pickle

    fence = Geofence(((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)), 0.0, 5.0)
    assert fence.contains((5.0, 5.0, 1.0)) and fence.exit_time_s((5.0, 5.0, 1.0), (1.0, 0.0, 0.0)) == 5.0
    copy = pickle.loads(pickle.dumps(fence))
    assert copy == fence and copy.contains((5.0, 5.0, 1.0)) and not copy.contains((11.0, 5.0, 1.0))

    class WestHalf(Geofence):
        def contains(self, p):
            return super().contains(p) and p[0] < 5.0

    west = WestHalf(fence.polygon, 0.0, 5.0)
    assert [west.contains((6.0, 5.0, 1.0)) for _ in range(3)] == [False] * 3
    assert west.contains((4.0, 5.0, 1.0)) and not west.contains_path((4.0, 5.0, 1.0), (6.0, 5.0, 1.0))
