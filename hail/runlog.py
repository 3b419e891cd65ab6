"""The run log: states, commands, events, recorded variables and comms contacts, as JSON lines or CSV.

One file per kind in the chosen folder (``states.jsonl``, ``commands.csv``...).
Writes are buffered; ``close()`` (always reached by the runner, Ctrl-C included)
flushes everything.

The folder is created and every file opened when the log is made, so a folder that
cannot be written is a ``ConfigError`` before any vehicle is touched. A write that
fails later (a full disk) never raises into the run: that file stops, the others go
on, and ``error`` says what was lost.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import IO, Any

from . import clock
from .errors import ConfigError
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


def _unwritable(folder: Path, exc: Exception) -> ConfigError:
    why = getattr(exc, "strerror", None) or exc
    return ConfigError("run.log.dir", f"cannot write the run log in {str(folder)[:200]!r}: {why}",
                       str(folder), "a folder that can be created and written, or --no-log")


def new_run_folder(base: str | Path) -> Path:
    """Create and return ``base``, or ``base-2``, ``base-3``... if taken: each run its own folder,
    even for runs started in the same second (creation is atomic, so two runs never share one)."""
    base = Path(base)
    for n in range(1, 10_000):
        folder = base if n == 1 else base.with_name(f"{base.name}-{n}")
        try:
            folder.mkdir(parents=True)
            return folder
        except FileExistsError:
            continue
        except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the path
            raise _unwritable(folder, exc) from None
    raise ConfigError("run.log.dir", f"no free run folder next to {base}")


class RunLog:
    def __init__(self, folder: str | Path, fmt: str = "jsonl", states: bool = True):
        if fmt not in ("jsonl", "csv"):
            raise ValueError(f"log format must be jsonl or csv, not {fmt!r}")
        if str(folder) == "":
            raise ConfigError("run.log.dir", "is empty", "", "a folder, or no log")
        self.folder = Path(folder)
        self.fmt = fmt
        self.log_states = states
        self._files: dict[str, IO[str]] = {}
        self._writers: dict[str, Any] = {}
        self.counts = {k: 0 for k in _COLUMNS}
        self._closed = False
        self._failed: set[str] = set()  # files whose writes failed: no more writes to them
        #: the first write failure (None: the log is complete)
        self.error: str | None = None
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            for name in _COLUMNS:  # open them all now: an unwritable folder is found before the run
                if name != "states" or self.log_states:
                    self._out(name)
        except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the path
            self._close_files()
            raise _unwritable(self.folder, exc) from None

    def _out(self, name: str):
        if name not in self._files:
            f = open(self.folder / f"{name}.{self.fmt}", "w", newline="")
            self._files[name] = f
            if self.fmt == "csv":
                w = csv.DictWriter(f, fieldnames=_COLUMNS[name], extrasaction="ignore")
                w.writeheader()
                self._writers[name] = w
        return self._files[name]

    def _lost(self, name: str, exc: OSError) -> None:
        """A file that failed: record why, close it quietly, write no more to it."""
        self._failed.add(name)
        if self.error is None:
            self.error = f"writing {self.folder / f'{name}.{self.fmt}'} failed: {exc.strerror or exc}"
        f = self._files.pop(name, None)
        self._writers.pop(name, None)
        if f is not None:
            try:
                f.close()
            except OSError:
                pass  # closing is still done (the descriptor is released); the error is recorded

    def write(self, kind: str, record: dict) -> None:
        if self._closed:
            return  # a late record must not reopen (and truncate) a finished file
        name = _KIND_FILE[kind]
        if name in self._failed:
            return
        try:
            self._write(name, record)
        except OSError as exc:  # a full disk: never let it reach the run (and the vehicles' safety)
            self._lost(name, exc)

    def _write(self, name: str, record: dict) -> None:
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
        for name, f in list(self._files.items()):
            try:
                f.flush()
            except OSError as exc:
                self._lost(name, exc)

    def close(self) -> None:
        if self._closed:
            return  # reopening would truncate the files
        self._closed = True
        self._close_files()

    def _close_files(self) -> None:
        for name, f in list(self._files.items()):  # each one closed, whatever another's failure
            try:
                f.close()
            except OSError as exc:
                self._failed.add(name)
                if self.error is None:
                    self.error = f"writing {self.folder / f'{name}.{self.fmt}'} failed: {exc.strerror or exc}"
        self._files.clear()
        self._writers.clear()


# -- several formats at once: jsonl or csv files, and/or MCAP (hail.mcap_log, docs/gui.md) ----------------
def open_run_log(folder: str | Path, fmt: str | list[str] = "jsonl", states: bool = True):
    """The run log in ``run.log.format``: a ``RunLog`` of jsonl or csv files, an MCAP file
    (``hail.mcap_log.McapLog``), or both (``[jsonl, mcap]``) written as one."""
    formats = [fmt] if isinstance(fmt, str) else list(fmt)
    logs: list = []
    try:
        for f in formats:
            if f == "mcap":
                from .mcap_log import McapLog

                logs.append(McapLog(folder, states))
            else:
                logs.append(RunLog(folder, f, states))
    except BaseException:
        for log in logs:
            log.close()
        raise
    return logs[0] if len(logs) == 1 else RunLogs(logs)


class RunLogs:
    """Several run logs as one: each record to each; one's failure never stops another."""

    def __init__(self, logs: list):
        self.logs = logs

    @property
    def error(self) -> str | None:
        return next((log.error for log in self.logs if log.error), None)

    def scene(self, scene: dict) -> None:
        for log in self.logs:
            if hasattr(log, "scene"):
                log.scene(scene)

    def write(self, kind: str, record: dict) -> None:
        for log in self.logs:
            log.write(kind, record)

    def flush(self) -> None:
        for log in self.logs:
            log.flush()

    def close(self) -> None:
        for log in self.logs:
            log.close()
