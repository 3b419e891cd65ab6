"""What the page is shown, kept current, read by each connection as batches of what changed.

A source (the live run, or a replay) ``put``s event records in; each connection asks for
``batch_since(version)``. Vehicle states, each vehicle's last command and each recorded variable
keep only their newest value (a connection that falls behind gets the newest, never a backlog);
events and comms contacts are kept in a bounded window. Nothing here waits: putting never slows
the source.
"""

from __future__ import annotations

import asyncio
import json
import math
from collections import deque
from typing import Any

from ..runlog import _json_default, _state_row
from ..types import State

LOG_WINDOW = 500  # events and contacts kept for connections that read late


def dumps(obj: Any) -> str:
    return json.dumps(obj, default=_json_default, allow_nan=False)


def _clean(value: Any) -> Any:
    """JSON without NaN or infinity (the browser's JSON.parse refuses them)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def state_row(state: State | dict) -> dict:
    """The page's (and the run log's) row of one state."""
    return _clean(_state_row(state) if isinstance(state, State) else state)


class _Row(dict):
    """A state row made ready for the page (cleaned once)."""


class Feed:
    def __init__(self, now=None):
        self.version = 0
        self.t_s = 0.0  # the newest run time seen (or, with ``now``, the run's clock)
        self._now = now
        self.ended = False
        self._states: dict[str, tuple[int, Any]] = {}  # vehicle -> (version, State or row)
        self._commands: dict[str, tuple[int, dict]] = {}
        self._variables: dict[tuple, tuple[int, dict]] = {}  # (name, vehicle, tags) -> newest
        self._log: deque[tuple[int, str, dict]] = deque(maxlen=LOG_WINDOW)
        self._reset_version = 0  # a connection that last read before this clears its page
        self._changed: asyncio.Future | None = None
        self.extra: dict[str, Any] = {}  # sent with every batch (a replay's position and speed)

    def _bump(self) -> int:
        self.version += 1
        if self._changed is not None and not self._changed.done():
            self._changed.set_result(None)
        return self.version

    def put(self, kind: str, record: dict) -> None:
        if kind == "state":
            state = record.get("state", record)
            t = state.time_s if isinstance(state, State) else state.get("t")
            self._states[record["vehicle"]] = (self._bump(), state)
        else:
            record = dict(record)
            if record.get("t") is None:  # commands carry no time of their own: now, on the run's clock
                record["t"] = self._now() if self._now is not None else self.t_s
            t = record["t"]
            v = self._bump()
            if kind == "command":
                self._commands[record["vehicle"]] = (v, record)
            elif kind == "variable":
                tags = tuple(sorted((k, str(x)) for k, x in record.items() if k not in ("t", "vehicle", "name", "value")))
                self._variables[(record["name"], record.get("vehicle"), tags)] = (v, record)
            else:  # event, contact
                self._log.append((v, kind, record))
        if isinstance(t, (int, float)) and math.isfinite(t) and t > self.t_s:
            self.t_s = float(t)

    def reset(self, t_s: float = 0.0) -> None:
        """Forget everything (a replay seeks): connections clear their page at the next batch."""
        self._states.clear()
        self._commands.clear()
        self._variables.clear()
        self._log.clear()
        self.t_s = t_s
        self._reset_version = self._bump()

    def end(self) -> None:
        self.ended = True
        self._bump()

    def touch(self) -> None:
        """Something outside the records changed (replay play/pause): send a batch."""
        self._bump()

    async def wait_after(self, version: int) -> None:
        """Until there is something newer than ``version``."""
        while self.version <= version:
            if self._changed is None or self._changed.done():
                self._changed = asyncio.get_running_loop().create_future()
            await asyncio.shield(self._changed)

    def batch_since(self, version: int) -> tuple[int, dict]:
        """What changed after ``version``, and the version it brings the reader to."""
        if self._now is not None:
            self.t_s = self._now()
        batch: dict[str, Any] = {"type": "batch", "t": self.t_s}
        if version < self._reset_version:
            batch["reset"] = True
            version = self._reset_version  # what came after the reset is all there is
        states = []
        for vid, (v, state) in self._states.items():
            if v > version:
                if not isinstance(state, _Row):
                    state = _Row(state_row(state))
                    self._states[vid] = (v, state)  # built once, for every reader
                states.append(state)
        batch["states"] = states
        batch["commands"] = [_clean(r) for v, r in self._commands.values() if v > version]
        batch["variables"] = [_clean(r) for v, r in self._variables.values()
                              if v > version and isinstance(r.get("value"), (int, float, str, bool, type(None)))]
        batch["log"] = [{**_clean(r), "log_kind": k} for v, k, r in self._log if v > version]
        batch.update(self.extra)
        if self.ended:
            batch["ended"] = True
        return self.version, batch
