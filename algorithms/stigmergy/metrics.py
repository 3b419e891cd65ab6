"""Metrics of one run, from what the node programs recorded.

Windows: "final" values are taken over the last ``tail_fraction`` (10%) of the
run, as in the paper. Dissemination times are per packet; the experiment pools
them across runs (their spread is mostly packets waiting for pickup, which is
what the paper's standard deviation describes).
"""

from __future__ import annotations

import math

import numpy as np

from .analysis import edge_lengths
from .datastore import DeliveryLog


def route_position(polygon, next_user: int, xy) -> float:
    """Arc length along the route (from user 0, in travel direction) of a ferry heading to ``next_user``."""
    n = len(polygon)
    edges = edge_lengths(polygon)
    prev = (next_user - 1) % n
    start = sum(edges[:prev])
    return start + min(edges[prev], math.dist(polygon[prev], xy))


def separations(polygon, positions: list[float]) -> list[float]:
    """Gaps along the route between successive ferries (cyclic)."""
    if len(positions) < 2:
        return []
    perimeter = sum(edge_lengths(polygon))
    s = sorted(p % perimeter for p in positions)
    # The closing gap wraps around the route: the gaps always add up to the perimeter (ferries all at one
    # point are 0, ..., 0 and P apart, not all 0).
    return [s[i + 1] - s[i] for i in range(len(s) - 1)] + [s[0] + perimeter - s[-1]]


def service_intervals(visits: list[tuple[float, str]]) -> list[tuple[float, float]]:
    """(end time, interval) between successive ferry visits at one user."""
    times = [t for t, _ in visits]
    return [(b, b - a) for a, b in zip(times, times[1:])]


def dissemination_times(log: DeliveryLog, users: int, packet_period_s: float, window_start_s: float,
                        window_end_s: float) -> np.ndarray:
    """Per packet: time from generation until every other user holds it, for packets whose
    dissemination completed inside the window (by origin, then packet)."""
    segments = _completions(log.rows, users)
    if segments is None:  # a log not written in time order: search it
        return _dissemination_times_by_search(log, users, packet_period_s, window_start_s, window_end_s)
    kept = [seg for seg in segments if window_start_s <= seg[3] <= window_end_s]
    if not kept:
        return np.zeros(0)
    # Packets first_k..last_k completed at done_s: one row of the result each, done_s - k * period,
    # computed as the search does it (int64 packet numbers times the period, then the difference).
    lengths = np.array([last - first + 1 for _, first, last, _ in kept])
    starts = np.cumsum(lengths) - lengths  # where each segment begins in the result
    first_k = np.array([first for _, first, _, _ in kept])
    k = np.arange(int(lengths.sum())) + np.repeat(first_k - starts, lengths)
    done = np.repeat(np.array([done_s for _, _, _, done_s in kept]), lengths)
    return done - k * packet_period_s


def _completions(rows, users: int) -> list[tuple[int, int, int, float]] | None:
    """``(origin, first_k, last_k, done_s)``: packets first_k..last_k of ``origin`` reached the last of
    the other users at ``done_s``; ordered by origin, then packet. None unless the rows come in time
    order, from time 0, with each user's mark of each origin rising (as a run writes them).

    Walking the rows in time order, a packet is complete when the lowest mark of its origin over the
    other users reaches it: the same instant as the latest first arrival the search takes. (The checks
    are made in the walk: a separate scan of the rows costs more.)"""
    held = [[0] * users for _ in range(users)]  # held[origin][user]
    for origin in range(users):
        held[origin][origin] = math.inf  # a user's own packets never hold up the lowest mark
    lowest = [0] * users
    found: list[list] = [[] for _ in range(users)]
    last_t = 0.0  # the search counts from 0: an earlier time is not a run's
    for t, u, o, mark in rows:
        if t < last_t:
            return None
        last_t = t
        if u == o or not (0 <= u < users and 0 <= o < users):
            continue  # the search never looks at these
        marks = held[o]
        was = marks[u]
        if mark <= was:
            return None
        marks[u] = mark
        if was == lowest[o]:  # this user may have held the lowest mark up
            now = min(marks)
            if now > was:
                found[o].append((o, was + 1, now, t))
                lowest[o] = now
    return [seg for segs in found for seg in segs]


def _dissemination_times_by_search(log: DeliveryLog, users: int, packet_period_s: float, window_start_s: float,
                                   window_end_s: float) -> np.ndarray:
    """``dissemination_times`` for any log: per packet, the latest first arrival over the other users."""
    arrivals = log.arrival_times(users)
    out = []
    for origin in range(users):
        series = [arrivals.get((u, origin)) for u in range(users) if u != origin]
        if any(s is None for s in series):
            continue  # some user never received this origin's data
        complete_upto = min(int(marks[-1]) for _, marks in series)
        if complete_upto < 1:
            continue
        k = np.arange(1, complete_upto + 1)
        done = np.zeros(len(k))
        for times, marks in series:
            done = np.maximum(done, times[np.searchsorted(marks, k, side="left")])
        keep = (done >= window_start_s) & (done <= window_end_s)
        out.append(done[keep] - k[keep] * packet_period_s)
    return np.concatenate(out) if out else np.zeros(0)


def speed_convergence_time(speeds_by_ferry: list[list[tuple[float, float]]], tolerance: float) -> float | None:
    """Earliest time after which every ferry's requested speed stays within ``tolerance`` of its final value."""
    latest = 0.0
    for speeds in speeds_by_ferry:
        if not speeds:
            return None
        final = speeds[-1][1]
        t_conv = speeds[0][0]
        for t, s in speeds:
            if abs(s - final) > tolerance:
                t_conv = None
            elif t_conv is None:
                t_conv = t
        if t_conv is None:
            return None
        latest = max(latest, t_conv)
    return latest


def service_convergence_time(visits_by_user: list[list[tuple[float, str]]], ferries: int,
                             tolerance_s: float, laps: int = 3) -> float | None:
    """The flights' rule: converged once the service times at a node vary by no more than
    ``tolerance_s`` over ``laps`` successive laps (``laps * ferries`` intervals); the
    run's time is the latest over nodes."""
    window = laps * max(1, ferries)
    latest = 0.0
    for visits in visits_by_user:
        intervals = service_intervals(visits)
        lengths = [iv for _, iv in intervals]
        found = None
        for j in range(window - 1, len(intervals)):
            chunk = lengths[j - window + 1: j + 1]  # the last `window` intervals up to j
            if max(chunk) - min(chunk) <= tolerance_s:
                found = intervals[j][0]
                break
        if found is None:
            return None
        latest = max(latest, found)
    return latest
