"""Analytical predictions for equally spaced ferries at convergence (eqs. 3 and 4),
generalised from the paper's square to any convex polygon of users."""

from __future__ import annotations

import math
from dataclasses import dataclass


def edge_lengths(polygon: list[tuple[float, float]]) -> list[float]:
    """Length of the edge from user i to user i+1 (traversal order), closing the polygon."""
    n = len(polygon)
    return [math.dist(polygon[i], polygon[(i + 1) % n]) for i in range(n)]


def final_speed(perimeter: float, ferries: int, s_min: float, s_max: float, decay_s: float) -> float:
    """Eq. (3): the converged speed s*, or s_max when P / (N T) exceeds it."""
    if perimeter / (ferries * decay_s) > s_max:
        return s_max
    return (s_min + math.sqrt(s_min**2 + 4 * perimeter * (s_max - s_min) / (ferries * decay_s))) / 2


def dissemination_time(polygon, ferries: int, speed: float) -> float:
    """Eq. (4) for any polygon: a packet waits on average half the service interval, P/(2N s),
    then rides to the last user to get it, the one just before its origin: P minus the
    origin's incoming edge. Averaged over origins; on a square, (3L + P/(2N)) / s."""
    edges = edge_lengths(polygon)
    perimeter = sum(edges)
    n = len(edges)
    ride = sum(perimeter - edges[(o - 1) % n] for o in range(n)) / n
    return (ride + perimeter / (2 * ferries)) / speed


@dataclass(frozen=True)
class Prediction:
    perimeter: float
    separation: float  # P / N
    final_speed: float  # eq. (3)
    service_time: float  # P / N / s*
    dissemination_time: float  # eq. (4)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def predict(polygon, ferries: int, s_min: float, s_max: float, decay_s: float) -> Prediction:
    perimeter = sum(edge_lengths(polygon))
    s = final_speed(perimeter, ferries, s_min, s_max, decay_s)
    return Prediction(perimeter, perimeter / ferries, s, perimeter / ferries / s,
                      dissemination_time(polygon, ferries, s))
