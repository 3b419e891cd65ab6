"""The launch's layers: which altitude each vehicle flies, from ``run.launch``.

Shared by the launch (hail.swarm) and by the configuration check that a layer is not
below what a driver can fly safely (a GPS vehicle's altitude estimate wanders, and its
home need not be at the origin's altitude).
"""

from __future__ import annotations

from typing import Iterable


def launch_altitudes(vehicle_ids: Iterable[str], altitude_m: float, separation_m: float,
                     highest_first: bool = True) -> dict[str, float]:
    """Launch order (the order given) and altitude per vehicle: the first launched flies highest."""
    ids = list(vehicle_ids)
    n = len(ids)
    alts = [altitude_m + separation_m * (n - 1 - k) for k in range(n)]
    if not highest_first:
        alts.reverse()
    return dict(zip(ids, alts))
