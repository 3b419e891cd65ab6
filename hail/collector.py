"""The garbage collector's settings while a run flies.

A run keeps many objects alive for a short while (each vehicle's latest sample and state, its
pending sleep and timer): under the default threshold (a young collection every 700 allocations)
the collector walks them again and again, about a seventh of the CPU of a thousand-vehicle run.
For the run, young collections come less often, and what exists when the run starts (the vehicles,
the drivers, the modules) is left out of the passes. Refcounting frees everything as ever; only
cycles wait a little longer. Both are given back as they were when the run ends.
"""

from __future__ import annotations

import gc
from typing import Callable

RUN_YOUNG_THRESHOLD = 20_000  # allocations between young collections during a run (default: 700)


def tune_for_run() -> Callable[[], None]:
    """Set the collector up for a run; returns the function that restores it. Never lowers a
    threshold the process set higher, and freezes nothing when the process froze objects itself:
    those stay as the process left them. (Telling costs a walk over what the process froze, so a
    process that freezes pays it once a run; one that does not, nothing.)"""
    thresholds = gc.get_threshold()
    froze = gc.get_freeze_count() == 0
    if froze:
        gc.freeze()
    if thresholds[0] < RUN_YOUNG_THRESHOLD:
        gc.set_threshold(RUN_YOUNG_THRESHOLD, *thresholds[1:])

    def restore() -> None:
        gc.set_threshold(*thresholds)
        if froze:
            gc.unfreeze()

    return restore
