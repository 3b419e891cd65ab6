"""An emulated motion-capture system: every vehicle's true pose, streamed as JSON over UDP.

One datagram per frame to 127.0.0.1:PORT, UTF-8 JSON::

    {"t": <seconds of the emulator's clock>, "bodies": {"cf1": [x, y, z, qx, qy, qz, qw], ...}}

in the mocap's own frame, which is the emulator's local ENU (x east, y north, z up, metres).
Frames go out at ``rate_hz`` whether or not anybody listens.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable, Sequence

from hail.types import Vec3

from .link import LOOPBACK
from .localization import quaternion_from_yaw
from .timers import Periodic

Pose = Callable[[float], tuple[Vec3, float]]  # t -> (position, yaw rad)


class _Sender(asyncio.DatagramProtocol):
    def error_received(self, exc) -> None:  # nobody listening yet
        pass


def frame(t_s: float, bodies: Sequence[tuple[str, Vec3, float]]) -> bytes:
    out = {}
    for name, p, yaw in bodies:
        qx, qy, qz, qw = quaternion_from_yaw(yaw)
        out[name] = [round(p.x, 6), round(p.y, 6), round(p.z, 6), round(qx, 6), round(qy, 6), round(qz, 6),
                     round(qw, 6)]
    return json.dumps({"t": round(t_s, 6), "bodies": out}, separators=(",", ":")).encode("utf-8")


class MocapStream:
    def __init__(self, port: int, rate_hz: float, bodies: Sequence[tuple[str, Pose]], clock: Callable[[], float]):
        self.port = port
        self.rate_hz = rate_hz
        self.bodies = list(bodies)
        self.clock = clock
        self.frames = 0
        self._transport: asyncio.DatagramTransport | None = None
        self._timer: Periodic | None = None

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(_Sender, local_addr=(LOOPBACK, 0))
        self._timer = Periodic(self._send, 1.0 / self.rate_hz)

    def _send(self) -> None:
        if self._transport is None:
            return
        t = self.clock()
        poses = [(name, *pose(t)) for name, pose in self.bodies]
        self._transport.sendto(frame(t, poses), (LOOPBACK, self.port))
        self.frames += 1

    def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
        if self._transport is not None:
            self._transport.close()
            self._transport = None
