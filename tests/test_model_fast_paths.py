"""The model's fast paths give the very floats of the general paths they stand for.

Each fast path (a Motion's inline evaluation and its per-instant cache, the planners' usual
cases without an acceleration limit, the flight's skipped ground search) is compared bit for
bit (``float.hex``, so signed zeros count) with the general code it replaces, on random and on
edge-case inputs.
"""

from __future__ import annotations

import math
import random

import pytest

from hail.model import Flight
from hail.model.kinematics import _STILL as PLANNED_STILL
from hail.model.kinematics import (INF, Motion, Segment, _along_line, plan_goto, plan_steady, plan_velocity,
                                  until_ground)
from hail.types import Vec3

STILL = Vec3()


def bits(x):
    """Every float inside ``x`` (nested tuples, Segments, Motions) as its exact hex form."""
    if isinstance(x, float):
        return x.hex()
    if isinstance(x, Motion):
        return ("Motion", bits(x.segments))
    if isinstance(x, tuple):
        return tuple(bits(v) for v in x)
    return x


def random_vec(rng: random.Random, scale: float = 50.0) -> Vec3:
    def coordinate():
        return rng.choice([0.0, -0.0, rng.uniform(-scale, scale), float(rng.randint(-3, 3))])
    return Vec3(coordinate(), coordinate(), coordinate())


def random_motion(rng: random.Random) -> Motion:
    t_s = rng.choice([0.0, rng.uniform(0.0, 100.0)])
    segments = []
    for _ in range(rng.randint(0, 3)):
        dt_s = rng.choice([rng.uniform(0.0, 5.0), 1.0, 0.25])
        segments.append(Segment(t_s, random_vec(rng), random_vec(rng, 5.0), random_vec(rng, 2.0), t_s + dt_s))
        t_s += dt_s
    # the planners' own still vector (the fast paths know it), an equal one, or a motion
    segments.append(Segment(t_s, random_vec(rng), rng.choice([PLANNED_STILL, STILL, random_vec(rng, 5.0)]),
                            rng.choice([PLANNED_STILL, STILL])))
    return Motion(tuple(segments))


def instants(rng: random.Random, motion: Motion) -> list[float]:
    knots = [s.t0_s for s in motion.segments] + [s.t1_s for s in motion.segments[:-1]]
    return knots + [k + d for k in knots for d in (-1e-9, 1e-9)] + [-0.0, 1e200, math.inf, math.nan] + \
        [rng.uniform(motion.start_time_s - 2.0, motion.end_time_s + 2.0) for _ in range(8)]


def reference_state(motion: Motion, t_s: float) -> tuple[Vec3, Vec3]:
    """The general path: the segment lookup, then the Segment's own arithmetic."""
    seg = motion._segment(t_s, left=False)
    if t_s >= seg.t1_s:
        return seg.position_at(t_s), STILL
    return seg.state_at(t_s)


def test_a_motion_evaluates_as_its_segments_do():
    rng = random.Random(7)
    for _ in range(300):
        motion = random_motion(rng)
        for t_s in instants(rng, motion):
            expected = bits(reference_state(motion, t_s))
            fresh = Motion(motion.segments)
            assert bits(fresh.position_at(t_s)) == expected[0]  # computed
            assert bits(fresh.position_at(t_s)) == expected[0]  # cached
            assert bits(fresh.state_at(t_s)) == expected  # cached position, velocity computed
            assert bits(fresh.state_at(t_s)) == expected  # both cached
            assert bits(motion.state_at(t_s)) == expected  # after other instants
            assert bits(Motion(motion.segments).state_at(t_s)) == expected
            assert bits(motion.position_at(t_s)) == expected[0]
            assert bits(motion.velocity_at(t_s)) == expected[1]


