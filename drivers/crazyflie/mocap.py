"""Motion capture as the Crazyflies' position source: frames in, external poses out.

One source per run and system (``RunContext.shared``), shared by the vehicles that use it; each
vehicle takes the rigid body named like it (``body``, default the vehicle id), turns it into the
run's local ENU frame with the configured ``transform`` (a rotation about z, then an offset), and
sends it to its Crazyflie as an external pose (``cf.extpos``) with every frame, at the mocap rate.

Systems: those of Bitcraze's ``motioncapture`` package (optitrack, vicon, qualisys, nokov, vrpn,
motionanalysis, fzmotion; ``pip install 'hail-sdk[mocap]'``), imported only when used; and
``emulated``, the JSON datagrams the Crazyflie emulator streams (``--mocap-port``):
``{"t": s, "bodies": {"cf1": [x, y, z, qx, qy, qz, qw], ...}}``.
"""

from __future__ import annotations

import asyncio
import importlib
import json
import logging
import math
import threading
from typing import Callable, Literal

from pydantic import BaseModel, ConfigDict, Field

from hail import clock
from hail.errors import DriverError, LinkError
from hail.types import Vec3

log = logging.getLogger(__name__)

SYSTEMS = ("optitrack", "optitrack_closed_source", "vicon", "qualisys", "nokov", "vrpn", "motionanalysis",
           "fzmotion", "emulated")
Quat = tuple[float, float, float, float]  # x, y, z, w
# (time_s, position in the run frame, orientation in the run frame or None)
Pose = tuple[float, Vec3, Quat | None]


class Transform(BaseModel):
    """Mocap frame -> run frame: rotate by ``yaw_deg`` about z (counter-clockwise), then add ``offset_m``."""

    model_config = ConfigDict(extra="forbid")

    yaw_deg: float = 0.0
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def position(self, p) -> Vec3:
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        ox, oy, oz = self.offset_m
        return Vec3(c * p[0] - s * p[1] + ox, s * p[0] + c * p[1] + oy, p[2] + oz)

    def orientation(self, q: Quat) -> Quat:
        """The rotation about z composed before the body's own: q_run = q_z(yaw) * q_mocap."""
        half = math.radians(self.yaw_deg) / 2
        zw, zz = math.cos(half), math.sin(half)
        x, y, z, w = q
        return (zw * x - zz * y, zw * y + zz * x, zw * z + zz * w, zw * w - zz * z)


class MocapOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")

    system: Literal[SYSTEMS]  # type: ignore[valid-type]
    host: str = "127.0.0.1"  # the mocap server (emulated: the address to listen on)
    port: int | None = Field(None, gt=0, le=65535)  # emulated: the UDP port the emulator streams to
    body: str | None = None  # the rigid body of this vehicle (default: the vehicle id)
    transform: Transform = Transform()
    orientation: bool = True  # send the pose (position and attitude); False: the position only
    timeout_s: float = Field(0.5, gt=0)  # no frame of the body for this long: position unknown

    def key(self) -> tuple:
        return ("crazyflie-mocap", self.system, self.host, self.port)


class MocapSource:
    """A run-wide motion-capture feed: ``subscribe(body, callback)``; ``callback(t_s, position, quat)``
    runs on the loop's thread, positions and quaternions in the mocap's own frame."""

    def __init__(self, options: MocapOptions):
        self.options = options
        self._subscribers: dict[str, list[Callable]] = {}
        self._starting: asyncio.Task | None = None
        self.frames = 0

    def subscribe(self, body: str, callback: Callable[[float, tuple, Quat], None]) -> Callable[[], None]:
        self._subscribers.setdefault(body, []).append(callback)

        def unsubscribe():
            callbacks = self._subscribers.get(body, [])
            if callback in callbacks:
                callbacks.remove(callback)
        return unsubscribe

    def deliver(self, bodies: dict[str, tuple[tuple, Quat]]) -> None:
        self.frames += 1
        now_s = clock.now()
        for name, (position, quat) in bodies.items():
            for callback in list(self._subscribers.get(name, ())):
                callback(now_s, position, quat)

    async def start(self) -> None:
        """Open the feed once; later callers wait for the same opening."""
        if self._starting is None:
            self._starting = asyncio.ensure_future(self._open())
        await asyncio.shield(self._starting)

    async def _open(self) -> None:
        raise NotImplementedError

    async def aclose(self) -> None:
        pass


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, source: "EmulatedMocap"):
        self.source = source
        self.closed = asyncio.get_running_loop().create_future()

    def connection_lost(self, exc) -> None:
        if not self.closed.done():
            self.closed.set_result(None)

    def datagram_received(self, data: bytes, addr) -> None:
        self.source.on_datagram(data)


