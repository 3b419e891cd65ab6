"""The collector's settings during a run: tuned while it flies, given back as they were after it,
whether the run ends well or fails, and a process's own settings respected."""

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
        _Sees.seen.append((gc.get_threshold()[0], gc.get_freeze_count() > 0))
        if self.params.get("fail"):
            raise RuntimeError("algorithm bug")


@pytest.fixture
def sees():
    registry.register(registry.ALGORITHMS, "collector_sees", _Sees)
    _Sees.seen = []
    before = gc.get_threshold()
    yield _Sees.seen
    gc.set_threshold(*before)
    gc.unfreeze()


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
    assert gc.get_freeze_count() == 0
    result = hail.run(_config(fail), stop_on_signals=False)
    assert result.stopped_by == ("error" if fail else "algorithm")
    assert sees == [(RUN_YOUNG_THRESHOLD, True)]
    assert gc.get_threshold() == (700, 10, 10)
    assert gc.get_freeze_count() == 0


def test_a_process_s_own_settings_stay_as_it_set_them(sees):
    gc.set_threshold(RUN_YOUNG_THRESHOLD * 2, 5, 5)
    gc.freeze()
    hail.run(_config(), stop_on_signals=False)
    assert sees == [(RUN_YOUNG_THRESHOLD * 2, True)]  # neither lowered
    assert gc.get_threshold() == (RUN_YOUNG_THRESHOLD * 2, 5, 5)
    assert gc.get_freeze_count() > 0  # nor unfrozen (what refcounting freed has left it)


def test_restore_gives_back_exactly_what_was_there():
    before = gc.get_threshold()
    try:
        gc.set_threshold(900, 7, 3)
        restore = tune_for_run()
        assert gc.get_threshold() == (RUN_YOUNG_THRESHOLD, 7, 3) and gc.get_freeze_count() > 0
        restore()
        assert gc.get_threshold() == (900, 7, 3) and gc.get_freeze_count() == 0
    finally:
        gc.set_threshold(*before)
        gc.unfreeze()
