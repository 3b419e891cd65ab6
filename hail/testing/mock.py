"""``MockDriver``: a driver that records every command reaching it and can be
scripted to reject, lag, drop the link or fail. It runs on virtual time.

Motion is deliberately simple (straight lines at the commanded speed, instant
speed changes) and telemetry is periodic, so tests exercise the agent's
staleness watchdog, unlike the simulator, which computes exact state on demand.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field

from .. import clock
from ..driver import CAPABILITIES, Driver, RunContext, VehicleSpec
from ..errors import CommandRejected, LinkError, Reason
from ..types import Telemetry, Vec3


# Checked names: a misspelt one (``unsupported: [set_velocity]``, ``reject: {velocity: ...}``)
# would otherwise script nothing, and a test would pass for the wrong reason.
CommandName = Literal["arm", "takeoff", "land", "goto", "set_velocity", "hold"]
CapabilityName = Literal["arm", "takeoff", "land", "goto", "velocity", "hold"]  # == CAPABILITIES


class MockOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")
    telemetry_period_s: float = Field(default=0.5, gt=0)
    lag_s: float = Field(default=0.0, ge=0)  # every command is acknowledged this late
    climb_rate_m_s: float = Field(default=2.0, gt=0)
    reject: dict[CommandName, str] = {}  # command name -> the vehicle's refusal text
    fail: list[CommandName] = []  # commands that raise a RuntimeError (a driver bug)
    unsupported: list[CapabilityName] = []  # capabilities to withhold
    drop_link_at_s: float | None = None  # the link goes silent at this run time
    position_known: bool = True


@dataclass(frozen=True)
class Call:
    time_s: float
    command: str
    args: tuple = ()


@dataclass
class _Leg:
    """Straight-line motion from ``p0`` at ``t0`` with velocity ``v`` until ``t1``."""

    t0: float
    p0: Vec3
    v: Vec3 = Vec3()
    t1: float = float("inf")

    def at(self, t: float) -> Vec3:
        dt = min(t, self.t1) - self.t0
        return self.p0 + self.v.scale(max(0.0, dt))


class MockDriver(Driver):
    name: ClassVar[str] = "mock"
    virtual: ClassVar[bool] = True
    summary: ClassVar[str] = "test double: records commands; scripted rejections, lag, link loss, failures"
    Options: ClassVar[type] = MockOptions

    def __init__(self, spec: VehicleSpec, context: RunContext | None = None):
        super().__init__(spec, context or RunContext(frame=None))
        o = self.parse_options(spec.options)
        self.options = o
        self.capabilities = frozenset(CAPABILITIES) - set(o.unsupported)
        self.lag_s = o.lag_s
        self.reject: dict[str, str] = dict(o.reject)
        self.fail: set[str] = set(o.fail)
        self.calls: list[Call] = []
        self.link_up = True
        self._armed = False
        self._in_air = False
        self._target: Vec3 | None = None
        self._mode = "IDLE"
        self._leg = _Leg(0.0, Vec3(*(spec.start or (0.0, 0.0, 0.0))))
        self._queue: asyncio.Queue | None = None
        self._tasks: list[asyncio.Task] = []
        self._arrival: asyncio.TimerHandle | None = None
        self._closed = False

    @classmethod
    def create(cls, vehicle_id: str = "mock1", start=(0.0, 0.0, 0.0), **options: Any) -> "MockDriver":
        return cls(VehicleSpec(vehicle_id, "mock", start=Vec3(*start), options=options))

    # -- scripting -------------------------------------------------------------
    def drop_link(self) -> None:
        """Telemetry stops and every command fails with ``LinkError``."""
        self.link_up = False

    def restore_link(self) -> None:
        self.link_up = True

    def commands(self, name: str | None = None) -> list[Call]:
        return [c for c in self.calls if name is None or c.command == name]

    # -- contract ----------------------------------------------------------------
    async def connect(self, timeout_s: float = 10.0) -> None:
        loop = asyncio.get_running_loop()
        self._queue = asyncio.Queue()
        self._leg = _Leg(clock.now(), self._leg.p0)
        self._tasks.append(loop.create_task(self._periodic()))
        if self.options.drop_link_at_s is not None:
            loop.call_later(max(0.0, self.options.drop_link_at_s - clock.now()), self.drop_link)
        self._emit()

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for t in self._tasks:
            t.cancel()
        if self._arrival is not None:
            self._arrival.cancel()
        if self._queue is not None:
            self._queue.put_nowait(None)

    async def telemetry(self):
        if self._queue is None:
            raise LinkError("mock: telemetry() before connect()")
        while True:
            tel = await self._queue.get()
            if tel is None:
                return
            yield tel

    def _snapshot(self) -> Telemetry:
        t = clock.now()
        moving = self._leg.t1 > t and self._leg.v.norm() > 0
        return Telemetry(
            time_s=t, position=self._leg.at(t), velocity=self._leg.v if moving else Vec3(), armed=self._armed,
            in_air=self._in_air, connected=True, position_known=self.options.position_known,
            battery_fraction=1.0, mode=self._mode, target=self._target,
        )

    def _emit(self) -> None:
        if self.link_up and self._queue is not None and not self._closed:
            self._queue.put_nowait(self._snapshot())

    async def _periodic(self) -> None:
        while True:
            await asyncio.sleep(self.options.telemetry_period_s)
            self._emit()

    async def _command(self, command: str, *args) -> None:
        self.calls.append(Call(clock.now(), command, args))
        if self.lag_s:
            await asyncio.sleep(self.lag_s)
        if not self.link_up:
            raise LinkError(f"mock: link down during {command}")
        if command in self.fail:
            raise RuntimeError(f"mock: scripted failure in {command}")
        if command in self.reject:
            raise CommandRejected(Reason.VEHICLE_REJECTED, self.reject[command], command)
        capability = "velocity" if command == "set_velocity" else command
        if capability not in self.capabilities:
            raise CommandRejected(Reason.UNSUPPORTED, f"mock cannot {capability}", command)

    def _move(self, target: Vec3, speed: float, mode: str, then_mode: str = "HOLD") -> None:
        t = clock.now()
        here = self._leg.at(t)
        dist = here.dist(target)
        duration = dist / speed if speed > 0 else 0.0
        v = (target - here).scale(1.0 / duration) if duration > 0 else Vec3()
        self._leg = _Leg(t, here, v, t + duration)
        self._mode = mode
        if self._arrival is not None:
            self._arrival.cancel()

        def arrive():
            self._leg = _Leg(clock.now(), target)
            self._mode = then_mode
            self._emit()

        self._arrival = asyncio.get_running_loop().call_later(duration, arrive)
        self._emit()

    async def arm(self) -> None:
        await self._command("arm")
        self._armed = True
        self._emit()

    async def takeoff(self, altitude_m: float) -> None:
        await self._command("takeoff", altitude_m)
        if not self._armed:
            raise CommandRejected(Reason.VEHICLE_REJECTED, "mock: not armed", "takeoff")
        here = self._leg.at(clock.now())
        self._in_air = True
        self._target = None
        self._move(Vec3(here.x, here.y, altitude_m), self.options.climb_rate_m_s, "TAKEOFF")

    async def land(self) -> None:
        await self._command("land")
        here = self._leg.at(clock.now())
        self._target = None
        self._move(Vec3(here.x, here.y, 0.0), self.options.climb_rate_m_s, "LAND", "LANDED")
        assert self._arrival is not None
        self._arrival.cancel()
        duration = max(0.0, self._leg.t1 - clock.now())

        def touchdown():
            self._leg = _Leg(clock.now(), Vec3(here.x, here.y, 0.0))
            self._in_air = self._armed = False
            self._mode = "LANDED"
            self._emit()

        self._arrival = asyncio.get_running_loop().call_later(duration, touchdown)

    async def goto(self, target: Vec3, speed_m_s: float) -> None:
        await self._command("goto", target, speed_m_s)
        if not self._in_air:
            raise CommandRejected(Reason.VEHICLE_REJECTED, "mock: not in air", "goto")
        self._target = target
        self._move(target, speed_m_s, "GOTO")

    async def set_velocity(self, velocity: Vec3) -> None:
        await self._command("set_velocity", velocity)
        if not self._in_air:
            raise CommandRejected(Reason.VEHICLE_REJECTED, "mock: not in air", "set_velocity")
        t = clock.now()
        if self._arrival is not None:
            self._arrival.cancel()
        self._leg = _Leg(t, self._leg.at(t), velocity)
        self._target = None
        self._mode = "VELOCITY"
        self._emit()

    async def hold(self) -> None:
        await self._command("hold")
        t = clock.now()
        if self._arrival is not None:
            self._arrival.cancel()
        self._leg = _Leg(t, self._leg.at(t))
        self._target = None
        self._mode = "HOLD"
        self._emit()
