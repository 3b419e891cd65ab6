"""The GUI's server pieces: who may connect (token, Host, Origin), the feed's coalescing, the
port fallback; and, on a paced simulated run, the live connection end to end (commands through
the operator path, their reasons, the token off loopback, nothing left running after the run)."""

from __future__ import annotations

import asyncio
import io
import json
import socket
import threading
import urllib.error
import urllib.request

import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")

from gui_harness import ROOT, free_tcp_port  # noqa: E402
from hail.assembly import build_run  # noqa: E402
from hail.config import load_config  # noqa: E402
from hail.errors import ConfigError  # noqa: E402
from hail.gui.access import Access, new_token  # noqa: E402
from hail.gui.feed import Feed  # noqa: E402
from hail.gui.server import bind, live_gui  # noqa: E402
from hail.runner import run_async  # noqa: E402
from hail.vloop import VirtualTimeLoop  # noqa: E402

STIGMERGY = ROOT / "examples" / "stigmergy.yaml"


def _scope(kind="http", host="127.0.0.1:8470", origin=None, query=b"", cookie=None, auth=None):
    headers = [(b"host", host.encode())]
    if origin is not None:
        headers.append((b"origin", origin.encode()))
    if cookie is not None:
        headers.append((b"cookie", cookie.encode()))
    if auth is not None:
        headers.append((b"authorization", auth.encode()))
    return {"type": kind, "headers": headers, "query_string": query}


# -- access ------------------------------------------------------------------------------------
def test_loopback_needs_no_token_but_its_own_host_name():
    a = Access("127.0.0.1", 8470, None)
    assert a.refusal(_scope()) is None
    assert a.refusal(_scope(host="localhost:8470")) is None
    assert "not to host" in a.refusal(_scope(host="evil.example:8470"))  # DNS rebinding


def test_live_connection_needs_the_pages_origin_on_loopback_too():
    a = Access("127.0.0.1", 8470, None)
    assert a.refusal(_scope("websocket", origin="http://127.0.0.1:8470")) is None
    assert "origin" in a.refusal(_scope("websocket", origin="http://evil.example"))
    assert "origin" in a.refusal(_scope("websocket"))  # none at all


def test_another_address_needs_the_token_every_way_it_can_come():
    token = new_token()
    a = Access("127.0.0.2", 9000, token)
    host = "127.0.0.2:9000"
    assert "token" in a.refusal(_scope(host=host))
    assert "token" in a.refusal(_scope(host=host, query=b"token=wrong"))
    assert a.refusal(_scope(host=host, query=f"token={token}".encode())) is None
    assert a.refusal(_scope(host=host, cookie=f"hail_gui_token={token}")) is None
    assert a.refusal(_scope(host=host, auth=f"Bearer {token}")) is None
    assert "origin" in a.refusal(_scope("websocket", host=host, cookie=f"hail_gui_token={token}",
                                        origin="http://evil.example"))
    with pytest.raises(ValueError):
        Access("0.0.0.0", 9000, None)


# -- the feed ----------------------------------------------------------------------------------
def test_feed_keeps_the_newest_state_per_vehicle_and_every_event():
    feed = Feed(now=lambda: 5.0)
    for i in range(10):
        feed.put("state", {"vehicle": "a", "state": {"vehicle": "a", "t": i, "x": float(i)}})
    feed.put("event", {"t": 1.0, "vehicle": "a", "event": "autonomy_off", "detail": ""})
    feed.put("event", {"t": 2.0, "vehicle": "a", "event": "autonomy_on", "detail": ""})
    feed.put("command", {"t": 2.0, "vehicle": "a", "command": "goto", "accepted": True})
    feed.put("command", {"t": 3.0, "vehicle": "a", "command": "hold", "accepted": False})
    version, batch = feed.batch_since(-1)
    assert [s["x"] for s in batch["states"]] == [9.0]
    assert [e["event"] for e in batch["log"]] == ["autonomy_off", "autonomy_on"]
    assert [c["command"] for c in batch["commands"]] == ["hold"]
    assert batch["t"] == 5.0
    _, again = feed.batch_since(version)
    assert again["states"] == [] and again["log"] == [] and again["commands"] == []
    feed.put("state", {"vehicle": "b", "state": {"vehicle": "b", "t": 4, "x": float("nan")}})
    _, later = feed.batch_since(version)
    assert later["states"] == [{"vehicle": "b", "t": 4, "x": None}]  # no NaN for the browser's JSON


