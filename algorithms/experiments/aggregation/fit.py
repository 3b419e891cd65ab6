"""Fit the two open parameters on the smallest rectangle of Table IV's simulation column.

    python -m hail_algorithms.experiments.aggregation.fit [--runs 20]

A grid over ``attraction_gain`` (the repulsion gain tied to it) and ``return_tolerance_m``; the score is
the sum of squared differences between the measured means of RenTL, RetTL, RenTS, RetTS and the paper's
on 1.25 x 0.75 m. Every other parameter keeps its a-priori value. Prints the grid and the best point;
the defaults of ``AggregationParams`` are the result (docs/aggregation.md).
"""

from __future__ import annotations

import argparse

from hail_algorithms.experiments.stigmergy.experiment import Progress, sweep

from .experiment import PUBLIC_BASE
from .presets import preset
from .scenarios import CYCLES_PER_RUN, run_config, run_secret

FITTED_ON = ("RenTL", "RetTL", "RenTS", "RetTS")
GAINS = (380.0, 400.0, 420.0, 440.0, 460.0, 480.0, 500.0, 520.0)
TOLERANCES_M = (0.015, 0.02, 0.025, 0.03, 0.035, 0.04)


class _Silent(Progress):
    def step(self) -> None:
        pass


def fit_kwargs(settings: dict, seed: int) -> dict:
    return {"size_m": settings["size_m"], "altitude_m": 1.5, "seed": seed, "cycles": CYCLES_PER_RUN,
            "secret": run_secret(PUBLIC_BASE, seed), "params": settings["params"]}


def score(gain: float, tolerance_m: float, runs: int, workers: int = 1) -> tuple[float, dict]:
    pre = preset("1.25x0.75")
    settings = {"size_m": pre.size_m, "runs": runs, "seed": 1,
                "params": {"attraction_gain": gain, "repulsion_gain": gain, "return_tolerance_m": tolerance_m}}
    summaries = sweep(settings, workers, _Silent(runs), kwargs_of=fit_kwargs, build=run_config)
    means = {c: sum(s[c] for s in summaries) / len(summaries) for c in FITTED_ON}
    return sum((means[c] - pre.simulation[c]["mean"]) ** 2 for c in FITTED_ON), means


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    best = None
    for gain in GAINS:
        for tol in TOLERANCES_M:
            sse, means = score(gain, tol, args.runs, args.workers)
            print(f"gain {gain:6.1f}  tolerance {tol:.3f} m  SSE {sse:.4f}  " +
                  "  ".join(f"{c} {means[c]:.2f}" for c in FITTED_ON), flush=True)
            if best is None or sse < best[0]:
                best = (sse, gain, tol, means)
    sse, gain, tol, means = best
    print(f"best: attraction_gain {gain:g}, return_tolerance_m {tol:g} (SSE {sse:.4f}): " +
          ", ".join(f"{c} {means[c]:.2f}" for c in FITTED_ON))


if __name__ == "__main__":
    main()