def test_a_motion_is_a_value():
    segments = (Segment(0.0, Vec3(1, 2, 3), Vec3(1, 0, 0), STILL, 2.0), Segment(2.0, Vec3(3, 2, 3), STILL, STILL))
    m = Motion(segments)
    m.state_at(1.0)  # the cached instant is no part of the value
    assert m == Motion(segments) and hash(m) == hash(Motion(segments))
    assert m != Motion(segments[1:])
    assert repr(m) == f"Motion(segments={segments!r})"
    with pytest.raises(AttributeError):
        m.segments = segments[1:]  # type: ignore[misc]
    with pytest.raises(ValueError):
        Motion(())
    assert Segment(1.0, STILL, STILL, STILL).t1_s == INF


def reference_cruise(t0_s, p0, target, speed_m_s):
    """plan_goto without an acceleration limit as it was: the unit vector, then ``_along_line``."""
    d = p0.dist(target)
    k = 1.0 / d
    u = Vec3((target.x - p0.x) * k, (target.y - p0.y) * k, (target.z - p0.z) * k)
    vc = float(speed_m_s)
    return _along_line(t0_s, p0, u, vc, [(d / vc, 0.0)], target)


def test_a_goto_without_an_acceleration_limit_is_the_one_phase_line():
    rng = random.Random(11)
    cases = [(0.0, Vec3(0.0, 0.0, 2.0), Vec3(-0.0, 6.0, 2.0), 1.5), (3.0, Vec3(1, 1, 1), Vec3(1, 1, 1 + 1e-300), 1e3),
             (5.0, Vec3(-0.0, -0.0, -0.0), Vec3(0.0, -4.0, 0.0), 2)]
    for _ in range(500):
        cases.append((rng.uniform(0.0, 1e4), random_vec(rng), random_vec(rng), rng.choice([0.5, 1.7, 4, 12.25])))
    for t0_s, p0, target, speed in cases:
        if p0.dist(target) == 0.0:
            continue
        plan = plan_goto(t0_s, p0, random_vec(rng, 3.0), target, speed)
        assert bits(plan) == bits(reference_cruise(t0_s, p0, target, speed))
        assert plan.segments[-1].p0 is target or type(target) is not Vec3
    # lists and tuples are taken as vectors, as before
    assert bits(plan_goto(0.0, [0.0, 0.0, 1.0], (0, 0, 0), (3.0, 4.0, 1.0), 5.0)) == \
        bits(reference_cruise(0.0, Vec3(0.0, 0.0, 1.0), Vec3(3.0, 4.0, 1.0), 5.0))
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError):
            plan_goto(0.0, STILL, STILL, Vec3(1, 0, 0), bad)


def test_a_velocity_without_an_acceleration_limit_ignores_the_current_velocity():
    rng = random.Random(5)
    for _ in range(200):
        p0, v0, v1 = random_vec(rng), random_vec(rng, 5.0), random_vec(rng, 5.0)
        t0_s = rng.uniform(0.0, 100.0)
        expected = Motion((Segment(t0_s, p0, v1, STILL),))
        assert bits(plan_velocity(t0_s, p0, v0, v1)) == bits(expected)
        assert bits(plan_velocity(t0_s, list(p0), tuple(v0), list(v1))) == bits(expected)


def test_a_steady_plan_is_the_instant_velocity_plan_with_its_start_evaluated():
    rng = random.Random(11)
    odd = [Vec3(math.inf, 0.0, -0.0), Vec3(math.nan, 1.0, 2.0), Vec3(-0.0, -0.0, -0.0), PLANNED_STILL, STILL]
    for k in range(400):
        p0 = random_vec(rng) if k % 7 else rng.choice(odd)
        v1 = random_vec(rng, 5.0) if k % 5 else rng.choice(odd)
        t0_s = rng.choice([0.0, -0.0, rng.uniform(0.0, 100.0), 1e200, math.inf, -math.inf, math.nan])
        got = plan_steady(t0_s, p0, v1)
        want = plan_velocity(t0_s, p0, STILL, v1)
        assert bits(got) == bits(want)
        assert got.segments[0].v0 is v1  # the velocity itself, as plan_velocity keeps it
        seeded_p, seeded_v = got._at_p, got._at_v
        assert got._at_s is t0_s
        p, v = want._evaluate(t0_s, True)  # the general evaluation at the start
        assert bits((seeded_p, seeded_v)) == bits((p, v))
        assert (seeded_v is PLANNED_STILL) == (v is PLANNED_STILL)
        assert bits(got.state_at(t0_s)) == bits((p, v))
        t_s = t0_s + rng.uniform(0.0, 3.0)  # and later on, evaluated anew
        assert bits(got.state_at(t_s)) == bits(want.state_at(t_s))


