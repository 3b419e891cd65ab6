"""The run in Foxglove's well-known schemas, on channels of one ``foxglove.Context``: written to an
MCAP file (``hail.mcap_log``) or served live to the Foxglove app (``FoxgloveLive``, the SDK's own
WebSocket server, ``hail run --foxglove``).

Topics (positions in the local ENU frame ``local``, metres; x east, y north, z up):

- ``/scene`` (``foxglove.SceneUpdate``): the geofence, the ground nodes, and each vehicle as an arrow
  along its heading with its name;
- ``/vehicles/<id>/pose`` (``foxglove.PoseInFrame``), ``/vehicles/<id>/fix`` (``foxglove.LocationFix``,
  altitude AMSL as the SDK reports it everywhere), ``/vehicles/<id>/state`` (JSON: the run log's row);
- ``/commands`` and ``/contacts`` (JSON), ``/variables/<name>`` (JSON: t, vehicle, value);
- ``/log`` (``foxglove.Log``): events, and every refused command with its reason.

Times are the run's clock placed at the wall time the run began (a simulated run's 900 s take 900 s
of the timeline whatever the wall took).
"""

from __future__ import annotations

import asyncio
import json
import math
import sys
import time
from typing import Any, TextIO

from .errors import ConfigError
from .runlog import _json_default, _state_row
from .types import State

try:
    import foxglove
    from foxglove import channels as fc
    from foxglove import messages as fm
except ImportError as exc:  # pragma: no cover - the extra is missing
    raise ConfigError("run.log.format", f"MCAP logs and --foxglove need the gui extra ({exc.name} is missing)",
                      None, "pip install 'hail-sdk[gui]'") from None

FRAME = "local"
_JSON_SCHEMA = {"type": "object"}
_COLORS = [(0.12, 0.47, 0.71), (0.84, 0.15, 0.16), (0.17, 0.63, 0.17), (0.58, 0.40, 0.74), (1.0, 0.5, 0.05)]


