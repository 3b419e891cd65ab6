"""The offboard setpoint stream: what the vehicle is asked to do, renewed every tick.

A goto is a path follower (``path_follower``): every tick a velocity setpoint along the
line from where the vehicle is, so PX4's velocity loop flies the commanded speed, then a
position setpoint at the target once it is close. A velocity command is a constant
velocity setpoint; holding in offboard is a position setpoint where the vehicle was.
MAVSDK repeats the newest setpoint at 20 Hz by itself; this stream renews it at ``rate_hz``.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Awaitable, Callable

from hail.model import kinematics as kin
from hail import clock
from hail.types import Vec3

from .local_frame import LocalFrame
from .path_follower import PathFollower

log = logging.getLogger(__name__)


class Reference:
    """Where the vehicle should be, and how fast it should move, at each instant."""

    def __init__(self, motion: kin.Motion | None = None, velocity: Vec3 | None = None,
                 follower: PathFollower | None = None):
        self.motion = motion
        self.velocity = velocity
        self.follower = follower

    @classmethod
    def goto(cls, start: Vec3, start_velocity: Vec3, target: Vec3, speed_m_s: float,
             accel_m_s2: float | None) -> "Reference":
        return cls(follower=PathFollower(start, start_velocity, target, speed_m_s, accel_m_s2))

    @classmethod
    def hold_at(cls, t_s: float, position: Vec3) -> "Reference":
        return cls(motion=kin.plan_hold(t_s, position, Vec3()))

    @classmethod
    def constant_velocity(cls, velocity: Vec3) -> "Reference":
        return cls(velocity=velocity)


Send = Callable[..., Awaitable[None]]


class SetpointStream:
    """Sends the reference as offboard setpoints until stopped."""

    def __init__(self, offboard, local: LocalFrame, rate_hz: float, call_timeout_s: float,
                 yaw_ned_deg: Callable[[], float], position: Callable[[], Vec3]):
        self._offboard = offboard
        self._position = position  # the vehicle's latest estimate, local ENU
        self.local = local
        self.period_s = 1.0 / rate_hz
        self.call_timeout_s = call_timeout_s
        self._yaw = yaw_ned_deg
        self.reference: Reference | None = None
        self._task: asyncio.Task | None = None
        self.sent = self.failed = 0

    @property
    def running(self) -> bool:
        return self._task is not None and not self._task.done()

    async def send_now(self, reference: Reference) -> None:
        """Adopt ``reference`` and send its setpoint at once (errors are the caller's)."""
        self.reference = reference
        await clock.wait_for(self._send(reference, clock.now()), self.call_timeout_s)

    def start(self) -> None:
        if not self.running:
            self._task = asyncio.get_running_loop().create_task(self._run(), name="hail-mavsdk-setpoints")

    def cancel(self) -> asyncio.Task | None:
        """Stop sending from now on; returns the cancelled task (await it to know it has ended)."""
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
        return task

    async def stop(self) -> None:
        task = self.cancel()
        if task is not None:  # bounded: a send stuck in MAVSDK must not hold up a hold or a close
            done, _ = await asyncio.wait({task}, timeout=self.call_timeout_s)
            if not done:
                log.warning("setpoint stream still ending after %g s; left to finish", self.call_timeout_s)

    async def _run(self) -> None:
        next_s = clock.now()
        while True:
            next_s += self.period_s
            await clock.sleep_until(next_s)
            ref = self.reference
            if ref is None:
                continue
            try:
                await clock.wait_for(self._send(ref, clock.now()), self.call_timeout_s)
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # a lost setpoint is repeated by the next tick
                self.failed += 1
                log.debug("setpoint not sent: %s", exc)
            next_s = max(next_s, clock.now())  # after a slow call, do not burst to catch up

    async def _send(self, ref: Reference, t_s: float) -> None:
        from mavsdk.asyncio.plugins.offboard import VelocityNedYaw

        yaw = self._yaw()
        if ref.follower is not None:
            v = ref.follower.velocity(t_s, self._position())
            if v is None:  # captured: hold the target
                await self._position_velocity(ref.follower.target, Vec3(), yaw)
            else:
                await self._offboard.set_velocity_ned(VelocityNedYaw(v.y, v.x, -v.z, yaw))
        elif ref.motion is not None:
            await self._position_velocity(*ref.motion.state_at(t_s), yaw)
        else:
            v = ref.velocity
            await self._offboard.set_velocity_ned(VelocityNedYaw(v.y, v.x, -v.z, yaw))
        self.sent += 1

    async def _position_velocity(self, p: Vec3, v: Vec3, yaw: float) -> None:
        from mavsdk.asyncio.plugins.offboard import PositionNedYaw, VelocityNedYaw

        n, e, d = self.local.to_ned(p)
        await self._offboard.set_position_velocity_ned(PositionNedYaw(n, e, d, yaw),
                                                      VelocityNedYaw(v.y, v.x, -v.z, yaw))
