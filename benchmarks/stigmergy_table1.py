"""Time the full Table I reproduction (both rows, 1000 runs each) through the real
algorithm code on the simulator: runs per second, single process against all cores.

    python benchmarks/stigmergy_table1.py            # 1000 runs per row
    python benchmarks/stigmergy_table1.py --quick    # 100 runs per row

Each run is a complete ``hail.run`` (config validation, connect, the Stigmergy
algorithm through the mobility agent, stop, close) on the virtual-time loop.
"""

from __future__ import annotations

import os
import time

from _benchutil import flush, parse_args, print_header

from hail_algorithms.experiments.stigmergy.experiment import Progress, sweep
from hail_algorithms.experiments.stigmergy.presets import preset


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


def timed(settings: dict, workers: int) -> tuple[float, list[dict]]:
    t0 = time.perf_counter()
    out = sweep(settings, workers, _Silent(settings["runs"]))
    return time.perf_counter() - t0, out


def main() -> None:
    args = parse_args(__doc__.splitlines()[0])
    runs = 100 if args.quick else 1000
    cores = os.cpu_count() or 1
    print_header("HAIL benchmark: Table I reproduction (stigmergic ferrying, simulator, virtual time)")
    print(f"{runs} runs per row; 'all cores' = {cores} worker processes\n")
    print(f"{'row':<10} {'workers':>7} {'wall s':>8} {'runs/s':>8} {'ms/run':>8} {'contacts/run':>13}")
    totals = {1: 0.0, cores: 0.0}
    for name in ("table1-n1", "table1-n2"):
        s = settings_of(name, runs)
        for workers in sorted({1, cores}):
            wall, out = timed(s, workers)
            totals[workers] += wall
            contacts = sum(r["contacts"] for r in out) / len(out)
            print(f"{name:<10} {workers:>7} {wall:>8.2f} {runs / wall:>8.1f} {wall / runs * 1e3:>8.2f} "
                  f"{contacts:>13.1f}")
            flush()
    print()
    for workers, wall in sorted(totals.items()):
        print(f"both rows, {workers} worker(s): {wall:.2f} s wall, {2 * runs / wall:.1f} runs/s")
    if cores > 1:
        print(f"parallel speed-up over a single process: x{totals[1] / totals[cores]:.2f} on {cores} cores")


if __name__ == "__main__":
    main()
