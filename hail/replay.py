"""``hail replay RUN_DIR``: a run log played back into the GUI's page (play, pause, seek, speed), so
a past run is looked at the way a live one is.

The log's states are interpolated between samples (a simulated vehicle reports only when its
motion changes, and moves in straight segments in between); commands, events, variables and
contacts are replayed as they were logged. The map comes from the run folder's ``scene.json``.
"""

from __future__ import annotations

import asyncio
import bisect
import json
import sys
from pathlib import Path
from typing import TextIO

from .errors import ConfigError
from .gui import DEFAULT_PORT
from .gui.access import DEFAULT_HOST
from .gui.feed import Feed, LOG_WINDOW
from .gui.scene import read_scene

TICK_S = 0.05  # wall seconds between playback steps
_KIND_FILES = {"command": "commands", "event": "events", "variable": "variables", "contact": "contacts"}
_NUMERIC = ("x", "y", "z", "vx", "vy", "vz")


def _read_jsonl(path: Path) -> list[dict]:
    if not path.exists():
        return []
    rows = []
    with open(path) as f:
        for line in f:
            line = line.strip()
            if line:
                try:
                    rows.append(json.loads(line))
                except ValueError:
                    break  # a run that was killed mid-write: its last line is cut
    return rows


class RunLogReader:
    """One run's JSON-lines log, in memory, indexed by time."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        if not (self.folder / "states.jsonl").exists():
            if (self.folder / "run.mcap").exists():
                raise ConfigError("RUN_DIR", "replay reads the JSON-lines log; this run has only run.mcap",
                                  str(folder), "open run.mcap in Foxglove, or log runs with format [jsonl, mcap]")
            if (self.folder / "states.csv").exists():
                raise ConfigError("RUN_DIR", "replay reads JSON-lines logs; this one is CSV", str(folder),
                                  "a run logged with run.log.format: jsonl (the default)")
            raise ConfigError("RUN_DIR", "is not a run log folder (no states.jsonl)", str(folder),
                              "a folder hail run wrote (runs/<config>-<time>)")
        self.states: dict[str, list[dict]] = {}
        for row in _read_jsonl(self.folder / "states.jsonl"):
            self.states.setdefault(row["vehicle"], []).append(row)
        for rows in self.states.values():
            rows.sort(key=lambda r: r["t"])
        self._state_t = {vid: [r["t"] for r in rows] for vid, rows in self.states.items()}
        records = [(r.get("t") or 0.0, kind, r) for kind, name in _KIND_FILES.items()
                   for r in _read_jsonl(self.folder / f"{name}.jsonl")]
        records.sort(key=lambda x: x[0])
        self.records = records
        self._record_t = [t for t, _, _ in records]
        ends = [rows[-1]["t"] for rows in self.states.values() if rows] + self._record_t[-1:]
        self.duration_s = max(ends) if ends else 0.0
        scene = read_scene(self.folder)
        self.scene = scene or {"config": "", "algorithm": "", "drivers": [], "geofence": None, "ground_nodes": []}
        self.scene["config"] = self.scene.get("config") or self.folder.name
        self.scene["vehicles"] = self.scene.get("vehicles") or sorted(self.states)

    def state_at(self, vehicle: str, t_s: float) -> dict | None:
        """The vehicle's state at ``t_s``: the sample before it, moved along to the next one."""
        rows, times = self.states[vehicle], self._state_t[vehicle]
        i = bisect.bisect_right(times, t_s) - 1
        if i < 0:
            return None
        a = rows[i]
        if i + 1 >= len(rows) or t_s <= a["t"]:
            return a
        b = rows[i + 1]
        k = (t_s - a["t"]) / (b["t"] - a["t"]) if b["t"] > a["t"] else 0.0
        row = dict(a, t=t_s)
        for key in _NUMERIC:
            if isinstance(a.get(key), (int, float)) and isinstance(b.get(key), (int, float)):
                row[key] = a[key] + k * (b[key] - a[key])
        return row

    def records_between(self, t0_s: float, t1_s: float) -> list[tuple[float, str, dict]]:
        """The records with t0 < t <= t1."""
        i = bisect.bisect_right(self._record_t, t0_s)
        j = bisect.bisect_right(self._record_t, t1_s)
        return self.records[i:j]