class EmulatedMocap(MocapSource):
    """The emulator's motion capture: JSON frames over UDP on ``host:port``."""

    def __init__(self, options: MocapOptions):
        if options.port is None:
            raise DriverError("mocap: the emulated system needs a port (the emulator's --mocap-port)")
        super().__init__(options)
        self._transport: asyncio.DatagramTransport | None = None
        self._protocol: _Datagrams | None = None
        self.bad = 0

    async def _open(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            self._transport, self._protocol = await loop.create_datagram_endpoint(
                lambda: _Datagrams(self), local_addr=(self.options.host, self.options.port))
        except OSError as exc:
            raise LinkError(f"mocap: cannot listen on udp {self.options.host}:{self.options.port}: {exc}") from exc

    def on_datagram(self, data: bytes) -> None:
        try:
            frame = json.loads(data.decode("utf-8"))
            bodies = {name: ((v[0], v[1], v[2]), (v[3], v[4], v[5], v[6]))
                      for name, v in frame["bodies"].items()}
        except (ValueError, KeyError, TypeError, IndexError, AttributeError):
            self.bad += 1
            return
        self.deliver(bodies)

    async def aclose(self) -> None:
        transport, self._transport = self._transport, None
        if transport is not None:
            transport.close()
            await self._protocol.closed  # the socket is closed on the next loop turn: the port is free after


class MotionCaptureSource(MocapSource):
    """A real system through Bitcraze's ``motioncapture`` package, read on a thread of its own."""

    def __init__(self, options: MocapOptions):
        super().__init__(options)
        try:
            self._mc_module = importlib.import_module("motioncapture")
        except ImportError as exc:
            raise DriverError(f"mocap system '{options.system}' needs the motioncapture package: "
                              "pip install 'hail-sdk[mocap]' (or pip install motioncapture)") from exc
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None

    async def _open(self) -> None:
        self._loop = asyncio.get_running_loop()
        opened = self._loop.create_future()
        self._thread = threading.Thread(target=self._run, args=(opened,), name="hail-mocap", daemon=True)
        self._thread.start()
        await opened

    def _run(self, opened: asyncio.Future) -> None:
        loop = self._loop
        try:
            mc = self._mc_module.connect(self.options.system, {"hostname": self.options.host})
        except Exception as exc:  # the package raises RuntimeError for an unreachable server
            err = LinkError(f"mocap: cannot connect to {self.options.system} at {self.options.host}: {exc}")
            loop.call_soon_threadsafe(lambda: opened.done() or opened.set_exception(err))
            return
        loop.call_soon_threadsafe(lambda: opened.done() or opened.set_result(None))
        while not self._stop.is_set():
            try:
                mc.waitForNextFrame()
                bodies = {}
                for name, body in mc.rigidBodies.items():
                    p, q = body.position, body.rotation
                    bodies[name] = ((float(p[0]), float(p[1]), float(p[2])), (q.x, q.y, q.z, q.w))
            except Exception as exc:
                log.warning("mocap: %s", exc)
                continue
            try:
                loop.call_soon_threadsafe(self.deliver, bodies)
            except RuntimeError:
                return  # the loop closed

    async def aclose(self) -> None:
        self._stop.set()  # the thread ends after its next frame (waitForNextFrame cannot be interrupted)


def make_source(options: MocapOptions) -> MocapSource:
    return EmulatedMocap(options) if options.system == "emulated" else MotionCaptureSource(options)


class ExtposSender:
    """One vehicle's share of the mocap feed: its body, in the run frame, sent to its Crazyflie."""

    def __init__(self, source: MocapSource, options: MocapOptions, body: str,
                 send: Callable[[Vec3, Quat | None], None]):
        self.source = source
        self.options = options
        self.body = body
        self._send = send
        self.last_s = -math.inf
        self.last: Pose | None = None
        self.sent = 0
        self._unsubscribe: Callable[[], None] | None = None

    def start(self) -> None:
        self._unsubscribe = self.source.subscribe(self.body, self._on_pose)

    def stop(self) -> None:
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None

    def fresh(self) -> bool:
        return clock.now() - self.last_s <= self.options.timeout_s

    def _on_pose(self, t_s: float, position: tuple, quat: Quat) -> None:
        p = self.options.transform.position(position)
        if not p.is_finite():
            return  # a body the system lost this frame
        q = self.options.transform.orientation(quat) if self.options.orientation else None
        if q is not None and not all(math.isfinite(c) for c in q):
            q = None
        self.last_s, self.last = t_s, (t_s, p, q)
        self.sent += 1
        self._send(p, q)
