"""CrazyflieDriver: a Crazyflie through Bitcraze's cflib, over a Crazyradio or UDP.

Takeoff, land, goto and hold fly on the firmware's high-level commander (goto's duration is
the distance over the commanded speed, on a straight line at that speed); a velocity is a
stream of world-frame velocity setpoints, and going back to high-level commands sends
``notify_setpoint_stop`` first (the firmware ignores high-level commands after low-level
setpoints until then). The firmware acknowledges none of these: a command is accepted once
sent, and refused beforehand from the supervisor's state, in its words (not armed, locked,
tumbled). Arming goes through the supervisor, which does answer.
"""

from __future__ import annotations

import asyncio
import importlib.util
import logging
import math
import os
from typing import AsyncIterator

from pydantic import BaseModel, ConfigDict, Field

from hail import clock
from hail.driver import Driver, RunContext, VehicleSpec
from hail.driver_kit import LinkGuard, TelemetryQueue
from hail.errors import CommandRejected, DriverError, HailError, LinkError, Reason
from hail.types import Telemetry, Vec3

from .feed import POSE_BLOCK, POSE_VARIABLES, STATUS_BLOCK, STATUS_VARIABLES, Feed, period_ms
from .mocap import ExtposSender, MocapOptions, make_source
from .results import HL_GO_TO_2, HL_LAND_2, HL_TAKEOFF_2, hl_refusal, rejected, translate
from .uri import CrazyflieUri, parse_address

log = logging.getLogger(__name__)

DEFAULT_CACHE_DIR = os.path.join(os.path.expanduser("~"), ".cache", "hail", "crazyflie-toc")
MIN_GOTO_S = 0.2  # the shortest high-level move (a goto to where it is already)
MIN_VERTICAL_S = 1.0  # the shortest takeoff or landing
POLL_S = 0.02
# The high-level commander answers each command; a command or answer lost on the way is sent again
# (a takeoff or an absolute go_to or land sent twice does what it did once).
HL_ANSWER_S = 0.3  # at least; three round trips on a slower link
HL_TRIES = 5
NOTIFY_COPIES = 3


