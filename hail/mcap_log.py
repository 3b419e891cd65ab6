"""The run log as MCAP (``run.log.format: mcap``): states, commands and their results, events and
recorded variables in Foxglove's well-known schemas (``hail.foxglove_out`` lists the topics), so the
Foxglove app opens a run with no set-up. One file, ``run.mcap``, in the run's log folder; the scene
(geofence, ground nodes) is its first message and its ``hail`` metadata record.

Like the other formats, a write never raises into the run: a failure stops the file and ``error``
says what was lost.
"""

from __future__ import annotations

import json
from pathlib import Path

from . import clock
from .errors import ConfigError

MCAP_FILE = "run.mcap"


class McapLog:
    def __init__(self, folder: str | Path, states: bool = True):
        import foxglove

        from .foxglove_out import FoxgloveChannels

        self.path = Path(folder) / MCAP_FILE
        self.log_states = states
        self.error: str | None = None
        self._closed = False
        self._ctx = foxglove.Context()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = foxglove.open_mcap(self.path, allow_overwrite=True, context=self._ctx)
        except Exception as exc:
            raise ConfigError("run.log.dir", f"cannot write the run log {str(self.path)[:200]!r}: {exc}",
                              str(folder), "a folder that can be created and written, or --no-log") from None
        self.channels = FoxgloveChannels(self._ctx)

    def scene(self, scene: dict) -> None:
        try:
            self.channels.scene(scene)
            self._writer.write_metadata("hail", {"scene": json.dumps(scene)})
        except Exception as exc:
            self._fail(exc)

    def flush(self) -> None:
        if not self._closed:
            try:
                self._writer.flush()
            except Exception as exc:
                self._fail(exc)

    def write(self, kind: str, record: dict) -> None:
        if self._closed or self.error is not None or (kind == "state" and not self.log_states):
            return
        try:
            now_s = record.get("t") if kind != "state" else None
            self.channels.write(kind, record, clock.now() if now_s is None and kind != "state" else now_s)
        except Exception as exc:  # never into the run
            self._fail(exc)

    def _fail(self, exc: Exception) -> None:
        if self.error is None:
            self.error = f"writing {self.path} failed: {exc}"

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.close()
        except Exception as exc:
            self._fail(exc)
