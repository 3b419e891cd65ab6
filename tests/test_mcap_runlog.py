"""``run.log.format: mcap`` (alone, or with a text format: ``[jsonl, mcap]``): the runner writes the
MCAP log, with every topic, next to (or instead of) the JSON-lines files; bad lists are refused."""

from __future__ import annotations

import pytest

pytest.importorskip("foxglove")

from gui_harness import ROOT  # noqa: E402
from hail.cli import main  # noqa: E402
from hail.config import load_config  # noqa: E402
from hail.errors import ConfigError  # noqa: E402
from hail.replay import RunLogReader  # noqa: E402
from test_mcap_log import read_mcap  # noqa: E402

STIGMERGY = str(ROOT / "examples" / "stigmergy.yaml")
TOPICS = {"/scene", "/log", "/commands", "/contacts", "/variables/requested_speed_m_s", "/variables/pheromone",
          *(f"/vehicles/{v}/{k}" for v in ("ferry1", "ferry2") for k in ("pose", "fix", "state"))}


def test_jsonl_and_mcap_from_the_command_line(tmp_path, capsys):
    folder = tmp_path / "log"
    assert main(["run", STIGMERGY, "--duration", "60", "--log-dir", str(folder), "--log-format", "jsonl,mcap",
                 "-q"]) == 0
    assert {"states.jsonl", "commands.jsonl", "run.mcap", "scene.json"} <= {p.name for p in folder.iterdir()}
    topics, messages, metadata = read_mcap(folder / "run.mcap")
    assert set(topics) == TOPICS and all(messages[t] for t in TOPICS)
    assert "geofence" in metadata["hail"]["scene"]
    log = RunLogReader(folder)  # the same folder replays
    assert set(log.states) == {"ferry1", "ferry2"} and log.duration_s == pytest.approx(60, abs=1)


def test_mcap_alone(tmp_path):
    folder = tmp_path / "log"
    cfg = tmp_path / "mcap.yaml"
    cfg.write_text((ROOT / "examples" / "stigmergy.yaml").read_text() + "\n  log: {format: mcap}\n")
    assert load_config(cfg).run.log.format == "mcap"
    assert main(["run", str(cfg), "--duration", "30", "--log-dir", str(folder), "-q"]) == 0
    assert {p.name for p in folder.iterdir()} == {"run.mcap", "scene.json"}
    topics, messages, _ = read_mcap(folder / "run.mcap")
    assert set(topics) == TOPICS


@pytest.mark.parametrize("bad", [[], ["jsonl", "jsonl"], ["jsonl", "csv"], ["mcap", "xml"], "parquet"])
def test_bad_formats_are_refused(bad):
    with pytest.raises(ConfigError, match="run.log.format"):
        load_config(STIGMERGY, {"run.log.format": bad})
