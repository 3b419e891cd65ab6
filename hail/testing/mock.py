"""``MockDriver``: a driver that records every command reaching it and can be
scripted to reject, lag, drop the link, fail, or never answer. It runs on virtual time.

The vehicle is the shared virtual-vehicle model (``hail.model.Flight``), flown
deliberately simply: straight lines at the commanded speed, instant speed changes,
and periodic telemetry, so tests exercise the agent's staleness watchdog, unlike the
simulator, which computes exact state on demand.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field

from .. import clock
from ..driver import CAPABILITIES, Driver, RunContext, VehicleSpec
from ..driver_kit import LinkGuard, TelemetryQueue, call_at_run_time
from ..errors import CommandRejected, LinkError, Reason
from ..model import Flight
from ..types import Telemetry, Vec3

# Checked names: a misspelt one (``unsupported: [set_velocity]``, ``reject: {velocity: ...}``)
# would otherwise script nothing, and a test would pass for the wrong reason.
CommandName = Literal["arm", "takeoff", "land", "goto", "set_velocity", "hold"]
CapabilityName = Literal["arm", "takeoff", "land", "goto", "velocity", "hold"]  # == CAPABILITIES


class MockOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")
    telemetry_period_s: float = Field(default=0.5, gt=0)
    lag_s: float = Field(default=0.0, ge=0)  # every command is acknowledged this late
    climb_rate_m_s: float = Field(default=2.0, gt=0)  # takeoff and landing
    reject: dict[CommandName, str] = {}  # command name -> the vehicle's refusal text
    fail: list[CommandName] = []  # commands that raise a RuntimeError (a driver bug)
    unsupported: list[CapabilityName] = []  # capabilities to withhold
    late_effect: list[CommandName] = []  # commands the vehicle carries out even if the caller gives up in the lag
    drop_link_at_s: float | None = None  # the link goes silent at this run time
    unresponsive: bool = False  # no vehicle answers: connect() raises LinkError after its timeout_s
    position_known: bool = True
    # Faults of the flight itself (for the safety monitor's tests): a goto flies ``overshoot_m`` past
    # its target (on along its direction of travel) and gotos and velocity commands fly
    # ``speed_factor`` times faster than commanded; only the first ``fault_commands`` of them
    # (None: all).
    overshoot_m: float = Field(default=0.0, ge=0, allow_inf_nan=False)
    speed_factor: float = Field(default=1.0, gt=0, allow_inf_nan=False)
    fault_commands: int | None = Field(default=None, ge=0)


@dataclass(frozen=True)
class Call:
    """A command as it reached the mock: when, which, with what arguments."""

    time_s: float
    command: str
    args: tuple = ()


@dataclass(frozen=True)
class Applied:
    """A command the vehicle carried out: when it took effect, the call, and whether its
    caller had been cancelled by then (a late effect)."""

    time_s: float
    call: Call
    after_cancel: bool = False


def _nothing() -> None:
    pass


class MockDriver(Driver):
    """A scriptable test double (options: ``MockOptions``).

    Every command is recorded in ``calls`` when it reaches the mock, and in ``applied``
    once the vehicle carried it out. With ``lag_s`` a command is acknowledged that late
    and carried out at acknowledgement. If the calling task is cancelled during the lag:

    - by default the command is not carried out (the cancellation is re-raised at once);
    - for a command named in ``late_effect`` the mock behaves like a vehicle whose command
      message was already sent: it waits out the rest of the lag (shielded from further
      cancellation), carries the command out (motion, mode, armed and in-air changes; an
      ``Applied`` entry with ``after_cancel=True``), and only then re-raises the
      ``CancelledError``. A command the vehicle refuses at that point changes nothing.

    A faulty flight, for the safety monitor: ``overshoot_m`` (a goto flies that far past its
    target) and ``speed_factor`` (gotos and velocity commands fly that much faster than
    commanded), for the first ``fault_commands`` of them (None: all).

    A vehicle placed above z = 0 starts flying (armed, holding), as in the simulator.
    ``close()`` cancels and awaits everything the mock started: nothing of it outlives close.
    """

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
        self.late_effect: set[str] = set(o.late_effect)
        self.calls: list[Call] = []
        self.applied: list[Applied] = []
        self.link_up = True
        self._flight = Flight.placed(spec.start)
        self._mode = "HOLD" if self._flight.in_air else "IDLE"
        self._target: Vec3 | None = None
        self._link = LinkGuard(spec.vehicle_id)
        self._samples = TelemetryQueue()
        self._periodic_task: asyncio.Task | None = None
        self._link_drop: asyncio.TimerHandle | None = None
        self._motion_end: asyncio.TimerHandle | None = None  # arrival or touchdown
        self.faulty = 0  # motion commands flown with the scripted fault so far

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

    @property
    def closed(self) -> bool:
        """True once ``close()`` ran (everything the mock started is cancelled and awaited by then)."""
        return self._link.closed

    _closed = closed  # the name tests used before ``closed``

    # -- contract ----------------------------------------------------------------
    async def connect(self, timeout_s: float = 10.0) -> None:
        if not self._link.should_connect():
            return
        if self.options.unresponsive:
            await asyncio.sleep(timeout_s)
            raise LinkError(f"{self.vehicle_id}: no vehicle answered within {timeout_s:g} s")
        self._flight.hold(clock.now())  # airborne: still where it is, from now
        self._link.connected = True
        self._periodic_task = asyncio.get_running_loop().create_task(
            self._periodic(), name=f"hail-mock-telemetry-{self.vehicle_id}")
        if self.options.drop_link_at_s is not None:
            self._link_drop = call_at_run_time(max(self.options.drop_link_at_s, clock.now()), self.drop_link)
        self._emit()

    async def close(self) -> None:
        if not self._link.should_close():
            return
        for timer in (self._link_drop, self._motion_end):
            if timer is not None:
                timer.cancel()
        self._link_drop = self._motion_end = None
        task, self._periodic_task = self._periodic_task, None
        if task is not None:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
        self._link.connected = False
        self._samples.end()

    def telemetry(self):
        if not (self._link.connected or self._link.closed):
            raise LinkError(f"{self.vehicle_id}: telemetry() before connect()")
        return self._samples.stream()

    def _snapshot(self) -> Telemetry:
        t = clock.now()
        f = self._flight
        position, velocity = f.state_at(t)
        return Telemetry(
            time_s=t, position=position, velocity=velocity, armed=f.armed, in_air=f.in_air, connected=True,
            position_known=self.options.position_known, battery_fraction=1.0, mode=self._mode, target=self._target,
        )

    def _emit(self) -> None:
        if self.link_up and self._link.connected:
            self._samples.put(self._snapshot())

    async def _periodic(self) -> None:
        while True:
            await asyncio.sleep(self.options.telemetry_period_s)
            self._emit()

    # -- one command: record, lag, script, carry out --------------------------------
    async def _command(self, command: str, args: tuple = (), effect: Callable[[], None] = _nothing) -> None:
        """Record ``command``, wait ``lag_s``, apply the scripting, then ``effect()`` on the vehicle."""
        self._link.require_connected(command)
        call = Call(clock.now(), command, args)
        self.calls.append(call)
        if self.lag_s:
            try:
                await asyncio.sleep(self.lag_s)
            except asyncio.CancelledError:
                if command not in self.late_effect:
                    raise
                # The command message has left: the vehicle acts on it whatever the caller does now.
                await self._wait_out(call.time_s + self.lag_s)
                try:
                    self._carry_out(call, effect, after_cancel=True)
                except Exception:  # refused or failed at the vehicle: nothing happened, and no one to tell
                    pass
                raise
        self._carry_out(call, effect)

    @staticmethod
    async def _wait_out(until_s: float) -> None:
        while (left_s := until_s - clock.now()) > 0:
            try:
                await asyncio.sleep(left_s)
            except asyncio.CancelledError:
                continue  # cancelled again: the message is still on its way

    def _carry_out(self, call: Call, effect: Callable[[], None], after_cancel: bool = False) -> None:
        command = call.command
        self._link.require_connected(command)  # closed during the lag
        if not self.link_up:
            raise LinkError(f"mock: link down during {command}")
        if command in self.fail:
            raise RuntimeError(f"mock: scripted failure in {command}")
        if command in self.reject:
            raise CommandRejected(Reason.VEHICLE_REJECTED, self.reject[command], command)
        capability = "velocity" if command == "set_velocity" else command
        if capability not in self.capabilities:
            raise CommandRejected(Reason.UNSUPPORTED, f"mock cannot {capability}", command)
        try:
            effect()
        except ValueError as exc:  # the flight's refusal (not armed, not in air) or a degenerate request
            raise CommandRejected(Reason.VEHICLE_REJECTED, f"mock: {exc}", command) from exc
        self.applied.append(Applied(clock.now(), call, after_cancel))

    # -- the vehicle's side ----------------------------------------------------------
    def _new_plan(self, mode: str, target: Vec3 | None = None, then_mode: str | None = None) -> None:
        """The flight has a new plan: report it and schedule its end (arrival, or touchdown)."""
        if self._motion_end is not None:
            self._motion_end.cancel()
            self._motion_end = None
        f = self._flight
        self._mode, self._target = mode, target
        if f.touchdown_s is not None:
            self._motion_end = call_at_run_time(f.touchdown_s, self._touched_down)
        elif then_mode is not None:
            self._motion_end = call_at_run_time(f.motion.end_time_s, self._arrived, then_mode)
        self._emit()

    def _arrived(self, mode: str) -> None:
        self._motion_end = None
        self._mode = mode
        self._emit()

    def _touched_down(self) -> None:
        self._motion_end = None
        f = self._flight
        f.touch_down(f.touchdown_s)
        f.disarm()  # the mock disarms on touchdown, as after a land
        self._mode = "LANDED"
        self._emit()

    def _arm(self) -> None:
        if self._flight.arm():  # armed already (in the air too): accepted, nothing changes
            self._emit()

    def _take_off(self, altitude_m: float) -> None:
        self._flight.take_off(clock.now(), altitude_m, self.options.climb_rate_m_s)
        self._new_plan("TAKEOFF", then_mode="HOLD")

    def _land(self) -> None:
        f = self._flight
        if f.land(clock.now(), self.options.climb_rate_m_s) is None:  # on the ground already
            f.disarm()
            self._mode, self._target = "LANDED", None
            self._emit()
            return
        self._new_plan("LAND")  # touchdown ends it

    def _fault(self) -> bool:
        """Is this motion command flown with the scripted fault (and count it)?"""
        o = self.options
        if (o.overshoot_m == 0 and o.speed_factor == 1) or \
                (o.fault_commands is not None and self.faulty >= o.fault_commands):
            return False
        self.faulty += 1
        return True

    def _goto(self, target: Vec3, speed_m_s: float) -> None:
        flown = target
        if self._fault():
            o = self.options
            speed_m_s *= o.speed_factor
            here = self._flight.position_at(clock.now())
            d = target - here
            if o.overshoot_m and d.norm() > 0:
                flown = target + d.scale(o.overshoot_m / d.norm())
        self._flight.goto(clock.now(), flown, speed_m_s)
        self._new_plan("GOTO", target, then_mode="HOLD")

    def _fly_velocity(self, velocity: Vec3) -> None:
        if self._fault():
            velocity = velocity.scale(self.options.speed_factor)
        self._flight.velocity(clock.now(), velocity)
        self._new_plan("VELOCITY")

    def _hold(self) -> None:
        if self._flight.hold(clock.now()) is None:  # on the ground there is nothing to stop
            self._emit()
            return
        self._new_plan("HOLD")

    # -- commands ----------------------------------------------------------------
    async def arm(self) -> None:
        await self._command("arm", (), self._arm)

    async def takeoff(self, altitude_m: float) -> None:
        await self._command("takeoff", (altitude_m,), lambda: self._take_off(altitude_m))

    async def land(self) -> None:
        await self._command("land", (), self._land)

    async def goto(self, target: Vec3, speed_m_s: float) -> None:
        target = Vec3(*target)
        await self._command("goto", (target, speed_m_s), lambda: self._goto(target, speed_m_s))

    async def set_velocity(self, velocity: Vec3) -> None:
        velocity = Vec3(*velocity)
        await self._command("set_velocity", (velocity,), lambda: self._fly_velocity(velocity))

    async def hold(self) -> None:
        await self._command("hold", (), self._hold)
