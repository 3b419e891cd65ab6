"""The aggregation algorithm's fields (eqs. 5 to 8): gradients against finite differences, the cut-off
tails, and the velocity limited to the speed bounds."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings, strategies as st

from hail_algorithms.aggregation import field

KAPPA, EPS = 0.001, 0.0001
coord = st.floats(-5, 5, allow_nan=False)
point = st.tuples(coord, coord, coord)


def numeric_gradient(fn, p, h=1e-5):
    out = []
    for i in range(3):
        up, down = list(p), list(p)
        up[i] += h
        down[i] -= h
        out.append((fn(tuple(up)) - fn(tuple(down))) / (2 * h))
    return out


@settings(max_examples=200, deadline=None)
@given(point, point, st.sampled_from([0.001, 0.05, 1.0]))
def test_the_hill_gradient_matches_finite_differences(p, c, kappa):
    f, g = field.hill_gradient(p, c, kappa)
    assert f == pytest.approx(field.hill(p, c, kappa))
    num = numeric_gradient(lambda q: field.hill(q, c, kappa), p)
    for a, b in zip(g, num):
        assert a == pytest.approx(b, rel=1e-5, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(point, point)
def test_attraction_climbs_the_goal_hill_and_repulsion_descends_the_neighbours(p, c):
    """Attraction is +grad f (towards the goal); repulsion is -(1 - 2 eps) grad f, only near the neighbour."""
    num = numeric_gradient(lambda q: field.hill(q, c, KAPPA), p)
    a = field.attraction(p, c, KAPPA, EPS)
    for x, y in zip(a, num):
        assert x == pytest.approx(y, rel=1e-5, abs=1e-9)
    r = field.repulsion(p, c, KAPPA, EPS)
    if math.dist(p, c) < field.near_cutoff_m(KAPPA, EPS) * 0.999:
        for x, y in zip(r, num):
            assert x == pytest.approx(-(1 - 2 * EPS) * y, rel=1e-5, abs=1e-9)
        assert sum(x * (pi - ci) for x, pi, ci in zip(r, p, c)) >= 0  # away from the neighbour
    elif math.dist(p, c) > field.near_cutoff_m(KAPPA, EPS) * 1.001:
        assert r == (0.0, 0.0, 0.0)


@settings(max_examples=100, deadline=None)
@given(point, point, st.lists(point, max_size=3), st.floats(1, 1000), st.floats(0, 1000))
def test_the_field_velocity_is_the_scaled_sum_of_gradients(p, goal, others, ka, kr):
    """Eq. (8) summed numerically: the derivative of ka f_goal - kr (1 - 2 eps) sum f_neighbour (near ones)."""
    near = [q for q in others if math.dist(p, q) < field.near_cutoff_m(KAPPA, EPS) * 0.999]
    if len(near) != sum(math.dist(p, q) < field.near_cutoff_m(KAPPA, EPS) * 1.001 for q in others):
        return  # on the cut-off itself the field jumps: no derivative there
    v = field.field_velocity(p, goal, others, KAPPA, EPS, ka, kr)

    def potential(q):
        return ka * field.hill(q, goal, KAPPA) - kr * (1 - 2 * EPS) * sum(field.hill(q, n, KAPPA) for n in near)

    for x, y in zip(v, numeric_gradient(potential, p)):
        assert x == pytest.approx(y, rel=1e-4, abs=1e-7)


def test_the_cut_offs_follow_from_kappa_and_epsilon():
    near, far = field.near_cutoff_m(KAPPA, EPS), field.far_cutoff_m(KAPPA, EPS)
    assert near == pytest.approx(0.3162, abs=1e-4)  # sqrt(-ln(1 - eps) / kappa)
    assert far == pytest.approx(95.97, abs=0.01)  # sqrt(ln(1 / eps) / kappa)
    assert field.hill((near, 0, 0), (0, 0, 0), KAPPA) == pytest.approx(1 - EPS)
    assert field.hill((far, 0, 0), (0, 0, 0), KAPPA) == pytest.approx(EPS)
    assert field.attraction((far * 1.01, 0, 0), (0, 0, 0), KAPPA, EPS) == (0.0, 0.0, 0.0)
    assert field.attraction((far * 0.99, 0, 0), (0, 0, 0), KAPPA, EPS)[0] < 0
    assert field.repulsion((near * 1.01, 0, 0), (0, 0, 0), KAPPA, EPS) == (0.0, 0.0, 0.0)
    assert field.repulsion((near * 0.99, 0, 0), (0, 0, 0), KAPPA, EPS)[0] > 0


def test_two_vehicles_closing_on_one_point_are_held_apart_at_the_repulsion_reach():
    """With repulsion_gain above half the attraction gain, the pair's separation grows inside the reach."""
    near = field.near_cutoff_m(KAPPA, EPS)
    goal = (0.0, 0.0, 1.5)
    for s in (0.05, 0.2, near * 0.99):
        a, b = (-s / 2, 0.0, 1.5), (s / 2, 0.0, 1.5)
        va = field.field_velocity(a, goal, [b], KAPPA, EPS, 480.0, 480.0)
        vb = field.field_velocity(b, goal, [a], KAPPA, EPS, 480.0, 480.0)
        assert vb[0] - va[0] > 0  # moving apart
        s_out = near * 1.01
        a, b = (-s_out / 2, 0.0, 1.5), (s_out / 2, 0.0, 1.5)
        va = field.field_velocity(a, goal, [b], KAPPA, EPS, 480.0, 480.0)
        vb = field.field_velocity(b, goal, [a], KAPPA, EPS, 480.0, 480.0)
        assert vb[0] - va[0] < 0  # closing in


@settings(max_examples=300, deadline=None)
@given(st.tuples(st.floats(-100, 100), st.floats(-100, 100), st.floats(-100, 100)),
       st.floats(0.01, 10), st.floats(0.01, 10))
def test_the_limit_keeps_direction_and_bounds(v, vmax, vzmax):
    out = field.limit(v, vmax, vzmax)
    assert math.hypot(*out) <= vmax
    assert abs(out[2]) <= vzmax
    speed = math.hypot(*v)
    if speed > 0:
        k = math.hypot(*out) / speed
        assert k <= 1 + 1e-12
        for a, b in zip(out, v):
            assert a == pytest.approx(k * b, abs=1e-12)
    if speed <= vmax and abs(v[2]) <= vzmax:
        assert out == v