class ReplaySource:
    """The page's data from a run log; the page's play/pause/seek/speed messages drive it."""

    def __init__(self, log: RunLogReader, speed: float = 1.0, playing: bool = True):
        self.log = log
        self.feed = Feed()
        self.t_s = 0.0
        self.speed = speed
        self.playing = playing
        self._task: asyncio.Task | None = None
        self._status()

    def hello(self) -> dict:
        return {"mode": "replay", "scene": self.log.scene, "clock": {"virtual": False},
                "replay": {"duration_s": self.log.duration_s}}

    def start(self) -> None:
        self._seek(0.0)
        self._task = asyncio.get_running_loop().create_task(self._play(), name="hail-replay")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)

    def _status(self) -> None:
        self.feed.extra = {"replay": {"t": self.t_s, "playing": self.playing, "speed": self.speed,
                                      "duration_s": self.log.duration_s}}
        self.feed.t_s = self.t_s

    def _states(self) -> None:
        for vid in self.log.states:
            row = self.log.state_at(vid, self.t_s)
            if row is not None:
                self.feed.put("state", {"vehicle": vid, "state": row})

    def _advance(self, t_s: float) -> None:
        for _, kind, rec in self.log.records_between(self.t_s, t_s):
            self.feed.put(kind, rec)
        self.t_s = t_s
        self._states()
        self._status()

    def _seek(self, t_s: float) -> None:
        t_s = min(max(0.0, t_s), self.log.duration_s)
        self.feed.reset(t_s)
        before = self.log.records_between(-1.0, t_s)
        # what the page shows at t: every command's and variable's newest value, the latest events
        for _, kind, rec in before if len(before) < 50_000 else before[-50_000:]:
            if kind in ("command", "variable"):
                self.feed.put(kind, rec)
        for _, kind, rec in [r for r in before if r[1] in ("event", "contact")][-LOG_WINDOW:]:
            self.feed.put(kind, rec)
        self.t_s = t_s
        self._states()
        self._status()

    async def _play(self) -> None:
        loop = asyncio.get_running_loop()
        last = loop.time()
        while True:
            await asyncio.sleep(TICK_S)
            now = loop.time()
            if self.playing:
                t = min(self.log.duration_s, self.t_s + (now - last) * self.speed)
                if t >= self.log.duration_s:
                    self.playing = False
                self._advance(t)
            last = now

    async def handle(self, message: dict) -> dict | None:
        if message.get("type") != "replay":
            return {"ok": False, "reason": "INVALID", "detail": "a replay takes play, pause, seek and speed only"}
        action = message.get("action")
        try:
            if action == "play":
                if self.t_s >= self.log.duration_s:
                    self._seek(0.0)
                self.playing = True
            elif action == "pause":
                self.playing = False
            elif action == "seek":
                self._seek(float(message["t"]))
            elif action == "speed":
                speed = float(message["speed"])
                if not 0 < speed <= 1000:
                    raise ValueError("speed must be in (0, 1000]")
                self.speed = speed
            else:
                raise ValueError(f"unknown action {action!r}")
        except (KeyError, TypeError, ValueError) as exc:
            return {"ok": False, "reason": "INVALID", "detail": str(exc)}
        self._status()
        self.feed.touch()
        return {"ok": True, "command": action, "detail": f"t = {self.t_s:.1f} s"}


def replay(run_dir: str | Path, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, speed: float = 1.0,
           play: bool = True, out: TextIO | None = None) -> int:
    """Serve the replay of ``run_dir`` until Ctrl-C."""
    from .gui.server import GuiServer

    if not 0 < speed <= 1000:
        raise ConfigError("--speed", "must be in (0, 1000]", speed)
    log = RunLogReader(run_dir)
    source = ReplaySource(log, speed=speed, playing=play)
    gui = GuiServer(lambda swarm, cfg: source, host=host, port=port, out=out)

    async def main() -> None:
        gui.attach(None, None)
        try:
            await asyncio.Event().wait()  # until Ctrl-C
        finally:
            await gui.detach()

    gui.announce()
    (out or sys.stderr).write(f"hail: replaying {log.folder} ({log.duration_s:.1f} s); Ctrl-C ends\n")
    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        pass
    return 0
