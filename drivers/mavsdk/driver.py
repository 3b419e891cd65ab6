"""MavsdkDriver: a PX4 vehicle through MAVSDK (``mavsdk`` 4.x, ``mavsdk.asyncio``).

Goto and velocity commands fly in offboard mode with the setpoint stream PX4 requires:
a setpoint is sent before offboard starts, the stream keeps flowing while it runs, and
hold leaves offboard for PX4's own Hold mode. MAVSDK's ``goto_location`` is not used:
it sends DO_REPOSITION in a frame current PX4 refuses, and it cannot fly a given speed.
"""

from __future__ import annotations

import asyncio
import importlib.util
import logging
import math
from typing import AsyncIterator, Callable

from pydantic import BaseModel, ConfigDict, Field, field_validator

from hail import clock
from hail.driver import Driver, RunContext, VehicleSpec
from hail.driver_kit import LinkGuard, TelemetryQueue
from hail.errors import CommandRejected, ConfigError, DriverError, HailError, LinkError, Reason
from hail.types import Telemetry, Vec3

from .connection import Connection, destroy_off_loop, parse_url
from .feed import Feed
from .local_frame import LocalFrame
from .results import translate
from .setpoints import Reference, SetpointStream

log = logging.getLogger(__name__)

# A refusal's STATUSTEXT may arrive just after its COMMAND_ACK: wait this long for the words.
WORDS_WAIT_S = 0.3
# A command without acknowledgement counts as done if telemetry shows it within this long (the
# heartbeat carrying mode and armed state comes at 1 Hz).
EFFECT_WAIT_S = 2.5
# PX4 reports its mode in the 1 Hz heartbeat: an offboard start not seen within this long did not hold.
OFFBOARD_SEEN_WITHIN_S = 2.5
OFFBOARD = "OFFBOARD"


