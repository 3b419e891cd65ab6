"""Time the Table IV reproduction (aggregation-based ferrying): 100 runs of each of the four rectangles
through the real algorithm code on the simulator.

    python benchmarks/aggregation_table4.py              # 100 runs per rectangle, one process
    python benchmarks/aggregation_table4.py --quick      # 10 runs per rectangle
    python benchmarks/aggregation_table4.py --workers 2  # over two processes

Each run is a complete ``hail.run`` (config validation, connect, four vehicles' 10 Hz field controllers
through the mobility agent, five rendezvous, stop, close) on the virtual-time loop.
"""

from __future__ import annotations

import argparse
import time

from _benchutil import flush, print_header

from hail_algorithms.experiments.aggregation.experiment import PUBLIC_BASE, run_kwargs
from hail_algorithms.experiments.aggregation.presets import PRESET_NAMES, preset
from hail_algorithms.experiments.aggregation.scenarios import run_config
from hail_algorithms.experiments.stigmergy.experiment import Progress, sweep


class _Silent(Progress):
    def step(self) -> None:
        pass


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10 runs per rectangle")
    ap.add_argument("--workers", type=int, default=1, help="processes (default 1: the machine is shared)")
    args = ap.parse_args()
    runs = 10 if args.quick else 100
    print_header("HAIL benchmark: Table IV reproduction (aggregation-based ferrying, simulator, virtual time)")
    print(f"{runs} runs per rectangle, {args.workers} worker process(es)\n")
    print(f"{'rectangle':<11} {'wall s':>8} {'runs/s':>8} {'ms/run':>8} {'commands/run':>13} {'virtual s/run':>14}")
    total = 0.0
    for name in PRESET_NAMES:
        settings = {"size_m": preset(name).size_m, "altitude": 1.5, "base": PUBLIC_BASE, "runs": runs, "seed": 1}
        t0 = time.perf_counter()
        out = sweep(settings, args.workers, _Silent(runs), kwargs_of=run_kwargs, build=run_config)
        wall = time.perf_counter() - t0
        total += wall
        commands = sum(s["commands"] for s in out) / len(out)
        virtual = sum(s["cycles"][-1]["end_s"] for s in out) / len(out)
        print(f"{name:<11} {wall:>8.2f} {runs / wall:>8.1f} {wall / runs * 1e3:>8.1f} {commands:>13.0f} "
              f"{virtual:>14.1f}")
        flush()
    print(f"\nall four, {4 * runs} runs: {total:.2f} s wall")


if __name__ == "__main__":
    main()
