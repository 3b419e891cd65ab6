"""Write the regression fixture of the stigmergy experiment: for a handful of seeds of each Table I
row, every run's summary (exact floats, through ``json``) and the ``--json`` report of those runs.

    python tools/stigmergy_fixture.py tests/data/stigmergy_regression

The fixture pins the simulator's results: a change that alters any digit of them fails
tests/test_perf_regression.py.
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
from pathlib import Path

from hail_algorithms.experiments.stigmergy import experiment

ROWS = ("table1-n1", "table1-n2")
SEEDS = (1, 2, 3, 977)  # run i of a sweep uses seed + i: 1, 2, 3 and a far one
DURATION_S = 900.0


def summaries(row: str) -> dict[str, dict]:
    args = experiment.build_parser().parse_args(["--preset", row])
    settings, _, _ = experiment.resolve(args)
    out = {}
    for seed in SEEDS:
        _, summary, error = experiment.run_one(0, experiment.run_kwargs(settings, seed))
        assert error is None, error
        out[str(seed)] = summary
    return out


def report(row: str, seed: int, runs: int) -> dict:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = experiment.main(["--preset", row, "--runs", str(runs), "--seed", str(seed), "--workers", "1",
                                "--json"])
    assert code == 0
    return json.loads(buf.getvalue())


def main() -> None:
    target = Path(sys.argv[1])
    target.mkdir(parents=True, exist_ok=True)
    for row in ROWS:
        (target / f"{row}_summaries.json").write_text(json.dumps(summaries(row), indent=1) + "\n")
        (target / f"{row}_report_seed1_runs3.json").write_text(json.dumps(report(row, 1, 3), indent=1) + "\n")


if __name__ == "__main__":
    main()
