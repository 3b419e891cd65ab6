"""The garbage collector's setting while a run flies.

A run keeps many objects alive for a short while (each vehicle's latest sample and state, its
pending sleep and timer): under the default threshold (a young collection every 700 allocations)
the collector walks them again and again, about a seventh of the CPU of a thousand-vehicle run.
For the run, young collections come less often; they find the same garbage, later. The threshold
is given back as it was when the run ends.

(Freezing what exists at the start would spare the older passes too, but a frozen run's garbage
cycles join the oldest generation unseen when it thaws: over a sweep of many runs they pile up.)
"""

from __future__ import annotations

import gc
from typing import Callable

RUN_YOUNG_THRESHOLD = 20_000  # allocations between young collections during a run (default: 700)


def tune_for_run() -> Callable[[], None]:
    """Set the collector up for a run; returns the function that restores it. A threshold the
    process set higher is kept."""
    thresholds = gc.get_threshold()
    if thresholds[0] < RUN_YOUNG_THRESHOLD:
        gc.set_threshold(RUN_YOUNG_THRESHOLD, *thresholds[1:])

    def restore() -> None:
        gc.set_threshold(*thresholds)

    return restore
