"""The simulator's results are pinned: every digit of a handful of Table I runs (both rows) as
recorded in tests/data/stigmergy_regression (written by tools/stigmergy_fixture.py before the
speed work), a run's results do not depend on what else runs in the process, and the
``--json`` report of a short sweep is the same, bit for bit."""

from __future__ import annotations

import contextlib
import io
import json
import threading
from pathlib import Path

import pytest

from hail_algorithms.experiments.stigmergy import experiment

DATA = Path(__file__).parent / "data" / "stigmergy_regression"
ROWS = ("table1-n1", "table1-n2")


def _settings(row: str) -> dict:
    settings, _, _ = experiment.resolve(experiment.build_parser().parse_args(["--preset", row]))
    return settings


def _summary(row: str, seed: int) -> dict:
    _, summary, error = experiment.run_one(0, experiment.run_kwargs(_settings(row), seed))
    assert error is None, error
    return json.loads(json.dumps(summary))  # as the fixture holds it: tuples are lists


def _expected(row: str) -> dict[str, dict]:
    return json.loads((DATA / f"{row}_summaries.json").read_text())


@pytest.mark.parametrize("row", ROWS)
def test_every_pinned_seed_gives_the_recorded_summary(row):
    expected = _expected(row)
    assert len(expected) >= 4
    for seed, summary in expected.items():
        assert _summary(row, int(seed)) == summary, f"{row} seed {seed}"


def test_a_run_beside_other_runs_gives_what_it_gives_alone():
    """Runs on their own loops in threads of one process, all at once, then one alone: the same."""
    expected = _expected("table1-n2")
    seeds = [int(s) for s in expected]
    got: dict[int, dict] = {}
    errors: list[BaseException] = []

    def one(seed: int) -> None:
        try:
            got[seed] = _summary("table1-n2", seed)
        except BaseException as exc:  # reported below, in the test's thread
            errors.append(exc)

    threads = [threading.Thread(target=one, args=(s,)) for s in seeds]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    for seed in seeds:
        assert got[seed] == expected[str(seed)], f"seed {seed} beside others"
    alone = seeds[1]
    assert _summary("table1-n2", alone) == got[alone]


@pytest.mark.parametrize("row", ROWS)
def test_the_json_report_of_a_short_sweep_is_the_recorded_one(row):
    expected = json.loads((DATA / f"{row}_report_seed1_runs3.json").read_text())
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        code = experiment.main(["--preset", row, "--runs", "3", "--seed", "1", "--workers", "1", "--json"])
    assert code == 0
    assert json.loads(buf.getvalue()) == expected


@pytest.mark.slow  # the whole of Table I: about 25 CPU-s
def test_the_full_table_one_is_the_recorded_one_bit_for_bit():
    """Every summary of both rows, 1000 runs each (seeds 1 to 1000), hashed as recorded before the
    speed work (tools/stigmergy_fixture.py's sibling dump: json.dumps(..., sort_keys=True))."""
    import hashlib

    class Quiet(experiment.Progress):
        def step(self):
            self.done += 1

    out = {}
    for row in ROWS:
        settings, _, _ = experiment.resolve(experiment.build_parser().parse_args(
            ["--preset", row, "--runs", "1000", "--seed", "1"]))
        out[row] = experiment.sweep(settings, 2, Quiet(1000))
    digest = hashlib.sha256(json.dumps(out, sort_keys=True).encode()).hexdigest()
    assert digest == (DATA / "table1_full_sha256.txt").read_text().strip()
