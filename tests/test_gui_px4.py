"""The GUI works the same on real-time drivers: ``hail run --gui`` against two emulated PX4s (MAVSDK
over loopback UDP). The page's live connection sees the run on the real clock, the vehicles flying,
and commands through the operator path with their reasons."""

from __future__ import annotations

import json

import pytest
import yaml

pytest.importorskip("mavsdk")
pytest.importorskip("starlette")

from gui_harness import ROOT, HailProcess, free_tcp_port  # noqa: E402
from px4_harness import FAST, Emulator, free_port_range  # noqa: E402

pytestmark = pytest.mark.slow


def _until(ws, predicate, limit=5000):
    for _ in range(limit):
        msg = json.loads(ws.recv(timeout=30))
        if predicate(msg):
            return msg
    raise AssertionError("no such message")


def test_the_gui_on_emulated_px4s(tmp_path):
    from websockets.sync.client import connect

    data = yaml.safe_load((ROOT / "examples" / "stigmergy_px4.yaml").read_text())
    base = free_port_range(2)
    for i, v in enumerate(data["vehicles"]):
        v["address"] = f"udpin://127.0.0.1:{base + i}"
    o = data["world"]["origin"]
    config = tmp_path / "stigmergy_px4.yaml"
    config.write_text(yaml.safe_dump(data))
    emu = Emulator(["--base-port", str(base), "--count", "2", "--fix-delay", "0.2", *FAST,
                    f"--origin={o['lat_deg']},{o['lon_deg']},{o['alt_m']}"], 2)
    try:
        proc = HailProcess(["run", str(config), "--gui", "--gui-port", str(free_tcp_port()), "--duration", "120",
                            "--no-log", "-q"], cwd=tmp_path, timeout_s=60)
        try:
            host = proc.url.split("//")[1].split("/")[0]
            with connect(f"ws://{host}/ws", origin=f"http://{host}", open_timeout=30) as ws:
                hello = _until(ws, lambda m: m["type"] == "hello")
                assert hello["clock"] == {"virtual": False, "rate": None} and hello["scene"]["drivers"] == ["mavsdk"]
                flying = set()
                while flying != {"ferry1", "ferry2"}:  # launched and flying the algorithm's legs
                    batch = _until(ws, lambda m: m["type"] == "batch")
                    flying |= {s["vehicle"] for s in batch["states"] if s["in_air"] and s["autonomy"] and s["z"] > 1}
                ws.send(json.dumps({"type": "command", "id": 1, "words": ["goto", "ferry1", "500", "0", "5", "2"]}))
                refused = _until(ws, lambda m: m["type"] == "reply" and m["id"] == 1)
                assert refused["ok"] is False and refused["reason"] == "OUT_OF_BOUNDS"
                ws.send(json.dumps({"type": "command", "id": 2, "words": ["auto", "off", "ferry2"]}))
                assert _until(ws, lambda m: m["type"] == "reply" and m["id"] == 2)["ok"] is True
                _until(ws, lambda m: m["type"] == "batch" and any(
                    s["vehicle"] == "ferry2" and s["autonomy"] is False for s in m["states"]))
                ws.send(json.dumps({"type": "command", "id": 3, "words": ["hold", "ferry2"]}))
                held = _until(ws, lambda m: m["type"] == "reply" and m["id"] == 3)
                assert held["ok"] is True, held
        finally:
            proc.stop()
    finally:
        assert emu.stop() == 0, emu.stderr
