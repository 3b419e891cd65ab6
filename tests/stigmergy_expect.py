"""What the route and the requested speeds imply about a ferry's contacts, for the stigmergy tests.

A ferry meets its next user one leg after its last contact, flying the leg at the speed it set there
(eq. 1 of what it read). So the time of every contact, and hence how many there are in a run, follows from
the route, the recorded speeds and the duration, to the one. ``slack_s(speed)`` is how early or late a
contact may be seen against the exact leg time: 0 on the simulator; on the mock, the arrival tolerance
ahead and one telemetry sample behind."""

from __future__ import annotations

import math


def assert_legs_follow_the_speeds(ferry, slack_s, first: int = 0) -> None:
    """From contact ``first`` on: each contact one leg after the previous one, at the speed set there,
    and none missing at the run's end (the next would have come after it)."""
    speeds = ferry.speeds  # speeds[0]: set when the ferry started; speeds[k + 1]: set at contact k
    assert len(speeds) == len(ferry.contacts) + 1
    route = ferry.route
    for k in range(first + 1, len(ferry.contacts)):
        (t_prev, u_prev, _), (t, u, _) = ferry.contacts[k - 1], ferry.contacts[k]
        assert u == (u_prev + 1) % len(route), (ferry.agent.id, k)
        v = speeds[k][1]
        leg_m = math.dist(route[u_prev][1], route[u][1])
        assert abs((t - t_prev) - leg_m / v) <= slack_s(v), (ferry.agent.id, k)


def assert_none_missing_at_the_end(ferry, end_s: float, slack_s) -> None:
    t_last, u_last, _ = ferry.contacts[-1]
    route = ferry.route
    v = ferry.speeds[-1][1]
    next_leg_m = math.dist(route[u_last][1], route[(u_last + 1) % len(route)][1])
    assert t_last <= end_s < t_last + next_leg_m / v + slack_s(v), (ferry.agent.id, "the end")


def assert_contacts_follow_the_route(algo, starts_xy: dict, end_s: float, slack_s) -> None:
    """Every ferry's contacts, from its start position to the run's end."""
    for f in algo.ferries:
        assert f.contacts, f.agent.id
        t0, v0 = f.speeds[0]
        lead_m = math.dist(starts_xy[f.agent.id], f.route[f.contacts[0][1]][1])
        assert abs(f.contacts[0][0] - (t0 + lead_m / v0)) <= slack_s(v0), (f.agent.id, "first contact")
        assert_legs_follow_the_speeds(f, slack_s)
        assert_none_missing_at_the_end(f, end_s, slack_s)
