"""The collector's setting during a run: tuned while it flies, given back as it was after it,
whether the run ends well or fails, and a process's own setting respected; a sweep's many runs
leave no garbage piling up."""

from __future__ import annotations

import gc
from pathlib import Path

import pytest

import hail
from hail import Algorithm, registry
from hail.collector import RUN_YOUNG_THRESHOLD, tune_for_run

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "patrol.yaml"


class _Sees(Algorithm):
    """Notes the collector's settings from inside the run; fails if asked to."""

    seen: list = []

    async def run(self, ctx) -> None:
        _Sees.seen.append(gc.get_threshold()[0])
        if self.params.get("fail"):
            raise RuntimeError("algorithm bug")


@pytest.fixture
def sees():
    registry.register(registry.ALGORITHMS, "collector_sees", _Sees)
    _Sees.seen = []
    before = gc.get_threshold()
    yield _Sees.seen
    gc.set_threshold(*before)


def _config(fail: bool = False) -> hail.Config:
    cfg = hail.load_config(EXAMPLE).model_dump()
    cfg["algorithm"] = {"name": "collector_sees", "params": {"fail": fail}}
    cfg["run"]["duration_s"] = 30.0
    cfg["run"]["log"] = {"dir": None}
    cfg["run"]["progress"] = False
    return hail.parse_config(cfg)


@pytest.mark.parametrize("fail", [False, True])
def test_a_run_tunes_the_collector_and_gives_it_back(sees, fail):
    gc.set_threshold(700, 10, 10)
    result = hail.run(_config(fail), stop_on_signals=False)
    assert result.stopped_by == ("error" if fail else "algorithm")
    assert sees == [RUN_YOUNG_THRESHOLD]
    assert gc.get_threshold() == (700, 10, 10)


def test_a_process_s_own_settings_stay_as_it_set_them(sees):
    gc.set_threshold(RUN_YOUNG_THRESHOLD * 2, 5, 5)
    hail.run(_config(), stop_on_signals=False)
    assert sees == [RUN_YOUNG_THRESHOLD * 2]  # not lowered
    assert gc.get_threshold() == (RUN_YOUNG_THRESHOLD * 2, 5, 5)


def test_restore_gives_back_exactly_what_was_there():
    before = gc.get_threshold()
    try:
        gc.set_threshold(900, 7, 3)
        restore = tune_for_run()
        assert gc.get_threshold() == (RUN_YOUNG_THRESHOLD, 7, 3)
        restore()
        assert gc.get_threshold() == (900, 7, 3)
    finally:
        gc.set_threshold(*before)



def test_many_runs_in_one_process_leave_no_garbage_piling_up():
    """The cycles each ferry run leaves are still collected: the objects alive after 60 Table I runs
    in one process are about those after 20 (each run leaves some 300 behind if they are not)."""
    from hail_algorithms.experiments.stigmergy import experiment

    settings, _, _ = experiment.resolve(experiment.build_parser().parse_args(["--preset", "table1-n1"]))
    counts = []
    for seed in range(60):
        _, _, error = experiment.run_one(0, experiment.run_kwargs(settings, seed))
        assert error is None, error
        if seed in (19, 59):
            counts.append(len(gc.get_objects()))
    assert counts[1] < counts[0] + 3000, counts


def test_a_sweep_worker_leaves_what_it_started_with_out_of_the_collector():
    from concurrent.futures import ProcessPoolExecutor

    from hail_algorithms.experiments.stigmergy import experiment

    with ProcessPoolExecutor(1, initializer=experiment._worker_start) as pool:
        assert pool.submit(gc.get_freeze_count).result(timeout=60) > 1000
    assert gc.get_freeze_count() == 0  # and the sweep's own process freezes nothing
