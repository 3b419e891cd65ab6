"""The sweep's own cost: parent CPU per run as the sweep grows, and how many cores the workers use.

    python benchmarks/sweep_parent.py [--quick]   # 250, 500, 1000, 2000 short runs (--quick: 250, 1000)

Short Table I runs (the n = 2 row, 20 s of virtual time each) keep the workers' share small, so
the parent's part shows: its process time (``time.process_time``: pool start, sending runs,
collecting results, the progress display) per run, which should stay flat as the run count grows.
"cores used" is the workers' CPU (``RUSAGE_CHILDREN``, counted once the pool is shut down) over
the sweep's wall time: 2 on an idle 2-core machine, less when others load it.
"""

from __future__ import annotations

import os
import resource
import time

from _benchutil import flush, parse_args, print_header

from hail_algorithms.experiments.stigmergy.experiment import Progress, sweep
from stigmergy_table1 import settings_of

TARGET_PARENT_MS = 0.05


class _Silent(Progress):
    def step(self) -> None:
        pass


def main() -> None:
    args = parse_args(__doc__.splitlines()[0])
    sizes = (250, 1000) if args.quick else (250, 500, 1000, 2000)
    workers = os.cpu_count() or 1
    print_header("HAIL benchmark: the sweep's parent cost per run (process pool)")
    print(f"table1-n2, 20 s virtual per run, {workers} workers\n")
    print(f"{'runs':>6} {'wall s':>7} {'parent CPU s':>13} {'parent ms/run':>14} {'workers CPU s':>14} "
          f"{'cores used':>11}")
    for runs in sizes:
        s = settings_of("table1-n2", runs)
        s["duration"] = 20.0
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        p0, w0 = time.process_time(), time.perf_counter()
        sweep(s, workers, _Silent(runs))
        parent, wall = time.process_time() - p0, time.perf_counter() - w0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        children = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
        print(f"{runs:>6} {wall:>7.2f} {parent:>13.3f} {parent / runs * 1e3:>14.3f} {children:>14.2f} "
              f"{children / wall:>11.2f}")
        flush()
    print(f"\ntarget: parent <= {TARGET_PARENT_MS} ms per run, flat in the run count")


if __name__ == "__main__":
    main()
