"""Time the full Table I reproduction (both rows, 1000 runs each) through the real
algorithm code on the simulator: CPU per ferry leg, against the bare asyncio floor.

    python benchmarks/stigmergy_table1.py            # 1000 runs per row
    python benchmarks/stigmergy_table1.py --quick    # 100 runs per row

Each run is a complete ``hail.run`` (config validation, connect, the Stigmergy
algorithm through the mobility agent, stop, close) on the virtual-time loop, through
the experiment's own sweep. A ferry leg is one user visit (the run's ``contacts``).
CPU is process time: in-process for one worker; for the pool, the parent's process time
plus its children's (``resource.getrusage(RUSAGE_CHILDREN)``, counted once the pool is
shut down), so a shared machine's other load does not count. The floor is the bare
asyncio skeleton of one leg (benchmarks/_floor.py), timed in this process.
"""

from __future__ import annotations

import os
import resource
import time

from _benchutil import flush, parse_args, print_header
from _floor import floor_us_per_leg

from hail_algorithms.experiments.stigmergy.experiment import Progress, sweep
from hail_algorithms.experiments.stigmergy.presets import preset

TARGET_US_PER_LEG = 40.0


class _Silent(Progress):
    def step(self) -> None:
        pass


def settings_of(name: str, runs: int) -> dict:
    from hail_algorithms.experiments.stigmergy.experiment import BASE

    s = dict(BASE)
    s.update(preset(name).options)
    s.update(runs=runs, seed=1)
    if s["polygon"] is None:
        from hail_algorithms.experiments.stigmergy.scenarios import square

        s["polygon"] = square(s["side"])
    return s


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(settings: dict, workers: int) -> tuple[float, float, float, list[dict]]:
    """(wall s, parent CPU s, children CPU s, summaries)."""
    c0, p0, t0 = _children_cpu_s(), time.process_time(), time.perf_counter()
    out = sweep(settings, workers, _Silent(settings["runs"]))
    wall, parent = time.perf_counter() - t0, time.process_time() - p0
    return wall, parent, _children_cpu_s() - c0, out


def main() -> None:
    args = parse_args(__doc__.splitlines()[0])
    runs = 100 if args.quick else 1000
    cores = os.cpu_count() or 1
    print_header("HAIL benchmark: Table I reproduction (stigmergic ferrying, simulator, virtual time)")
    floor_us = floor_us_per_leg()
    print(f"{runs} runs per row; pool = {cores} worker processes; floor (bare asyncio leg): {floor_us:.2f} us CPU\n")
    print(f"{'row':<10} {'workers':>7} {'wall s':>7} {'CPU s':>7} {'parent':>7} {'legs/run':>9} "
          f"{'us/leg':>7} {'x floor':>7} {'parent ms/run':>13}")
    totals: dict[int, list[float]] = {}
    legs_total = 0
    for name in ("table1-n1", "table1-n2"):
        s = settings_of(name, runs)
        for workers in sorted({1, cores}):
            wall, parent, children, out = timed(s, workers)
            cpu = parent + children
            legs = sum(r["contacts"] for r in out)
            if workers == 1:
                legs_total += legs
            t = totals.setdefault(workers, [0.0, 0.0])
            t[0] += wall
            t[1] += cpu
            us_leg = cpu / legs * 1e6
            parent_ms = parent / runs * 1e3 if workers > 1 else float("nan")
            print(f"{name:<10} {workers:>7} {wall:>7.2f} {cpu:>7.2f} {parent:>7.2f} {legs / runs:>9.1f} "
                  f"{us_leg:>7.1f} {us_leg / floor_us:>7.2f} {parent_ms:>13.3f}")
            flush()
    print()
    for workers, (wall, cpu) in sorted(totals.items()):
        print(f"both rows, {workers} worker(s): {wall:.2f} s wall, {cpu:.2f} CPU-s, "
              f"{cpu / legs_total * 1e6:.1f} us CPU per leg (target <= {TARGET_US_PER_LEG:g}), "
              f"x{cpu / legs_total * 1e6 / floor_us:.2f} the floor")
    if cores > 1:
        print(f"parallel speed-up over a single process: x{totals[1][0] / totals[cores][0]:.2f} on {cores} cores "
              "(wall; shared machine)")


if __name__ == "__main__":
    main()