def test_feed_reset_tells_readers_to_clear():
    feed = Feed()
    feed.put("state", {"vehicle": "a", "state": {"vehicle": "a", "t": 1, "x": 1.0}})
    version, _ = feed.batch_since(-1)
    feed.reset(10.0)
    feed.put("state", {"vehicle": "a", "state": {"vehicle": "a", "t": 10, "x": 2.0}})
    _, batch = feed.batch_since(version)
    assert batch.get("reset") and [s["x"] for s in batch["states"]] == [2.0]


# -- the port --------------------------------------------------------------------------------
def test_a_taken_port_falls_back_to_the_next_and_says_so():
    port = free_tcp_port()
    taken = socket.socket()
    taken.bind(("127.0.0.1", port))
    taken.listen(1)
    out = io.StringIO()
    try:
        sock = bind("127.0.0.1", port, out)
        assert sock.getsockname()[1] == port + 1
        assert f"port {port} is taken; using {port + 1}" in out.getvalue()
        sock.close()
        with pytest.raises(ConfigError, match="all taken"):
            bind("127.0.0.1", port, out, tries=1)
    finally:
        taken.close()


# -- a live run --------------------------------------------------------------------------------
class _Client(threading.Thread):
    """A WebSocket client in a thread of its own (the run's loop is paced virtual time)."""

    def __init__(self, url: str, origin: str, script):
        super().__init__(daemon=True)
        self.url, self.origin, self.script = url, origin, script
        self.error: BaseException | None = None
        self.result = None

    def run(self):
        from websockets.sync.client import connect
        try:
            with connect(self.url, origin=self.origin, open_timeout=20) as ws:
                self.result = self.script(ws)
        except BaseException as exc:  # reported by the test
            self.error = exc


def _until(ws, predicate, limit=2000):
    for _ in range(limit):
        msg = json.loads(ws.recv(timeout=20))
        if predicate(msg):
            return msg
    raise AssertionError("no such message")


def _gui_run(host: str, duration_s: float, script, token=None):
    cfg = load_config(STIGMERGY, {"run.duration_s": duration_s})
    the_run = build_run(cfg)
    out = io.StringIO()
    gui = live_gui(the_run, config_name="stigmergy.yaml", host=host, port=free_tcp_port(host), rate=10.0, out=out,
                   token=token)
    gui.announce()
    base = f"http://{host}:{gui.port}"
    client = _Client(f"ws://{host}:{gui.port}/ws" + (f"?token={gui.token}" if gui.token else ""), base, script)
    left = []

    async def main():
        before = asyncio.all_tasks()
        client.start()
        result = await run_async(the_run, console=gui, stop_on_signals=False)
        left.extend(t for t in asyncio.all_tasks() - before if not t.done())
        return result

    loop = VirtualTimeLoop(rate=10.0)
    try:
        result = loop.run_until_complete(main())
    finally:
        loop.close()
    client.join(30)
    return result, client, left, out.getvalue(), gui


