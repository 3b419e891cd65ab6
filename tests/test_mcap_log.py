"""The MCAP run log: every topic in Foxglove's well-known schemas (or JSON), read back with the
``mcap`` reader; its contents agree with the JSON-lines log of the same run."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("foxglove")
mcap_reader = pytest.importorskip("mcap.reader")

from gui_harness import ROOT  # noqa: E402
from hail.assembly import build_run  # noqa: E402
from hail.config import load_config  # noqa: E402
from hail.gui.scene import scene_of  # noqa: E402
from hail.mcap_log import McapLog  # noqa: E402
from hail.runner import run_async  # noqa: E402
from hail.vloop import run_virtual  # noqa: E402

STIGMERGY = ROOT / "examples" / "stigmergy.yaml"


def read_mcap(path):
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: (summary.schemas[c.schema_id].name, c.message_encoding) for c in summary.channels.values()}
        messages = {}
        for schema, channel, message in reader.iter_messages():
            messages.setdefault(channel.topic, []).append(message)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    return topics, messages, metadata


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mcap")
    cfg = load_config(STIGMERGY, {"run.duration_s": 120})
    the_run = build_run(cfg)
    log = McapLog(folder)
    log.scene(scene_of(the_run, "stigmergy.yaml"))
    stop = the_run.events.listen(log.write)
    result = run_virtual(run_async(the_run, log_dir=folder / "jsonl", stop_on_signals=False))
    stop()
    log.close()
    assert log.error is None
    return folder, result, read_mcap(folder / "run.mcap")


def test_every_topic_is_there_in_its_schema(logged):
    _, _, (topics, messages, _) = logged
    expected = {"/scene": ("foxglove.SceneUpdate", "protobuf"), "/log": ("foxglove.Log", "protobuf"),
                "/commands": ("hail.Command", "json"), "/contacts": ("hail.Contact", "json"),
                "/variables/requested_speed_m_s": ("hail.Variable", "json"),
                "/variables/pheromone": ("hail.Variable", "json")}
    for vid in ("ferry1", "ferry2"):
        expected[f"/vehicles/{vid}/pose"] = ("foxglove.PoseInFrame", "protobuf")
        expected[f"/vehicles/{vid}/fix"] = ("foxglove.LocationFix", "protobuf")
        expected[f"/vehicles/{vid}/state"] = ("hail.State", "json")
    assert topics == expected
    assert all(messages.get(t) for t in expected), {t: len(messages.get(t, [])) for t in expected}


def test_the_mcap_agrees_with_the_json_lines_log(logged):
    folder, result, (_, messages, metadata) = logged
    jsonl = folder / "jsonl"
    rows = [json.loads(line) for line in (jsonl / "states.jsonl").read_text().splitlines()]
    commands = [json.loads(line) for line in (jsonl / "commands.jsonl").read_text().splitlines()]
    for vid in ("ferry1", "ferry2"):
        mine = [r for r in rows if r["vehicle"] == vid]
        states = [json.loads(m.data) for m in messages[f"/vehicles/{vid}/state"]]
        assert [(s["t"], s["x"], s["y"]) for s in states] == [(r["t"], r["x"], r["y"]) for r in mine]
        assert len(messages[f"/vehicles/{vid}/pose"]) == len(mine) == len(messages[f"/vehicles/{vid}/fix"])
    logged_commands = [json.loads(m.data) for m in messages["/commands"]]
    assert [(c["vehicle"], c["command"], c["accepted"]) for c in logged_commands] == \
        [(c["vehicle"], c["command"], c["accepted"]) for c in commands]
    # log times follow the run's clock from one epoch, in order within a topic
    times = [m.log_time for m in messages["/vehicles/ferry1/state"]]
    assert times == sorted(times)
    first = json.loads(messages["/vehicles/ferry1/state"][-1].data)["t"] - json.loads(
        messages["/vehicles/ferry1/state"][0].data)["t"]
    assert (times[-1] - times[0]) / 1e9 == pytest.approx(first, abs=1e-6)
    scene = json.loads(metadata["hail"]["scene"])
    assert scene["geofence"]["polygon"][0] == [-2.0, -2.0] and scene["config"] == "stigmergy.yaml"


def test_a_refused_command_is_a_warning_in_the_log_topic(tmp_path):
    import foxglove  # noqa: F401  (the decoder of the Log schema is not needed: the text is in the bytes)

    log = McapLog(tmp_path)
    log.write("command", {"t": 1.0, "vehicle": "ferry1", "path": "operator", "command": "goto", "accepted": False,
                          "reason": "OUT_OF_BOUNDS", "detail": "target outside the geofence"})
    log.write("event", {"t": 2.0, "vehicle": "ferry1", "event": "autonomy_off", "detail": "operator"})
    log.close()
    _, messages, _ = read_mcap(tmp_path / "run.mcap")
    texts = [m.data for m in messages["/log"]]
    assert len(texts) == 2
    assert b"OUT_OF_BOUNDS" in texts[0] and b"target outside the geofence" in texts[0]
    assert b"autonomy_off" in texts[1]
    log.write("event", {"t": 3.0, "vehicle": "ferry1", "event": "late", "detail": ""})  # after close: ignored
    assert log.error is None


@pytest.mark.parametrize("origin", [(-34.9285, 138.6007, 50.0), (47.397742, 8.545594, 488.0), (78.2, -15.6, 10.0)])
def test_the_fixes_agree_with_the_frame(origin):
    import random

    from hail.foxglove_out import _FastGeodetic
    from hail.frames import Frame
    from hail.types import Geodetic, Vec3

    frame = Frame(Geodetic(*origin), geoid_separation_m=12.5)
    fast = _FastGeodetic(frame)
    rng = random.Random(1)
    for _ in range(200):
        p = Vec3(rng.uniform(-5e4, 5e4), rng.uniform(-5e4, 5e4), rng.uniform(-100, 3000))
        assert fast(*p) == pytest.approx(tuple(frame.to_geodetic(p)), abs=1e-7)