def flights(rng: random.Random):
    for _ in range(200):
        f = Flight(Vec3(rng.uniform(-20, 20), rng.uniform(-20, 20), rng.choice([0.5, 3.0, 10.0])), in_air=True,
                   armed=True)
        t_s = rng.uniform(0.0, 10.0)
        f.motion = rng.choice([f.motion, Motion((Segment(0.0, f.motion.segments[0].p0, random_vec(rng, 2.0), STILL),))])
        yield f, t_s


def test_a_flights_velocity_command_skips_the_ground_search_only_where_it_finds_nothing():
    rng = random.Random(3)
    for f, t_s in flights(rng):
        velocity = random_vec(rng, 3.0)
        expected_motion, expected_touchdown = until_ground(
            plan_velocity(t_s, f.motion.position_at(t_s), f.motion.velocity_at(t_s, left=True), velocity), f.ground_z)
        f.velocity(t_s, velocity)
        assert bits(f.motion) == bits(expected_motion)
        assert f.touchdown_s == expected_touchdown


def test_a_flights_goto_without_an_acceleration_limit_is_the_general_plan():
    rng = random.Random(9)
    for f, t_s in flights(rng):
        target = random_vec(rng, 20.0)
        p = f.motion.position_at(t_s)
        aim = target if target.z >= f.ground_z else Vec3(target.x, target.y, f.ground_z)
        if p.dist(aim) == 0.0:
            continue
        expected_motion, expected_touchdown = until_ground(
            plan_goto(t_s, p, f.motion.velocity_at(t_s, left=True), aim, 2.0), f.ground_z)
        f.goto(t_s, target, 2.0)
        assert bits(f.motion) == bits(expected_motion)
        assert f.touchdown_s == expected_touchdown


def test_a_flights_instant_hold_is_the_general_plan():
    rng = random.Random(13)
    for f, t_s in flights(rng):
        expected_motion, expected_touchdown = until_ground(
            plan_velocity(t_s, f.motion.position_at(t_s), f.motion.velocity_at(t_s, left=True), STILL), f.ground_z)
        f.hold(t_s)
        assert bits(f.motion) == bits(expected_motion)
        assert f.touchdown_s == expected_touchdown


# -- the drivers' sample constructor ---------------------------------------------------------------


def test_make_telemetry_builds_what_the_constructor_builds():
    import dataclasses

    from hail.driver_kit import TELEMETRY_FIELDS, make_telemetry
    from hail.types import Telemetry

    assert make_telemetry is not Telemetry  # the fast constructor, not the fallback
    values = (12.5, Vec3(1.0, -0.0, 3.0), Vec3(0.5, 0.0, 0.0), 0.0, True, True, False, True, 0.75, "GOTO",
              Vec3(4.0, 5.0, 6.0))
    built, constructed = make_telemetry(*values), Telemetry(*values)
    assert type(built) is Telemetry and built == constructed and hash(built) == hash(constructed)
    assert all(getattr(built, name) is getattr(constructed, name) for name in TELEMETRY_FIELDS)
    assert repr(built) == repr(constructed)
    with pytest.raises(dataclasses.FrozenInstanceError):
        built.mode = "HOLD"  # type: ignore[misc]
    assert dataclasses.replace(built, connected=True) == Telemetry(*values[:6], True, *values[7:])
