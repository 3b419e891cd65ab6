"""The run log: states, commands, events, recorded variables and comms contacts, as JSON lines or CSV.

One file per kind in the chosen folder (``states.jsonl``, ``commands.csv``...).
Writes are buffered; ``close()`` (always reached by the runner, Ctrl-C included)
flushes everything.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import IO, Any

from . import clock
from .types import State

_COLUMNS = {
    "states": ["t", "vehicle", "x", "y", "z", "vx", "vy", "vz", "yaw_deg", "armed", "in_air", "autonomy",
               "ready", "link_ok", "mode", "battery", "target_x", "target_y", "target_z", "age_s"],
    "commands": ["t", "vehicle", "path", "command", "accepted", "reason", "detail", "args"],
    "events": ["t", "vehicle", "event", "detail"],
    "variables": ["t", "vehicle", "name", "value"],
    "contacts": ["t", "sender", "receiver", "kind", "msg_id", "reply_to"],
}
_KIND_FILE = {"state": "states", "command": "commands", "event": "events", "variable": "variables",
              "contact": "contacts"}


def _state_row(s: State) -> dict:
    tgt = s.target or (None, None, None)
    return {"t": s.time_s, "vehicle": s.vehicle_id, "x": s.position.x, "y": s.position.y, "z": s.position.z,
            "vx": s.velocity.x, "vy": s.velocity.y, "vz": s.velocity.z, "yaw_deg": s.yaw_deg, "armed": s.armed,
            "in_air": s.in_air, "autonomy": s.autonomy, "ready": s.ready, "link_ok": s.link_ok, "mode": s.mode,
            "battery": s.battery_fraction, "target_x": tgt[0], "target_y": tgt[1], "target_z": tgt[2],
            "age_s": s.age_s if math.isfinite(s.age_s) else None}


def _json_default(o: Any):
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "value"):
        return o.value
    return str(o)


class RunLog:
    def __init__(self, folder: str | Path, fmt: str = "jsonl", states: bool = True):
        if fmt not in ("jsonl", "csv"):
            raise ValueError(f"log format must be jsonl or csv, not {fmt!r}")
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.fmt = fmt
        self.log_states = states
        self._files: dict[str, IO[str]] = {}
        self._writers: dict[str, Any] = {}
        self.counts = {k: 0 for k in _COLUMNS}
        self._closed = False

    def _out(self, name: str):
        if name not in self._files:
            f = open(self.folder / f"{name}.{self.fmt}", "w", newline="")
            self._files[name] = f
            if self.fmt == "csv":
                w = csv.DictWriter(f, fieldnames=_COLUMNS[name], extrasaction="ignore")
                w.writeheader()
                self._writers[name] = w
        return self._files[name]

    def write(self, kind: str, record: dict) -> None:
        if self._closed:
            return  # a late record must not reopen (and truncate) a finished file
        name = _KIND_FILE[kind]
        if name == "states":
            if not self.log_states:
                return
            row = _state_row(record["state"])
        else:
            row = dict(record)
            row.setdefault("t", clock.now())
            if name == "commands" and self.fmt == "csv":
                base = set(_COLUMNS["commands"])
                row = {**{k: v for k, v in row.items() if k in base},
                       "args": json.dumps({k: v for k, v in row.items() if k not in base}, default=_json_default)}
            if name == "variables" and self.fmt == "csv" and not isinstance(row["value"], (int, float, str)):
                row["value"] = json.dumps(row["value"], default=_json_default)
        f = self._out(name)
        self.counts[name] += 1
        if self.fmt == "csv":
            self._writers[name].writerow(row)
        else:
            f.write(json.dumps(row, default=_json_default) + "\n")

    def flush(self) -> None:
        for f in self._files.values():
            f.flush()

    def close(self) -> None:
        if self._closed:
            return  # reopening would truncate the files
        self._closed = True
        for name in _COLUMNS:  # every kind gets its file, even with no records (a CSV keeps its header)
            if name != "states" or self.log_states:
                self._out(name)
        for f in self._files.values():
            f.close()
        self._files.clear()
        self._writers.clear()
