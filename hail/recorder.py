"""The recorder: an algorithm logs its own time-stamped variables through it
(the paper recorded requested speeds and pheromone levels)."""

from __future__ import annotations

from collections import defaultdict
from typing import Any, Callable

from . import clock


class Recorder:
    def __init__(self, sink: Callable[[str, dict], None] | None = None, keep: bool = True):
        self._sink = sink
        # an event stream says whether anyone follows it: then a record nobody would see is not built
        self._sink_wanted = getattr(sink, "listening", lambda: sink is not None)
        self._keep = keep
        self._series: dict[str, list[tuple[float, str | None, Any]]] = defaultdict(list)

    def record(self, name: str, value: Any, vehicle: str | None = None, **tags: Any) -> None:
        """Log ``value`` of variable ``name`` at the current run time."""
        t = clock.now()
        if self._keep:
            self._series[name].append((t, vehicle, value))
        if self._sink is not None and self._sink_wanted():
            self._sink("variable", {"t": t, "vehicle": vehicle, "name": name, "value": value, **tags})

    def series(self, name: str, vehicle: str | None = None) -> list[tuple[float, Any]]:
        """``[(t_s, value), ...]`` of one variable, optionally for one vehicle."""
        return [(t, v) for t, veh, v in self._series.get(name, ()) if vehicle is None or veh == vehicle]

    @property
    def names(self) -> list[str]:
        return sorted(self._series)