class MavsdkDriver(Driver):
    name = "mavsdk"
    summary = "PX4 through MAVSDK (udpin://, udpout://, tcpin://, tcpout://, serial://)"

    class Options(BaseModel):
        model_config = ConfigDict(extra="forbid")

        system_id: int | None = Field(None, ge=1, le=255)  # None: the first autopilot heard on the address
        command_timeout_s: float = Field(5.0, gt=0)  # longest wait for any one MAVSDK call
        link_timeout_s: float = Field(1.0, gt=0)  # telemetry silence that counts as a lost link
        setpoint_rate_hz: float = Field(20.0, ge=2.0, le=50.0)  # PX4 needs more than 2 Hz
        goto_accel_m_s2: float | None = Field(2.0, gt=0)  # ramp of the goto reference (None: none)
        home_timeout_s: float = Field(3.0, gt=0)  # takeoff waits this long for the home position
        # the lowest launch layer allowed: GPS altitude wanders by tenths of a metre and a PX4's home may
        # lie a metre or two off the origin's altitude (SITL: 1 to 1.6 m above it)
        min_height_m: float = Field(3.0, ge=0)
        # setpoints stream this long before offboard starts: PX4 refuses offboard until one has arrived,
        # and on a lossy link a single setpoint may not
        offboard_lead_s: float = Field(0.2, ge=0)
        forward: str | None = None  # a ground station's URL (udpout://127.0.0.1:14550): MAVSDK relays to it

        @field_validator("forward")
        @classmethod
        def _forward_url(cls, url):
            try:
                return url if url is None else parse_url(url)
            except ConfigError as exc:
                raise ValueError(str(exc).split(": ", 1)[-1]) from None

    @classmethod
    def parse_address(cls, address: str | None) -> str:
        return parse_url(address)

    @classmethod
    def min_height_m(cls, options: "MavsdkDriver.Options") -> float:
        return options.min_height_m

    def __init__(self, spec: VehicleSpec, context: RunContext):
        super().__init__(spec, context)
        if importlib.util.find_spec("mavsdk") is None:
            raise DriverError(f"{spec.vehicle_id}: the mavsdk driver needs the mavsdk package: "
                              "pip install 'hail-sdk[px4]' (or pip install mavsdk)")
        self.opts = self.parse_options(spec.options)
        self.url = parse_url(spec.address)
        self._connection: Connection = context.shared(
            ("mavsdk", self.url), lambda: Connection(self.url, self.opts.forward))
        if self._connection.forward_url != self.opts.forward:
            raise ConfigError("options.forward", f"vehicles on {self.url} must forward to the same place",
                              self.opts.forward, repr(self._connection.forward_url))
        self.local = LocalFrame(context.frame)
        self.system_id: int | None = None
        self._system = self._action = self._offboard = self._telemetry = None
        self._feed: Feed | None = None
        self._stream: SetpointStream | None = None
        self._samples = TelemetryQueue()
        self._inflight: set[asyncio.Future] = set()
        self._offboard_on = False  # we started offboard and the vehicle has not left it since
        self._offboard_since_s = 0.0
        self._offboard_seen = False  # the vehicle has reported OFFBOARD since we started it
        self.cancelled_outcome: str | None = None  # of the last call cancelled in flight: accepted/refused/unknown
        self._link = LinkGuard(spec.vehicle_id)
        self._link_lost = asyncio.Event()  # set while the feed says the link is down
        self._home_amsl_m: float | None = None  # home as measured at arming: takeoff altitudes count from it
        self._armed_at_s: float | None = None

    # -- lifecycle ---------------------------------------------------------
    async def connect(self, timeout_s: float = 10.0) -> None:
        if not self._link.should_connect():
            return
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        try:
            await self._connection.open(timeout_s)
            self._system, self.system_id = await self._connection.system(
                self.vehicle_id, self.opts.system_id, max(0.1, deadline - loop.time()))
            from mavsdk.asyncio.plugins.action import ActionAsync
            from mavsdk.asyncio.plugins.offboard import OffboardAsync
            from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

            self._telemetry = TelemetryAsync(self._system)
            self._action, self._offboard = ActionAsync(self._system), OffboardAsync(self._system)
        except HailError:
            raise
        except Exception as exc:  # anything MAVSDK raises while setting up
            raise translate(exc, "connect") from exc
        self._feed = Feed(self._telemetry, self.local, self.opts.link_timeout_s, self._samples.put,
                          self._on_link, self._on_mode)
        self._feed.start()
        self._stream = SetpointStream(self._offboard, self.local, self.opts.setpoint_rate_hz,
                                      self.opts.command_timeout_s, lambda: self._feed.yaw_ned_deg,
                                      lambda: self._feed.position)
        self._link.connected = True
        # Connected means a position, the local frame and every flag: until then no sample is whole.
        if not await self._until(lambda: self._feed.complete, deadline - loop.time()):
            missing = "position" if not self._feed.position.is_finite() else \
                "local position" if not self.local.known else "armed/in-air/mode/health"
            await self.close()
            raise LinkError(f"{self.vehicle_id}: system {self.system_id} on {self.url} sent no {missing} "
                            f"within {timeout_s:g} s")

    @staticmethod
    async def _until(predicate, timeout_s: float, poll_s: float = 0.05) -> bool:
        """Poll ``predicate`` until it holds (True) or ``timeout_s`` passes (False)."""
        deadline_s = clock.now() + timeout_s
        while not predicate():
            if clock.now() >= deadline_s:
                return False
            await clock.sleep(poll_s)
        return True

    async def close(self) -> None:
        if not self._link.should_close():
            return
        if self._stream is not None:
            await self._stream.stop()
        if self._feed is not None:
            await self._feed.stop()
        if self._inflight:  # destroying a plugin under a running call would crash MAVSDK
            await asyncio.wait(self._inflight, timeout=self.opts.command_timeout_s)
        if not self._inflight:
            for plugin in (self._offboard, self._action, self._telemetry):
                if plugin is not None:
                    await destroy_off_loop(plugin, f"plugin of {self.vehicle_id}")
        else:
            log.warning("%s: %d MAVSDK call(s) still running; plugins left alive", self.vehicle_id,
                        len(self._inflight))
        self._offboard = self._action = self._telemetry = self._system = None
        if self._link.connected:
            self._connection.release(self.system_id)
            if not self._connection.in_use and not self._inflight:
                await self._connection.aclose()
        self._link.connected = False
        self._samples.end()

    # -- telemetry ---------------------------------------------------------
    def telemetry(self) -> AsyncIterator[Telemetry]:
        return self._samples.stream()

    # The two callbacks below only record that the vehicle left offboard and idle the stream (no
    # task is cancelled from a callback): the next command, which the agent serialises, takes it on.
    def _on_link(self, up: bool, detail: str) -> None:
        log.warning("%s: link %s: %s", self.vehicle_id, "back" if up else "lost", detail)
        if up:
            self._link_lost.clear()
        else:
            self._link_lost.set()  # calls waiting for an answer give up now
        if not up and self._offboard_on:
            self._forget_offboard()  # PX4 leaves offboard when the setpoints stop reaching it

    def _on_mode(self, mode: str) -> None:
        if mode == OFFBOARD:
            self._offboard_seen = True
        elif self._offboard_on and self._offboard_seen:
            log.info("%s: the vehicle left offboard for %s", self.vehicle_id, mode)
            self._forget_offboard()

    def _forget_offboard(self) -> None:
        self._offboard_on = False
        self._feed.target = None
        self._stream.reference = None  # the stream idles until a command gives it a reference

    def stopping_time_s(self, speed_m_s: float) -> float:
        # PX4 brakes at MPC_ACC_HOR, which the goto ramp must not exceed: braking at the ramp is the safe side.
        a = self.opts.goto_accel_m_s2
        return speed_m_s / a if a else 0.0

    # -- calls -------------------------------------------------------------
    def _check_link(self, command: str) -> None:
        self._link.require_connected(command)  # before connect, after close
        if self._feed.duplicate is not None:
            raise LinkError(f"{self.vehicle_id}: {command}: system {self.system_id} on {self.url}: "
                            f"{self._feed.duplicate}")
        if not self._feed.connected:
            raise LinkError(f"{self.vehicle_id}: {command}: link lost")

    async def _call(self, command: str, make_call, words: bool = True,
                    effect: Callable[[], bool] | None = None, param_set: bool = False):
        """One MAVSDK call, bounded in time, its failure as a ``HailError`` with the vehicle's words.
        ``param_set``: the call sets a parameter (its failure is then the link's, see ``translate``).

        ``effect`` tells from telemetry whether the command took hold: on a lossy link the vehicle
        may act on a command whose acknowledgement never arrives, and that is an acceptance."""
        self._check_link(command)
        t0_s = clock.now()
        future = asyncio.ensure_future(make_call())
        self._inflight.add(future)
        future.add_done_callback(self._inflight.discard)
        future.add_done_callback(_retrieved)
        self.cancelled_outcome = None
        try:
            return await self._answer(future, command)
        except asyncio.CancelledError:
            # The message may be on its way already: before unwinding, wait (bounded) for the vehicle's
            # answer, so that whatever the agent sends next cannot be overtaken by this command's effect.
            await asyncio.wait({future}, timeout=max(0.0, self.opts.command_timeout_s - (clock.now() - t0_s)))
            refused = future.done() and not future.cancelled() and future.exception() is not None
            self.cancelled_outcome = "refused" if refused else "accepted" if future.done() else "unknown"
            raise
        except Exception as exc:
            error = translate(exc, command, param_set=param_set)
            if isinstance(error, LinkError) and effect is not None and self._feed.connected \
                    and await self._until(effect, EFFECT_WAIT_S):
                log.info("%s: %s: no acknowledgement, but the vehicle did it", self.vehicle_id, command)
                return None
            if words and not isinstance(exc, HailError):
                await clock.sleep(WORDS_WAIT_S)
                error = translate(exc, command, self._feed.words_since(t0_s), param_set)
            raise error from exc

    async def _answer(self, future: asyncio.Future, command: str):
        """The call's result. A link that drops meanwhile ends the wait at once: the vehicle cannot
        answer, and a caller (a safety hold, the run's stop) must not wait out the timeout for it.
        The call itself finishes on its own thread (it stays in ``_inflight`` until then)."""
        lost = asyncio.ensure_future(self._link_lost.wait())
        try:
            await asyncio.wait({future, lost}, timeout=self.opts.command_timeout_s,
                               return_when=asyncio.FIRST_COMPLETED)
        finally:
            lost.cancel()
        if future.done():
            return future.result()
        if self._link_lost.is_set():
            raise LinkError(f"{command}: link lost while waiting for the vehicle's answer")
        raise LinkError(f"{command}: no answer within {self.opts.command_timeout_s:g} s")

    async def _leave_offboard(self) -> None:
        self._forget_offboard()
        await self._stream.stop()

    def _offboard_active(self) -> bool:
        if self._offboard_on and not self._offboard_seen and self._feed.mode != OFFBOARD \
                and clock.now() - self._offboard_since_s > OFFBOARD_SEEN_WITHIN_S:
            self._offboard_on = False  # accepted, yet never flown (it fell back at once)
        return self._offboard_on

    async def _fly(self, command: str, plan: Callable[[float], Reference], target: Vec3 | None) -> None:
        """Fly the reference ``plan(t_s)`` makes, entering offboard first if the vehicle is not in it."""
        self._check_link(command)
        if not self._feed.in_air:
            raise CommandRejected(Reason.VEHICLE_REJECTED, "not in air", command)
        await self._call(f"{command} setpoint", lambda: self._stream.send_now(plan(clock.now())), words=False)
        if not self._offboard_active():
            self._stream.start()
            self.cancelled_outcome = None  # a cancellation in the lead: the start was never sent
            try:
                await clock.sleep(self.opts.offboard_lead_s)
                await self._call(command, self._offboard.start, effect=self._mode_is(OFFBOARD))
            except asyncio.CancelledError:
                if self.cancelled_outcome in ("accepted", "unknown"):
                    # Cancelled while the start was in flight, and the vehicle may be in offboard now:
                    # it must not fly this command nor lose its setpoints, so it holds where it is, in
                    # offboard, until the next command (the gate's hold) takes it out.
                    self._stream.reference = Reference.hold_at(clock.now(), self._feed.position)
                    self._offboard_on, self._offboard_seen = True, self._feed.mode == OFFBOARD
                    self._offboard_since_s = clock.now()
                else:
                    await self._stream.stop()
                raise
            except BaseException:
                await self._stream.stop()  # refused: no stream without offboard
                raise
            self._offboard_on, self._offboard_seen = True, self._feed.mode == OFFBOARD
            self._offboard_since_s = clock.now()
            # The vehicle follows from now: a reference started before would already be ahead of it.
            await self._call(f"{command} setpoint", lambda: self._stream.send_now(plan(clock.now())), words=False)
        self._stream.start()
        self._feed.target = target

    # -- commands ----------------------------------------------------------
    def _mode_is(self, *modes: str) -> Callable[[], bool]:
        return lambda: self._feed.mode in modes

    async def arm(self) -> None:
        self._check_link("arm")
        await self._call("arm", self._action.arm, effect=lambda: self._feed.armed)
        self._armed_at_s, self._home_amsl_m = clock.now(), None  # PX4 sets its home as it arms

    async def _home_of_this_flight(self) -> float | None:
        """The home altitude (AMSL) PX4 set when it armed, measured once: it wanders in flight with
        the altitude estimate, and a takeoff altitude counted from a later value would wander too."""
        if self._home_amsl_m is None:
            since_s = self._armed_at_s if self._armed_at_s is not None and self._feed.armed else -math.inf
            if await self._until(lambda: self._feed.home_time_s >= since_s, self.opts.home_timeout_s):
                self._home_amsl_m = self._feed.home_amsl_m
            else:
                self._home_amsl_m = self._feed.home_amsl_m  # no update since arming: the one it has
        return self._home_amsl_m

    async def takeoff(self, altitude_m: float) -> None:
        self._check_link("takeoff")
        home_amsl_m = await self._home_of_this_flight()
        if home_amsl_m is None:
            raise CommandRejected(Reason.VEHICLE_REJECTED, "no home position yet", "takeoff")
        relative_m = self.context.frame.origin.alt_m + altitude_m - home_amsl_m
        if not relative_m > 0:
            raise CommandRejected(Reason.VEHICLE_REJECTED, f"takeoff altitude {altitude_m:g} m is not above "
                                  f"home ({home_amsl_m - self.context.frame.origin.alt_m:.2f} m)", "takeoff")
        await self._leave_offboard()
        await self._call("takeoff", lambda: self._action.set_takeoff_altitude(relative_m), param_set=True)
        on_ground = not self._feed.in_air
        await self._call("takeoff", self._action.takeoff,
                         effect=lambda: self._feed.mode == "TAKEOFF" or (on_ground and self._feed.in_air))

    async def land(self) -> None:
        self._check_link("land")
        await self._leave_offboard()
        await self._call("land", self._action.land, effect=self._mode_is("LAND"))

    async def goto(self, target: Vec3, speed_m_s: float) -> None:
        target = Vec3(*target)
        if not speed_m_s > 0:
            raise CommandRejected(Reason.INVALID, f"speed must be > 0, got {speed_m_s!r}", "goto")
        self._check_link("goto")
        p, v = self._feed.position, self._feed.velocity
        v = v if self._offboard_active() else Vec3()  # a new offboard start begins from standstill
        await self._fly("goto", lambda t_s: Reference.goto(p, v, target, speed_m_s, self.opts.goto_accel_m_s2),
                        target)

    async def set_velocity(self, velocity: Vec3) -> None:
        velocity = Vec3(*velocity)
        await self._fly("set_velocity", lambda t_s: Reference.constant_velocity(velocity), None)

    async def hold(self) -> None:
        self._check_link("hold")
        was_offboard = self._offboard_on
        await self._leave_offboard()
        if not self._feed.in_air:
            return  # on the ground there is nothing to stop
        if was_offboard:
            await self._call("hold", self._offboard.stop, effect=self._mode_is("HOLD"))  # MAVSDK: PX4 to Hold
        else:
            await self._call("hold", self._action.hold, effect=self._mode_is("HOLD"))


def _retrieved(future: asyncio.Future) -> None:
    """Mark an abandoned call's outcome as seen: the caller stopped waiting (a lost link, a timeout), and
    asyncio would otherwise report it from the garbage collector, wherever that happens to run."""
    if not future.cancelled():
        future.exception()
