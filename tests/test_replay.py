"""``hail replay``'s reading of a run log: states interpolated between samples, records replayed in
their time order, a seek that shows the state of that instant, play/pause/speed from the page."""

from __future__ import annotations

import asyncio
import json

import pytest

from gui_harness import ROOT
from hail.assembly import build_run
from hail.config import load_config
from hail.errors import ConfigError
from hail.replay import ReplaySource, RunLogReader
from hail.runner import run_async
from hail.vloop import run_virtual


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("replay") / "log"
    cfg = load_config(ROOT / "examples" / "stigmergy.yaml", {"run.duration_s": 90})
    run_virtual(run_async(build_run(cfg), log_dir=folder, stop_on_signals=False))
    return folder


def _rows(folder, name):
    return [json.loads(line) for line in (folder / f"{name}.jsonl").read_text().splitlines()]


def test_states_are_interpolated_between_samples(folder):
    log = RunLogReader(folder)
    rows = [r for r in _rows(folder, "states") if r["vehicle"] == "ferry1"]
    a, b = next((a, b) for a, b in zip(rows, rows[1:]) if b["t"] - a["t"] > 1 and (a["x"], a["y"]) != (b["x"], b["y"]))
    mid = (a["t"] + b["t"]) / 2
    s = log.state_at("ferry1", mid)
    assert (s["x"], s["y"], s["t"]) == pytest.approx(((a["x"] + b["x"]) / 2, (a["y"] + b["y"]) / 2, mid))
    assert log.state_at("ferry1", a["t"]) == a  # a sample time gives that sample
    assert log.state_at("ferry1", -1.0) is None
    assert log.state_at("ferry1", 1e9)["t"] == rows[-1]["t"]  # after the end: the last sample
    assert log.scene["geofence"]["polygon"][0] == [-2.0, -2.0] and log.duration_s == pytest.approx(90, abs=1)


def test_records_come_in_time_order(folder):
    log = RunLogReader(folder)
    between = log.records_between(10.0, 40.0)
    times = [t for t, _, _ in between]
    assert times == sorted(times) and all(10.0 < t <= 40.0 for t in times)
    commands = [r for r in _rows(folder, "commands") if 10.0 < r["t"] <= 40.0]
    assert [r for _, k, r in between if k == "command"] == commands


@pytest.mark.slow  # playing takes wall time
def test_seek_shows_that_instant_and_the_page_drives_play_pause_speed(folder):
    log = RunLogReader(folder)

    async def main():
        source = ReplaySource(log, playing=False)
        source.start()
        try:
            assert (await source.handle({"type": "replay", "action": "seek", "t": 45}))["ok"]
            version, batch = source.feed.batch_since(-1)
            assert batch["reset"] and batch["replay"]["t"] == 45 and not batch["replay"]["playing"]
            shown = {s["vehicle"]: (s["x"], s["y"]) for s in batch["states"]}
            for vid in ("ferry1", "ferry2"):
                s = log.state_at(vid, 45)
                assert shown[vid] == (s["x"], s["y"])
            last_cmd = [r for r in _rows(folder, "commands") if r["t"] <= 45 and r["vehicle"] == "ferry1"][-1]
            assert [c for c in batch["commands"] if c["vehicle"] == "ferry1"] == [last_cmd]
            assert (await source.handle({"type": "replay", "action": "speed", "speed": 100}))["ok"]
            assert (await source.handle({"type": "replay", "action": "play"}))["ok"]
            await asyncio.sleep(0.3)
            assert source.t_s > 45 and source.playing
            assert (await source.handle({"type": "replay", "action": "pause"}))["ok"]
            t = source.t_s
            await asyncio.sleep(0.2)
            assert source.t_s == t
            bad = await source.handle({"type": "replay", "action": "speed", "speed": -1})
            assert bad["ok"] is False and bad["reason"] == "INVALID"
            assert (await source.handle({"type": "command", "words": ["goto"]}))["ok"] is False  # no commands
            await source.handle({"type": "replay", "action": "seek", "t": 1e9})
            assert source.t_s == log.duration_s
        finally:
            await source.stop()

    asyncio.run(main())


def test_a_folder_without_a_json_lines_log_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="not a run log folder"):
        RunLogReader(tmp_path)
    (tmp_path / "states.csv").write_text("t\n")
    with pytest.raises(ConfigError, match="CSV"):
        RunLogReader(tmp_path)
