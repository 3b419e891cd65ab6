"""The MAVSDK driver's path follower: the velocity it asks for is never faster than the commanded speed,
whatever the estimate does, and it brings a lagging, noisy vehicle to its target along the line."""

from __future__ import annotations

import math
import random

import pytest

from hail.types import Vec3
from hail_drivers.mavsdk.path_follower import CAPTURE_M, PathFollower

DT_S = 0.05  # the setpoint stream's 20 Hz


def fly(follower: PathFollower, start: Vec3, lag_s: float, noise_m: float, seed: int = 0, limit_s: float = 120.0):
    """A vehicle whose velocity follows the setpoint with a first-order lag, seen through a noisy estimate.
    Returns the setpoint speeds, the true positions and whether (and when) the target was captured."""
    rng = random.Random(seed)
    p, v, t = start, Vec3(), 0.0
    asked, path = [], []
    while t < limit_s:
        seen = p + Vec3(rng.gauss(0, noise_m), rng.gauss(0, noise_m), rng.gauss(0, noise_m))
        cmd = follower.velocity(t, seen)
        if cmd is None:
            return asked, path, t
        asked.append(cmd.norm())
        v = v + (cmd - v).scale(min(1.0, DT_S / lag_s))
        p = p + v.scale(DT_S)
        path.append(p)
        t += DT_S
    return asked, path, None


@pytest.mark.parametrize("seed", range(5))
def test_the_setpoint_is_never_faster_than_the_commanded_speed_and_the_target_is_reached(seed):
    start, target, speed = Vec3(0, 0, 3), Vec3(40, 10, 3), 2.0
    asked, path, captured_s = fly(PathFollower(start, Vec3(), target, speed, 2.0), start, 0.4, 0.05, seed)
    assert captured_s is not None
    assert max(asked) <= speed + 1e-9
    assert path[-1].dist(target) <= CAPTURE_M + 0.1
    distance_m = target.dist(start)
    # ramp up and brake at about 2 m/s^2: within a few seconds of distance over speed
    assert distance_m / speed < captured_s < distance_m / speed + 4.0
    # the vehicle cruises at the commanded speed, and the track stays close to the line
    assert sorted(asked)[len(asked) // 2] == pytest.approx(speed, rel=0.02)
    u = (target - start).scale(1 / distance_m)
    for p in path:
        off = p - start
        along = off.x * u.x + off.y * u.y + off.z * u.z
        assert (off - u.scale(along)).norm() < 0.5


def test_a_vehicle_pushed_off_the_line_comes_back_without_flying_faster():
    start, target, speed = Vec3(0, 0, 3), Vec3(30, 0, 3), 1.0
    follower = PathFollower(start, Vec3(), target, speed, 2.0)
    far_off = Vec3(10, 8, 3)
    follower.velocity(0.0, far_off)
    v = follower.velocity(2.0, far_off)  # past the ramp
    assert v.norm() <= speed + 1e-9
    assert v.y < 0  # back towards the line
    assert v.x > 0  # while still making way along it (the correction is capped)
    assert abs(v.y) == pytest.approx(0.5 * speed)


def test_past_the_target_it_comes_back():
    start, target = Vec3(0, 0, 3), Vec3(10, 0, 3)
    follower = PathFollower(start, Vec3(), target, 2.0, 2.0)
    follower.velocity(0.0, Vec3(5, 0, 3))
    v = follower.velocity(1.0, Vec3(11.5, 0, 3))
    assert v.x < 0


def test_the_ramp_starts_from_the_speed_the_vehicle_has():
    start, target = Vec3(0, 0, 3), Vec3(50, 0, 3)
    from_rest = PathFollower(start, Vec3(), target, 3.0, 2.0)
    moving = PathFollower(start, Vec3(2.0, 0, 0), target, 3.0, 2.0)
    assert from_rest.velocity(0.0, start).norm() == pytest.approx(0.0)
    assert moving.velocity(0.0, start).norm() == pytest.approx(2.0)
    assert from_rest.velocity(0.5, start).norm() == pytest.approx(1.0)


def test_close_to_the_target_a_position_setpoint_takes_over():
    start, target = Vec3(0, 0, 3), Vec3(10, 0, 3)
    follower = PathFollower(start, Vec3(), target, 2.0, 2.0)
    assert follower.velocity(0.0, Vec3(9.9, 0.1, 3.1)) is None
    assert follower.velocity(0.1, Vec3(5, 0, 3)) is None  # captured stays captured
    assert PathFollower(start, Vec3(), start, 2.0, None).velocity(0.0, start) is None


def test_without_a_ramp_it_flies_the_speed_at_once():
    start, target = Vec3(0, 0, 3), Vec3(10, 0, 3)
    v = PathFollower(start, Vec3(), target, 2.0, None).velocity(0.0, start)
    assert v.norm() == pytest.approx(2.0) and math.isclose(v.y, 0.0, abs_tol=1e-12)
