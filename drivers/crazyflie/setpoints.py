"""The stream of world-frame velocity setpoints a velocity command needs.

The firmware's commander drops a low-level setpoint after 500 ms without a newer one (it levels
out, then stops the motors), so a velocity is sent again at a steady rate for as long as it holds.
Each send is handed to the vehicle's cflib worker without waiting; a send still queued there when
the next is due is not doubled (the worker never falls behind by more than one).
"""

from __future__ import annotations

import asyncio
from concurrent.futures import Future

from hail.types import Vec3


class VelocityStream:
    def __init__(self, worker_submit, commander, rate_hz: float):
        self._submit = worker_submit  # executor.submit of the vehicle's cflib worker
        self._commander = commander  # cflib Commander
        self.period_s = 1.0 / rate_hz
        self.velocity = Vec3()
        self._task: asyncio.Task | None = None
        self._last: Future | None = None
        self.sent = 0

    @property
    def running(self) -> bool:
        return self._task is not None

    def send_now(self) -> Future:
        v = self.velocity
        self._last = self._submit(self._commander.send_velocity_world_setpoint, v.x, v.y, v.z, 0.0)
        self.sent += 1
        return self._last

    def start(self) -> None:
        if self._task is None:
            self._task = asyncio.get_running_loop().create_task(self._run(), name="hail-cf-setpoints")

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        next_s = loop.time() + self.period_s
        while True:
            await asyncio.sleep(max(0.0, next_s - loop.time()))
            next_s += self.period_s
            if loop.time() > next_s:  # the loop was busy: keep the rate, do not burst
                next_s = loop.time() + self.period_s
            if self._last is None or self._last.done():
                self.send_now()

    async def stop(self) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
