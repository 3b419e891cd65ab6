"""The recorder: series kept per variable, and records sent to its sink only while someone follows it.
(Async tests: the recorder stamps records with the running loop's clock.)"""

from __future__ import annotations

from hail.events import EventStream
from hail.recorder import Recorder


async def test_series_are_kept_per_variable_and_vehicle():
    rec = Recorder()
    rec.record("speed", 1.5, "f1")
    rec.record("speed", 2.0, "f2")
    rec.record("level", 0.25)
    assert rec.series("speed") == [(0.0, 1.5), (0.0, 2.0)] and rec.series("speed", "f2") == [(0.0, 2.0)]
    assert rec.names == ["level", "speed"]


async def test_a_plain_sink_gets_every_record():
    got = []
    rec = Recorder(lambda kind, record: got.append((kind, record)), keep=False)
    rec.record("pheromone", 0.5, "f1", user="u2")
    assert got == [("variable", {"t": 0.0, "vehicle": "f1", "name": "pheromone", "value": 0.5, "user": "u2"})]
    assert rec.series("pheromone") == []


async def test_an_event_stream_gets_records_only_while_followed():
    """A record nobody follows is not built; one a listener follows arrives as before."""
    stream = EventStream()
    rec = Recorder(stream)
    rec.record("speed", 1.0, "f1")  # nobody listens: nothing to deliver
    got = []
    stop = stream.listen(lambda kind, record: got.append((kind, record)))
    rec.record("speed", 2.0, "f1", lap=3)
    stop()
    rec.record("speed", 3.0, "f1")
    assert got == [("variable", {"t": 0.0, "vehicle": "f1", "name": "speed", "value": 2.0, "lap": 3})]
    assert rec.series("speed") == [(0.0, 1.0), (0.0, 2.0), (0.0, 3.0)]