def _clean(value: Any) -> Any:
    """JSON without NaN or infinity."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


_WGS84_A_M = 6378137.0
_WGS84_E2 = 6.69437999014e-3  # first eccentricity squared


class _FastGeodetic:
    """``Frame.to_geodetic`` in plain floats (pymap3d's numpy path costs half a millisecond a point, and
    an MCAP log converts every state): ENU to ECEF about the origin, then ECEF to geodetic by iterating
    the latitude (millimetre agreement with pymap3d within hundreds of kilometres)."""

    def __init__(self, frame):
        o, self.n_m = frame.origin, frame.geoid_separation_m
        lat, lon = math.radians(o.lat_deg), math.radians(o.lon_deg)
        self.sl, self.cl, self.so, self.co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        self.x0, self.y0, self.z0 = self._ecef(lat, lon, o.alt_m + self.n_m)

    @staticmethod
    def _ecef(lat: float, lon: float, h: float) -> tuple[float, float, float]:
        n = _WGS84_A_M / math.sqrt(1 - _WGS84_E2 * math.sin(lat) ** 2)
        return ((n + h) * math.cos(lat) * math.cos(lon), (n + h) * math.cos(lat) * math.sin(lon),
                (n * (1 - _WGS84_E2) + h) * math.sin(lat))

    def __call__(self, e: float, n: float, u: float) -> tuple[float, float, float]:
        sl, cl, so, co = self.sl, self.cl, self.so, self.co
        x = self.x0 - so * e - sl * co * n + cl * co * u
        y = self.y0 + co * e - sl * so * n + cl * so * u
        z = self.z0 + cl * n + sl * u
        p = math.hypot(x, y)
        lat = math.atan2(z, p * (1 - _WGS84_E2))
        for _ in range(5):
            nn = _WGS84_A_M / math.sqrt(1 - _WGS84_E2 * math.sin(lat) ** 2)
            h = p / math.cos(lat) - nn
            lat = math.atan2(z, p * (1 - _WGS84_E2 * nn / (nn + h)))
        nn = _WGS84_A_M / math.sqrt(1 - _WGS84_E2 * math.sin(lat) ** 2)
        h = p / math.cos(lat) - nn
        return math.degrees(lat), math.degrees(math.atan2(y, x)), h - self.n_m


def _quat_yaw(yaw_deg: float) -> "fm.Quaternion":
    half = math.radians(yaw_deg) / 2
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))


class FoxgloveChannels:
    """Turns the run's event records into Foxglove messages on ``context``'s channels."""

    def __init__(self, context: "foxglove.Context", epoch_ns: int | None = None):
        self.ctx = context
        self.epoch_ns = time.time_ns() if epoch_ns is None else epoch_ns
        self.scene_ch = fc.SceneUpdateChannel("/scene", context=context)
        self.log_ch = fc.LogChannel("/log", context=context)
        self._json: dict[str, foxglove.Channel] = {}
        self._pose: dict[str, fc.PoseInFrameChannel] = {}
        self._fix: dict[str, fc.LocationFixChannel] = {}
        self._colors: dict[str, tuple] = {}
        self._geodetic: tuple | None = None  # (frame, its converter)
        self.counts: dict[str, int] = {}

    # -- time --------------------------------------------------------------------------------
    def _ns(self, t_s: float | None) -> int:
        return self.epoch_ns + int(round((t_s or 0.0) * 1e9))

    def _stamp(self, t_s: float | None) -> "fm.Timestamp":
        ns = self._ns(t_s)
        return fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)

    def _json_channel(self, topic: str, schema_name: str) -> "foxglove.Channel":
        ch = self._json.get(topic)
        if ch is None:
            schema = foxglove.Schema(name=schema_name, encoding="jsonschema", data=json.dumps(_JSON_SCHEMA).encode())
            ch = self._json[topic] = foxglove.Channel(topic, schema=schema, message_encoding="json", context=self.ctx)
        return ch

    def _count(self, topic: str) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1

    # -- the scene ---------------------------------------------------------------------------
    def scene(self, scene: dict, t_s: float = 0.0) -> None:
        """The fixed part of the map: the geofence and the ground nodes (they never expire)."""
        stamp, entities = self._stamp(t_s), []
        fence = scene.get("geofence")
        if fence:
            pts = [fm.Point3(x=float(x), y=float(y), z=0.0) for x, y in fence["polygon"]]
            entities.append(fm.SceneEntity(
                timestamp=stamp, frame_id=FRAME, id="geofence", lines=[fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineLoop, thickness=0.05, points=pts,
                    color=fm.Color(r=0.88, g=0.19, b=0.19, a=1.0))]))
        for node in scene.get("ground_nodes", ()):
            x, y, z = node["position"]
            pose = fm.Pose(position=fm.Vector3(x=x, y=y, z=z), orientation=fm.Quaternion(x=0, y=0, z=0, w=1))
            entities.append(fm.SceneEntity(
                timestamp=stamp, frame_id=FRAME, id=f"node/{node['id']}",
                cubes=[fm.CubePrimitive(pose=pose, size=fm.Vector3(x=0.2, y=0.2, z=0.2),
                                        color=fm.Color(r=0.3, g=0.3, b=0.35, a=1.0))],
                texts=[fm.TextPrimitive(pose=pose, billboard=True, font_size=14, scale_invariant=True,
                                        color=fm.Color(r=0.1, g=0.1, b=0.1, a=1.0), text=node["id"])]))
        if entities:
            self.scene_ch.log(fm.SceneUpdate(entities=entities), log_time=self._ns(t_s))
            self._count("/scene")

    # -- the records -------------------------------------------------------------------------
    def write(self, kind: str, record: dict, now_s: float | None = None) -> None:
        if kind == "state":
            self.state(record["state"])
            return
        record = _clean(json.loads(json.dumps(record, default=_json_default)))
        t = record.get("t")
        if t is None:
            t = record["t"] = now_s
        if kind == "command":
            self._json_channel("/commands", "hail.Command").log(record, log_time=self._ns(t))
            self._count("/commands")
            if not record.get("accepted"):
                self._log(t, fm.LogLevel.Warning, f"{record.get('vehicle')}: {record.get('path')} "
                          f"{record.get('command')} refused: {record.get('reason')}: {record.get('detail')}")
        elif kind == "event":
            self._log(t, fm.LogLevel.Info, f"{record.get('vehicle') or ''} {record.get('event')}"
                      + (f": {record['detail']}" if record.get("detail") else ""))
        elif kind == "variable":
            topic = f"/variables/{record['name']}"
            self._json_channel(topic, "hail.Variable").log(record, log_time=self._ns(t))
            self._count(topic)
        elif kind == "contact":
            self._json_channel("/contacts", "hail.Contact").log(record, log_time=self._ns(t))
            self._count("/contacts")

    def _log(self, t: float | None, level, message: str) -> None:
        self.log_ch.log(fm.Log(timestamp=self._stamp(t), level=level, message=message, name="hail"),
                        log_time=self._ns(t))
        self._count("/log")

    def state(self, s: State) -> None:
        vid, t = s.vehicle_id, s.time_s
        if not s.position.is_finite():
            return  # no position yet
        ns, stamp = self._ns(t), self._stamp(t)
        if vid not in self._pose:
            self._pose[vid] = fc.PoseInFrameChannel(f"/vehicles/{vid}/pose", context=self.ctx)
            self._fix[vid] = fc.LocationFixChannel(f"/vehicles/{vid}/fix", context=self.ctx)
            self._colors[vid] = _COLORS[len(self._colors) % len(_COLORS)]
        p = s.position
        pose = fm.Pose(position=fm.Vector3(x=p.x, y=p.y, z=p.z), orientation=_quat_yaw(s.yaw_deg))
        self._pose[vid].log(fm.PoseInFrame(timestamp=stamp, frame_id=FRAME, pose=pose), log_time=ns)
        self._count(f"/vehicles/{vid}/pose")
        frame = getattr(s, "_frame", None)
        if frame is not None:
            if self._geodetic is None or self._geodetic[0] is not frame:
                self._geodetic = (frame, _FastGeodetic(frame))
            lat, lon, alt = self._geodetic[1](p.x, p.y, p.z)
            self._fix[vid].log(fm.LocationFix(timestamp=stamp, frame_id=vid, latitude=lat, longitude=lon,
                                              altitude=alt), log_time=ns)
            self._count(f"/vehicles/{vid}/fix")
        topic = f"/vehicles/{vid}/state"
        self._json_channel(topic, "hail.State").log(_clean(_state_row(s)), log_time=ns)  # plain values already
        self._count(topic)
        r, gr, b = self._colors[vid]
        color = fm.Color(r=r, g=gr, b=b, a=1.0 if s.autonomy else 0.5)
        self.scene_ch.log(fm.SceneUpdate(entities=[fm.SceneEntity(
            timestamp=stamp, frame_id=FRAME, id=f"vehicle/{vid}",
            arrows=[fm.ArrowPrimitive(pose=pose, shaft_length=0.3, shaft_diameter=0.06, head_length=0.15,
                                      head_diameter=0.15, color=color)],
            texts=[fm.TextPrimitive(pose=pose, billboard=True, font_size=14, scale_invariant=True, color=color,
                                    text=vid + ("" if s.autonomy else " (manual)"))])]), log_time=ns)
        self._count("/scene")


class FoxgloveLive:
    """``hail run --foxglove``: the run served to the Foxglove app through the SDK's WebSocket server,
    attached to the run like the terminal console (its tasks end, and the server stops, at detach).
    It follows a bounded, coalescing subscription and samples each vehicle at ``SAMPLE_HZ``: the run
    never waits for the app."""

    SAMPLE_HZ = 10.0

    def __init__(self, run, *, port: int = 8765, host: str = "127.0.0.1", rate: float | None = None,
                 out: TextIO | None = None):
        from .gui.scene import scene_of

        self.run, self.port, self.host, self.rate = run, port, host, rate
        self.out = out or sys.stderr
        self.ctx = foxglove.Context()
        self.channels = FoxgloveChannels(self.ctx)
        self._scene = scene_of(run)
        self._server = None
        self._tasks: list[asyncio.Task] = []
        self._sub = None
        self.stop_requested = False

    def announce(self) -> None:
        self.out.write(f"hail: Foxglove: open ws://{self.host}:{self.port} in the Foxglove app "
                       "(Open connection > Foxglove WebSocket)\n")
        self.out.flush()

    def attach(self, swarm, cfg, stop=None) -> None:
        try:
            self._server = foxglove.start_server(name="hail", host=self.host, port=self.port, context=self.ctx)
        except Exception as exc:  # the SDK's own error for a taken port
            raise ConfigError("--foxglove-port", f"cannot start the Foxglove server: {exc}", self.port,
                              "a free port") from None
        self.channels.scene(self._scene)
        self._sub = self.run.events.subscribe(maxlen=4096, coalesce_states=True)
        loop = asyncio.get_running_loop()
        self._tasks = [loop.create_task(self._follow(), name="hail-foxglove-feed"),
                       loop.create_task(self._sample(swarm), name="hail-foxglove-sampler")]

    async def _follow(self) -> None:
        from . import clock

        async for event in self._sub:
            self.channels.write(event.kind, event.record, clock.now())

    async def _sample(self, swarm) -> None:
        period_s = (self.rate or 1.0) / self.SAMPLE_HZ
        while True:
            for v in swarm:
                if v.telemetry is not None:
                    self.channels.state(v.state)
            await asyncio.sleep(period_s)

    async def detach(self) -> None:
        if self._sub is not None:
            self._sub.close()
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        if self._server is not None:
            self._server.stop()
            self._server = None
