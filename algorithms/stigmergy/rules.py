"""The algorithm's two rules: pheromone decay, eq. (2), and the speed rule, eq. (1)."""

from __future__ import annotations


def pheromone(t_since_visit_s: float, decay_s: float) -> float:
    """Eq. (2): decays linearly from 1 to 0 over ``decay_s`` since the last ferry visit."""
    if t_since_visit_s <= decay_s:
        return 1.0 - t_since_visit_s / decay_s
    return 0.0


def speed_for(pheromone_level: float, s_min: float, s_max: float) -> float:
    """Eq. (1): a fresh trail (another ferry was just here) slows the ferry down."""
    return s_min + (s_max - s_min) * (1.0 - pheromone_level)
