"""The GUI in a real browser (headless Chromium through Playwright): the page loads and the
vehicles move on the map; the Autonomy Mode toggle reaches the gate (the algorithm's commands stop
reaching the driver, then resume); a click on the map flies the vehicle there; a goto outside the
geofence shows its reason; off loopback the page needs the token; a replay seeks."""

from __future__ import annotations

import json
import math
import urllib.error
import urllib.request

import pytest

from gui_harness import ROOT, HailProcess, browser_page, free_tcp_port, need_browser, save_shot

pytestmark = pytest.mark.slow
STIGMERGY = str(ROOT / "examples" / "stigmergy.yaml")


@pytest.fixture(scope="module", autouse=True)
def _browser_present():
    need_browser()


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """One paced stigmergy run (x4 the wall clock) that several tests look at."""
    folder = tmp_path_factory.mktemp("gui_live")
    proc = HailProcess(["run", STIGMERGY, "--gui", "--gui-port", str(free_tcp_port()), "--rate", "4",
                        "--duration", "3000", "--log-dir", str(folder / "log"), "-q"], cwd=folder)
    yield proc
    proc.stop()


def _vehicle(page, vid):
    return page.evaluate(f"hail.vehicles[{json.dumps(vid)}].row")


def _open(page, url):
    page.goto(url)
    page.wait_for_function("hail.scene !== null && Object.values(hail.vehicles).every(v => v.row)", timeout=30_000)


def _click_world(page, x, y):
    sx, sy = page.evaluate(f"hail.worldToScreen({x}, {y})")
    box = page.locator("#map").bounding_box()
    page.mouse.click(box["x"] + sx, box["y"] + sy)


def test_the_page_loads_and_the_ferries_move_on_the_map(live, tmp_path):
    with browser_page() as page:
        _open(page, live.url)
        assert "stigmergy.yaml" in page.text_content("#config")
        assert page.locator("#vehicles tbody tr").count() == 2
        first = {v: page.evaluate(f"hail.worldToScreen(hail.vehicles.{v}.row.x, hail.vehicles.{v}.row.y)")
                 for v in ("ferry1", "ferry2")}
        page.wait_for_function("""() => ['ferry1', 'ferry2'].every(v => hail.vehicles[v].trail.length > 5)""",
                               timeout=30_000)
        page.wait_for_timeout(1500)  # a few more batches: the trails and the plot fill in
        later = {v: page.evaluate(f"hail.worldToScreen(hail.vehicles.{v}.row.x, hail.vehicles.{v}.row.y)")
                 for v in ("ferry1", "ferry2")}
        for v in first:
            assert math.dist(first[v], later[v]) > 5, f"{v} did not move on the map"
        assert "virtual time, x4" in page.text_content("#clock")
        assert page.locator("#plot-requested_speed_m_s").count() == 1
        save_shot(page, tmp_path, "gui_live.png")
        assert page.errors == []


def test_a_click_on_the_map_flies_the_vehicle_there(live):
    with browser_page() as page:
        _open(page, live.url)
        page.click("#row-ferry2 td.vid")
        page.check("#clickgoto")
        page.fill("#gotospeed", "0.5")
        _click_world(page, 3.0, 3.0)
        page.wait_for_function("hail.replies.length >= 1", timeout=20_000)
        reply = page.evaluate("hail.replies[hail.replies.length - 1]")
        assert reply["ok"] is True and reply["command"] == "goto", reply
        page.wait_for_function("""() => { const r = hail.vehicles.ferry2.row;
            return Math.hypot(r.x - 3, r.y - 3) < 0.15 && Math.hypot(r.vx, r.vy) < 0.05; }""", timeout=60_000)
        row = _vehicle(page, "ferry2")
        assert row["autonomy"] is False  # the operator took it over
        assert "goto: accepted" in page.text_content("#row-ferry2 .reply")


def test_a_goto_outside_the_geofence_shows_its_reason(live):
    with browser_page() as page:
        _open(page, live.url)
        page.click("#row-ferry2 td.vid")
        page.check("#clickgoto")
        _click_world(page, 8.7, 3.0)  # the fence ends at x = 8 m
        page.wait_for_function("hail.replies.length >= 1", timeout=20_000)
        text = page.text_content("#row-ferry2 .reply")
        assert "refused OUT_OF_BOUNDS" in text and "geofence" in text, text