class CrazyflieDriver(Driver):
    name = "crazyflie"
    summary = "Crazyflie through Bitcraze's cflib (radio://0/80/2M/E7E7E7E701, udp://HOST:PORT)"

    class Options(BaseModel):
        model_config = ConfigDict(extra="forbid")

        link_timeout_s: float = Field(1.0, gt=0)  # telemetry silence that counts as a lost link
        connect_timeout_s: float = Field(10.0, gt=0)  # a connect never waits longer (nor the run's timeout)
        command_timeout_s: float = Field(2.0, gt=0)  # longest wait for one cflib call or the arming answer
        telemetry_rate_hz: float = Field(20.0, ge=4.0, le=100.0)  # the log blocks' rate
        setpoint_rate_hz: float = Field(20.0, ge=5.0, le=100.0)  # the firmware drops a setpoint after 0.5 s
        cache_dir: str | None = None  # cflib's TOC cache (rw_cache); None: ~/.cache/hail/crazyflie-toc
        resend: bool | None = None  # resend unanswered requests on udp:// (None: yes); radio links resend anyway
        emergency_stop_on_interrupt: bool = False  # closing while it flies (a run cut short) stops the motors
        emergency_stop_on_land_failure: bool = True  # a land that cannot be sent stops the motors
        takeoff_speed_m_s: float = Field(0.5, gt=0)
        land_speed_m_s: float = Field(0.4, gt=0)
        hold_decel_m_s2: float = Field(1.0, gt=0)  # a hold brakes this hard (the stop point ahead follows)
        ground_z_m: float = 0.0  # where a landing ends (local up)
        min_height_m: float = Field(0.3, ge=0)  # the lowest launch layer
        mocap: MocapOptions | None = None

    @classmethod
    def parse_address(cls, address: str | None) -> CrazyflieUri:
        return parse_address(address)

    @classmethod
    def min_height_m(cls, options: "CrazyflieDriver.Options") -> float:
        return options.min_height_m

    def __init__(self, spec: VehicleSpec, context: RunContext):
        super().__init__(spec, context)
        if importlib.util.find_spec("cflib") is None:
            raise DriverError(f"{spec.vehicle_id}: the crazyflie driver needs the cflib package: "
                              "pip install 'hail-sdk[crazyflie]' (or pip install cflib)")
        self.opts = self.parse_options(spec.options)
        self.uri = parse_address(spec.address)
        self.cache_dir = self.opts.cache_dir or DEFAULT_CACHE_DIR
        self.resend = self.uri.is_udp and self.opts.resend is not False
        self._link = LinkGuard(spec.vehicle_id)
        self._samples = TelemetryQueue()
        self.bridge = None  # CflibBridge, made at connect (cflib starts threads)
        self.feed: Feed | None = None
        self._stream = None  # VelocityStream
        self._extpos: ExtposSender | None = None
        self._extpos_sending = None  # the external pose on its way through the cflib worker
        self.extpos_skipped = 0
        self._arm_reply: asyncio.Future | None = None
        self._hl_waiters: dict[int, asyncio.Future] = {}

    # -- lifecycle ---------------------------------------------------------
    async def connect(self, timeout_s: float = 10.0) -> None:
        if not self._link.should_connect():
            return
        from .bridge import CflibBridge  # cflib is imported with the first connect
        from .setpoints import VelocityStream

        loop = asyncio.get_running_loop()
        timeout_s = min(timeout_s, self.opts.connect_timeout_s)
        deadline_s = loop.time() + timeout_s
        self.bridge = bridge = CflibBridge(self.uri, self.cache_dir, self.resend, self.opts.command_timeout_s)
        bridge.on_lost = lambda why: self.feed is not None and self.feed.link_down(f"cflib: {why}")
        bridge.on_arm_reply = self._on_arm_reply
        bridge.on_hl_answer = self._on_hl_answer
        self.feed = Feed(self.opts.link_timeout_s, self._samples.put, self._on_link, self._position_ok)
        try:
            if self.opts.mocap is not None:
                try:
                    await clock.wait_for(self._start_mocap(), timeout_s)
                except asyncio.TimeoutError:
                    raise LinkError(f"{self.uri}: motion capture did not open within {timeout_s:g} s") from None
            await bridge.open(max(0.0, deadline_s - loop.time()), timeout_s)
            period = period_ms(self.opts.telemetry_rate_hz)
            for name, variables in ((POSE_BLOCK, POSE_VARIABLES), (STATUS_BLOCK, STATUS_VARIABLES)):
                await bridge.add_log_block(name, period, variables, self.feed.on_block, self.feed.on_block_error)
            self.feed.start()
            self._stream = VelocityStream(bridge.submit, bridge.cf.commander, self.opts.setpoint_rate_hz)
            while not self.feed.complete:
                if self.feed.errors:
                    raise LinkError(f"{self.uri}: {'; '.join(self.feed.errors)}")
                if loop.time() >= deadline_s:
                    missing = "position" if self.feed.supervisor else "supervisor state"
                    raise LinkError(f"{self.uri}: connected, but no {missing} from its log blocks "
                                    f"within {timeout_s:g} s")
                await asyncio.sleep(POLL_S)
        except HailError:
            await self._teardown()
            raise
        except BaseException as exc:
            await self._teardown()
            if isinstance(exc, Exception):
                raise translate(exc, f"{self.uri}: connect") from exc
            raise
        self._link.connected = True

    async def _start_mocap(self) -> None:
        options = self.opts.mocap
        source = self.context.shared(options.key(), lambda: make_source(options))
        await source.start()
        body = options.body or self.vehicle_id
        self._extpos = ExtposSender(source, options, body, self._send_extpos)
        self._extpos.start()

    def _send_extpos(self, p: Vec3, q) -> None:
        bridge = self.bridge
        if bridge is None or bridge.cf is None or bridge.cf.link is None:
            return
        if self._extpos_sending is not None and not self._extpos_sending.done():
            self.extpos_skipped += 1  # the worker is behind: the next frame is newer anyway
            return
        if q is None:
            self._extpos_sending = bridge.submit(bridge.cf.extpos.send_extpos, p.x, p.y, p.z)
        else:
            self._extpos_sending = bridge.submit(bridge.cf.extpos.send_extpose, p.x, p.y, p.z, *q)

    def _position_ok(self) -> bool:
        return self._extpos is None or self._extpos.fresh()

    async def _teardown(self, keep_motors: bool = False) -> None:
        if self._stream is not None:
            await self._stream.stop()
        if self._extpos is not None:
            self._extpos.stop()
        if self.feed is not None:
            self.feed.stop()
        if self.bridge is not None:
            await self.bridge.close(keep_motors)

    async def close(self) -> None:
        if not self._link.should_close():
            return
        flying = self._link.connected and self.feed is not None and self.feed.in_air
        stopped = False
        if flying and self.feed.connected:
            try:
                if self.opts.emergency_stop_on_interrupt:
                    log.warning("%s: closing while in the air: emergency stop", self.vehicle_id)
                    await self._emergency_stop()
                    stopped = True
                elif self._stream is not None and self._stream.running:
                    await self._hold_here()  # without setpoints the firmware would cut the motors
            except HailError as exc:
                log.warning("%s: at close: %s", self.vehicle_id, exc)
        # in the air, the Crazyflie goes on with its last command (a landing, a hover): no zero thrust
        await self._teardown(keep_motors=flying and not stopped)
        self._link.connected = False
        self._samples.end()

    # -- telemetry ---------------------------------------------------------
    def telemetry(self) -> AsyncIterator[Telemetry]:
        return self._samples.stream()

    def _on_link(self, up: bool, detail: str) -> None:
        log.warning("%s: link %s: %s", self.vehicle_id, "back" if up else "lost", detail)

    def stopping_time_s(self, speed_m_s: float) -> float:
        return speed_m_s / self.opts.hold_decel_m_s2

    # -- calls -------------------------------------------------------------
    def _check(self, command: str) -> None:
        self._link.require_connected(command)
        if not self.feed.connected:
            raise LinkError(f"{self.vehicle_id}: {command}: link lost")

    def _refuse_unless_flyable(self, command: str) -> None:
        sup = self.feed.supervisor
        why = sup.refusal(command) if sup is not None else None
        if why is not None:
            raise rejected(command, why)

    async def _call(self, command: str, fn, *args):
        try:
            return await self.bridge.call(fn, *args, what=command)
        except HailError:
            raise
        except Exception as exc:
            raise translate(exc, command) from exc

    def _on_hl_answer(self, cmd: int, ret: int) -> None:
        waiter = self._hl_waiters.get(cmd)
        if waiter is not None and not waiter.done():
            waiter.set_result(ret)

    def _answer_wait_s(self) -> float:
        """How long to wait for an answer before sending again: a few measured round trips, if known."""
        link = self.bridge.link_stats()
        srtt_s = link.rtt.srtt_s if link is not None else None
        return HL_ANSWER_S if srtt_s is None else max(HL_ANSWER_S, 3 * srtt_s)

    async def _high_level(self, command: str, cmd: int, fn, *args) -> None:
        """A high-level command, sent until the firmware answers; its refusal in the firmware's words."""
        loop = asyncio.get_running_loop()
        for attempt in range(1, HL_TRIES + 1):
            waiter = self._hl_waiters[cmd] = loop.create_future()
            try:
                await self._call(command, fn, *args)
                ret = await clock.wait_for(waiter, self._answer_wait_s())
            except asyncio.TimeoutError:
                if not self.feed.connected:
                    raise LinkError(f"{self.vehicle_id}: {command}: link lost") from None
                continue
            finally:
                if self._hl_waiters.get(cmd) is waiter:
                    del self._hl_waiters[cmd]
            if ret == 0:
                return
            # The planner answers 1 to a takeoff unless it is stopped and to a land while it lands: after a
            # resend that is the first copy having taken; and a land while landing is what was asked.
            if ret == 1 and ((cmd == HL_TAKEOFF_2 and attempt > 1) or cmd == HL_LAND_2):
                return
            raise hl_refusal(command, cmd, ret)
        raise LinkError(f"{self.vehicle_id}: {command}: no answer from the high-level commander "
                        f"after {HL_TRIES} tries")

    async def _to_high_level(self, command: str) -> None:
        """Stop the setpoint stream and hand control back to the high-level commander."""
        if self._stream is not None and self._stream.running:
            await self._stream.stop()
            # Not answered, and lost it would leave the setpoints' priority on (every high-level command
            # then accepted, not flown): sent a few times, which is the same as once.
            for _ in range(NOTIFY_COPIES):
                await self._call(f"{command} (notify setpoint stop)",
                                 self.bridge.cf.commander.send_notify_setpoint_stop, 0)

    async def _emergency_stop(self) -> None:
        await self._stream.stop()
        await self._call("emergency stop", self.bridge.cf.supervisor.send_emergency_stop)

    async def _hold_here(self) -> None:
        await self._to_high_level("hold")
        p, v = self.feed.position, self.feed.velocity
        brake_s = max(MIN_GOTO_S * 2.5, v.norm() / self.opts.hold_decel_m_s2)
        stop = p + v.scale(brake_s / 2)  # braking evenly from v covers v * t / 2
        await self._high_level("hold", HL_GO_TO_2, self.bridge.cf.high_level_commander.go_to,
                               stop.x, stop.y, stop.z, math.radians(self.feed.yaw_deg), brake_s, False, False)
        self.feed.target = stop

    # -- commands ----------------------------------------------------------
    def _on_arm_reply(self, success: bool, is_armed: bool) -> None:
        if self._arm_reply is not None and not self._arm_reply.done():
            self._arm_reply.set_result((success, is_armed))

    async def arm(self) -> None:
        self._check("arm")
        if self.feed.armed:
            return  # armed already (in the air, too): nothing to change
        self._refuse_unless_flyable("arm")
        loop = asyncio.get_running_loop()
        self._arm_reply = loop.create_future()
        await self._call("arm", self.bridge.cf.supervisor.send_arming_request, True)
        deadline_s = loop.time() + self.opts.command_timeout_s
        answered_armed = False
        while not self.feed.armed:  # telemetry shows it: the next command is judged on telemetry
            if self._arm_reply.done() and not answered_armed:
                success, answered_armed = self._arm_reply.result()
                if not success:
                    sup = self.feed.supervisor
                    state = f" (state: {sup.words()})" if sup else ""
                    raise rejected("arm", f"the supervisor refused to arm{state}")
            if not self.feed.connected:
                raise LinkError(f"{self.vehicle_id}: arm: link lost")
            if loop.time() >= deadline_s:
                if answered_armed:
                    return  # armed, by its word; telemetry is late
                raise LinkError(f"{self.vehicle_id}: arm: no answer from the supervisor within "
                                f"{self.opts.command_timeout_s:g} s")
            await asyncio.sleep(POLL_S)

    async def takeoff(self, altitude_m: float) -> None:
        self._check("takeoff")
        self._refuse_unless_flyable("takeoff")
        await self._to_high_level("takeoff")
        p = self.feed.position
        duration_s = max(MIN_VERTICAL_S, abs(altitude_m - p.z) / self.opts.takeoff_speed_m_s)
        await self._high_level("takeoff", HL_TAKEOFF_2, self.bridge.cf.high_level_commander.takeoff,
                               altitude_m, duration_s, 0, None)
        self.feed.target = Vec3(p.x, p.y, altitude_m)

    async def land(self) -> None:
        self._check("land")
        try:
            await self._to_high_level("land")
            z = self.feed.position.z
            duration_s = max(MIN_VERTICAL_S, (z - self.opts.ground_z_m) / self.opts.land_speed_m_s)
            await self._high_level("land", HL_LAND_2, self.bridge.cf.high_level_commander.land,
                                   self.opts.ground_z_m, duration_s, 0, None)
        except LinkError as exc:  # it could not be sent (a refusal leaves the vehicle as it was)
            if self.opts.emergency_stop_on_land_failure and self.feed.in_air:
                log.error("%s: land failed (%s): emergency stop", self.vehicle_id, exc)
                self.bridge.submit(self.bridge.cf.supervisor.send_emergency_stop)
            raise
        self.feed.target = Vec3(self.feed.position.x, self.feed.position.y, self.opts.ground_z_m)

    async def goto(self, target: Vec3, speed_m_s: float) -> None:
        target = Vec3(*target)
        if not (speed_m_s > 0 and math.isfinite(speed_m_s)):
            raise CommandRejected(Reason.INVALID, f"speed must be > 0, got {speed_m_s!r}", "goto")
        if not target.is_finite():
            raise CommandRejected(Reason.INVALID, f"target must be finite, got {target!r}", "goto")
        self._check("goto")
        self._refuse_unless_flyable("goto")
        if not self.feed.in_air:
            raise rejected("goto", "not flying (the high-level commander flies from a takeoff)")
        await self._to_high_level("goto")
        duration_s = max(MIN_GOTO_S, self.feed.position.dist(target) / speed_m_s)
        # linear: a straight line at constant speed (the default polynomial peaks near twice the mean)
        await self._high_level("goto", HL_GO_TO_2, self.bridge.cf.high_level_commander.go_to, target.x, target.y,
                               target.z, math.radians(self.feed.yaw_deg), duration_s, False, True)
        self.feed.target = target

    async def set_velocity(self, velocity: Vec3) -> None:
        velocity = Vec3(*velocity)
        if not velocity.is_finite():
            raise CommandRejected(Reason.INVALID, f"velocity must be finite, got {velocity!r}", "set_velocity")
        self._check("set_velocity")
        self._refuse_unless_flyable("set_velocity")
        if not self.feed.in_air:
            raise rejected("set_velocity", "not flying (velocity setpoints on the ground would take off)")
        self._stream.velocity = velocity
        future = self._stream.send_now()
        if future is None:
            raise LinkError(f"{self.vehicle_id}: set_velocity: link closed")
        try:
            await clock.wait_for(asyncio.wrap_future(future), self.opts.command_timeout_s)
        except asyncio.TimeoutError:
            raise LinkError(f"{self.vehicle_id}: set_velocity: not sent within "
                            f"{self.opts.command_timeout_s:g} s") from None
        except HailError:
            raise
        except Exception as exc:
            raise translate(exc, "set_velocity") from exc
        self._stream.start()
        self.feed.target = None

    async def hold(self) -> None:
        self._check("hold")
        if not self.feed.in_air:
            await self._to_high_level("hold")
            return  # on the ground there is nothing to stop
        await self._hold_here()