@pytest.mark.slow
def test_live_connection_commands_through_the_operator_path_and_nothing_outlives_the_run():
    def script(ws):
        hello = _until(ws, lambda m: m["type"] == "hello")
        moving = _until(ws, lambda m: m["type"] == "batch" and any(s["vehicle"] == "ferry1" for s in m["states"]))
        ws.send(json.dumps({"type": "command", "id": 1, "words": ["goto", "ferry2", "50", "0", "1", "0.3"]}))
        refused = _until(ws, lambda m: m["type"] == "reply" and m.get("id") == 1)
        ws.send(json.dumps({"type": "command", "id": 2, "words": ["auto", "off", "ferry1"]}))
        off = _until(ws, lambda m: m["type"] == "reply" and m.get("id") == 2)
        manual = _until(ws, lambda m: m["type"] == "batch" and any(
            s["vehicle"] == "ferry1" and s["autonomy"] is False for s in m["states"]))
        ws.send("not json")
        junk = _until(ws, lambda m: m["type"] == "reply")
        ended = _until(ws, lambda m: m.get("ended"))
        return hello, moving, refused, off, manual, junk, ended

    result, client, left, out, gui = _gui_run("127.0.0.1", 80.0, script)
    assert client.error is None, client.error
    hello, moving, refused, off, manual, junk, ended = client.result
    assert hello["mode"] == "live" and hello["clock"] == {"virtual": True, "rate": 10.0}
    assert hello["scene"]["vehicles"] == ["ferry1", "ferry2"] and hello["scene"]["geofence"]["polygon"]
    assert refused["ok"] is False and refused["reason"] == "OUT_OF_BOUNDS" and "geofence" in refused["detail"]
    assert off["ok"] is True
    assert result.stopped_by == "duration"
    assert result.vehicles["ferry2"]["rejected"] >= 1  # the refused goto reached the vehicle's operator path
    assert junk["ok"] is False
    assert left == [] and gui.token is None and "GUI at http://127.0.0.1:" in out


@pytest.mark.slow
def test_off_loopback_every_request_needs_the_token():
    seen = {}

    def script(ws):
        url = f"http://127.0.0.2:{port_of[0]}/"
        for name, target in (("bare", url), ("wrong", url + "?token=nope"), ("right", url + f"?token={token}")):
            try:
                with urllib.request.urlopen(target, timeout=20) as r:
                    seen[name] = r.status
            except urllib.error.HTTPError as exc:
                seen[name] = exc.code
        from websockets.sync.client import connect
        try:
            with connect(f"ws://127.0.0.2:{port_of[0]}/ws", origin=f"http://127.0.0.2:{port_of[0]}", open_timeout=20):
                seen["ws_without_token"] = "open"
        except Exception as exc:
            seen["ws_without_token"] = type(exc).__name__
        return _until(ws, lambda m: m["type"] == "hello")

    token = new_token()
    port_of = [None]
    import hail.gui.server as server

    real_bind = server.bind

    def spy(host, port, out, tries=server.PORT_TRIES):
        sock = real_bind(host, port, out, tries)
        port_of[0] = sock.getsockname()[1]
        return sock

    server.bind = spy
    try:
        result, client, left, out, gui = _gui_run("127.0.0.2", 15.0, script, token=token)
    finally:
        server.bind = real_bind
    assert client.error is None, client.error
    assert client.result["mode"] == "live"  # with the token, the live connection opens
    assert seen["bare"] == 403 and seen["wrong"] == 403 and seen["right"] == 200
    assert seen["ws_without_token"] != "open"
    assert f"?token={token}" in out and left == []


@pytest.mark.slow
def test_a_page_that_never_reads_neither_slows_nor_outlives_the_run():
    stuck = []

    def script(ws):  # the ordinary page, plus one that opens its connection and then never reads a byte
        hello = _until(ws, lambda m: m["type"] == "hello")
        host = ws.request.headers["Host"]
        name, port = host.rsplit(":", 1)
        s = socket.create_connection((name, int(port)), timeout=10)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        s.sendall((f"GET /ws HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                   f"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
                   f"Origin: http://{host}\r\n\r\n").encode())
        stuck.append(s)
        ended = _until(ws, lambda m: m.get("ended"))
        return hello, ended

    result, client, left, out, gui = _gui_run("127.0.0.1", 30.0, script)
    for s in stuck:
        s.close()
    assert client.error is None, client.error
    assert stuck and result.stopped_by == "duration" and left == []