def test_the_autonomy_toggle_reaches_the_gate_and_hands_back(tmp_path):
    log = tmp_path / "log"
    proc = HailProcess(["run", STIGMERGY, "--gui", "--gui-port", str(free_tcp_port()), "--rate", "10",
                        "--duration", "120", "--log-dir", str(log), "-q"], cwd=tmp_path)
    try:
        with browser_page() as page:
            _open(page, proc.url)
            page.wait_for_function("hail.t > 10", timeout=30_000)
            page.click("#row-ferry1 button.auto")
            page.wait_for_function("hail.vehicles.ferry1.row.autonomy === false", timeout=20_000)
            assert page.text_content("#row-ferry1 button.auto") == "off"
            t_off = page.evaluate("hail.t")
            page.wait_for_function(f"hail.t > {t_off + 20}", timeout=30_000)
            page.click("#row-ferry1 button.auto")
            page.wait_for_function("hail.vehicles.ferry1.row.autonomy === true", timeout=20_000)
            save_shot(page, tmp_path, "gui_autonomy.png")
        assert proc.wait(60) == 0
    finally:
        proc.stop()
    events = [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]
    commands = [json.loads(line) for line in (log / "commands.jsonl").read_text().splitlines()]
    off = [e["t"] for e in events if e["vehicle"] == "ferry1" and e["event"] == "autonomy_off"
           and "operator" in e["detail"]]
    on = [e["t"] for e in events if e["vehicle"] == "ferry1" and e["event"] == "autonomy_on" and e["t"] > off[0]]
    assert off and on, events
    t_off, t_on = off[0], on[0]
    algorithm = [c for c in commands if c["vehicle"] == "ferry1" and c["path"] == "algorithm" and c["accepted"]]
    assert not [c for c in algorithm if t_off < c["t"] < t_on], "an algorithm command reached the driver"
    assert [c for c in algorithm if c["t"] > t_on], "the algorithm did not take the vehicle back"
    # and the vehicle held still while the operator had it: the simulator reports on change only, so
    # its last report before the hand-back is at rest, where the next one finds it
    states = [json.loads(line) for line in (log / "states.jsonl").read_text().splitlines() if '"ferry1"' in line]
    before = [s for s in states if t_off <= s["t"] < t_on]
    after = [s for s in states if s["t"] >= t_on]
    assert before and after
    assert math.hypot(before[-1]["vx"], before[-1]["vy"]) < 0.01
    assert math.dist((before[-1]["x"], before[-1]["y"]), (after[0]["x"], after[0]["y"])) < 0.05


def test_off_loopback_the_page_needs_the_token(tmp_path):
    port = free_tcp_port("127.0.0.2")
    proc = HailProcess(["run", STIGMERGY, "--gui", "--gui-host", "127.0.0.2", "--gui-port", str(port),
                        "--rate", "5", "--duration", "600", "--no-log", "-q"], cwd=tmp_path)
    try:
        assert "?token=" in proc.url
        bare = proc.url.split("?")[0]
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(bare, timeout=10)
        assert refused.value.code == 403
        with browser_page() as page:
            response = page.goto(bare)
            assert response.status == 403 and "token" in page.text_content("body")
            _open(page, proc.url)  # with the token: the page, its cookie and its live connection
            assert page.locator("#vehicles tbody tr").count() == 2
    finally:
        proc.stop()


def test_replay_plays_and_seeks(tmp_path):
    import subprocess
    import sys

    log = tmp_path / "log"
    subprocess.run([sys.executable, "-m", "hail.cli", "run", STIGMERGY, "--duration", "120", "--log-dir", str(log),
                    "-q"], check=True, capture_output=True, timeout=120)
    proc = HailProcess(["replay", str(log), "--gui-port", str(free_tcp_port()), "--paused"], cwd=tmp_path)
    try:
        with browser_page() as page:
            _open(page, proc.url)
            assert page.is_visible("#replaybar") and page.text_content("#play") == "play"
            page.eval_on_selector("#seek", "(el) => { el.value = '60'; el.dispatchEvent(new Event('change')); }")
            page.wait_for_function("hail.replay && Math.abs(hail.replay.t - 60) < 1e-6",
                                   timeout=20_000)
            page.wait_for_timeout(300)
            rows = [json.loads(line) for line in (log / "states.jsonl").read_text().splitlines()]
            for vid in ("ferry1", "ferry2"):
                before = [r for r in rows if r["vehicle"] == vid and r["t"] <= 60][-1]
                after = [r for r in rows if r["vehicle"] == vid and r["t"] > 60][0]
                k = (60 - before["t"]) / (after["t"] - before["t"])
                expect = (before["x"] + k * (after["x"] - before["x"]), before["y"] + k * (after["y"] - before["y"]))
                shown = _vehicle(page, vid)
                assert math.dist(expect, (shown["x"], shown["y"])) < 1e-6, (vid, expect, shown)
            assert page.evaluate("hail.t") == pytest.approx(60)
            page.click("#play")
            page.wait_for_function("hail.replay.playing && hail.replay.t > 61", timeout=20_000)
    finally:
        proc.stop()
