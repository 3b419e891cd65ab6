"""``hail run --foxglove``: the live run served to the Foxglove app through the SDK's WebSocket server;
a Foxglove client sees every topic advertised and receives messages of a subscribed one."""

from __future__ import annotations

import json
import time

import pytest

pytest.importorskip("foxglove")

from gui_harness import ROOT, free_tcp_port  # noqa: E402

pytestmark = pytest.mark.slow


def test_the_foxglove_app_sees_the_live_run(tmp_path):
    import subprocess
    import sys

    from websockets.sync.client import connect

    port = free_tcp_port()
    proc = subprocess.Popen([sys.executable, "-m", "hail.cli", "run", str(ROOT / "examples" / "stigmergy.yaml"),
                             "--foxglove", "--foxglove-port", str(port), "--rate", "5", "--duration", "600",
                             "--no-log", "-q"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        assert f"ws://127.0.0.1:{port}" in proc.stderr.readline()
        deadline = time.monotonic() + 30
        while True:  # the server starts once the vehicles are connected
            try:
                ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=5)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        with ws:
            channels = {}
            info = None
            while not {"/scene", "/vehicles/ferry1/pose", "/vehicles/ferry2/fix"} <= set(channels):
                msg = json.loads(ws.recv(timeout=20))
                if msg["op"] == "serverInfo":
                    info = msg
                elif msg["op"] == "advertise":
                    channels.update({c["topic"]: c for c in msg["channels"]})
            assert info["name"] == "hail"
            assert channels["/vehicles/ferry1/pose"]["schemaName"] == "foxglove.PoseInFrame"
            assert channels["/scene"]["schemaName"] == "foxglove.SceneUpdate"
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 7, "channelId": channels["/vehicles/ferry1/pose"]["id"]}]}))
            while True:
                data = ws.recv(timeout=20)
                if isinstance(data, bytes) and data[0] == 1:  # messageData
                    assert int.from_bytes(data[1:5], "little") == 7
                    break
    finally:
        proc.terminate()
        proc.wait(30)
