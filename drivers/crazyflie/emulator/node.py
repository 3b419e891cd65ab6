"""One emulated Crazyflie on the wire: its UDP link and the CRTP port services.

Ports answered (cflib 0.1.34 drives them through ``Crazyflie.open_link``): link control
(echo; the "source" channel's magic string, which makes cflib ask the protocol version;
the null packet of cflib's scan), platform (protocol version ``PROTOCOL_VERSION``,
firmware version, legacy arming), log (TOC v2, blocks, data), param (TOC v2, read,
write, set-by-name), memory (no memories), the commanders, localization and the
supervisor. Events the firmware would print (locking, disarming) go out on the console
port as text lines.
"""

from __future__ import annotations

import math
import struct
import sys
from collections.abc import Callable
from dataclasses import dataclass, field

from hail.types import Vec3

from . import catalog, commander, crtp
from . import localization as loc
from .link import Faults, UdpLink
from .log_blocks import DATA_CHANNEL, SETTINGS_CHANNEL, Block, LogBlocks
from .timers import Periodic
from .vehicle import Limits, Vehicle

PROTOCOL_VERSION = 12  # current firmware: the supervisor port exists from 12 on
SOURCE_MAGIC = b"Bitcraze Crazyflie"
# link control channels
LINK_ECHO, LINK_SOURCE, LINK_SINK = 0, 1, 2
# platform channels and commands
PLATFORM_COMMAND, VERSION_COMMAND = 0, 1
PLATFORM_REQUEST_ARMING, PLATFORM_REQUEST_CRASH_RECOVERY = 1, 2
VERSION_GET_PROTOCOL, VERSION_GET_FIRMWARE, VERSION_GET_DEVICE_TYPE = 0, 1, 2
# memory
MEM_INFO_CHANNEL, MEM_CMD_INFO_VER, MEM_CMD_INFO_NBR = 0, 0, 1
# supervisor port
SUP_INFO, SUP_COMMAND = 0, 1
SUP_GET_STATE_BITFIELD, SUP_ARM, SUP_RECOVER, SUP_EMERGENCY_STOP, SUP_EMERGENCY_STOP_WATCHDOG = 0x0C, 0x01, 0x02, \
    0x03, 0x04
SUP_RESPONSE = 0x80
SUPERVISOR_TICK_S = 0.1


@dataclass
class NodeConfig:
    index: int  # 0-based; the vehicle's body name is cf<index+1>
    port: int
    start: Vec3
    faults: Faults = field(default_factory=Faults)
    seed: int = 0
    auto_arm: bool = False
    mocap_only: bool = False
    battery_drain_per_s: float = 1.0 / 420
    limits: Limits = field(default_factory=Limits)
    legacy_notify_stop: bool = False

    @property
    def name(self) -> str:
        return f"cf{self.index + 1}"


class CrazyflieNode:
    def __init__(self, cfg: NodeConfig, clock: Callable[[], float], verbose: bool = False):
        self.cfg = cfg
        self.clock = clock
        self.verbose = verbose
        t = clock()
        self.vehicle = Vehicle(cfg.start, t, auto_arm=cfg.auto_arm, mocap_only=cfg.mocap_only,
                               battery_drain_per_s=cfg.battery_drain_per_s, limits=cfg.limits,
                               legacy_notify_stop=cfg.legacy_notify_stop,
                               on_event=self._event)
        self.high_level = commander.HighLevel(self.vehicle)
        self.params = catalog.param_table(
            self.vehicle, cfg.index + 1,
            on_group_mask=lambda g: setattr(self.high_level, "group_mask", g),
            on_stop=lambda: self.vehicle.emergency_stop(self.clock(), "stabilizer.stop"),
            on_reset_estimate=lambda: self.vehicle.reset_estimate(self.clock()))
        self.params["hlCommander.vtoff"].on_write = lambda v: setattr(self.high_level, "takeoff_velocity_m_s", v)
        self.params["hlCommander.vland"].on_write = lambda v: setattr(self.high_level, "land_velocity_m_s", v)
        self.log = LogBlocks(catalog.LOG_TOC, self._block_changed)
        self._block_timers: dict[int, Periodic] = {}
        self.link = UdpLink(self._datagram, cfg.faults, seed=cfg.seed * 1_000_003 + cfg.index, clock=clock)
        self._tick: Periodic | None = None
        self.log_packets = 0

    # -- lifecycle -----------------------------------------------------------------
    async def start(self) -> tuple[str, int]:
        address = await self.link.open(self.cfg.port)
        self._tick = Periodic(lambda: self.vehicle.advance(self.clock()), SUPERVISOR_TICK_S)
        return address

    def close(self) -> None:
        for timer in self._block_timers.values():
            timer.cancel()
        self._block_timers.clear()
        if self._tick is not None:
            self._tick.cancel()
        self.link.close()

    def true_pose(self, t_s: float) -> tuple[Vec3, float]:
        """The true position and yaw (rad) at ``t_s``, for the emulated motion capture."""
        self.vehicle.advance(t_s)
        return self.vehicle.flight.position_at(t_s), math.radians(self.vehicle.yaw.at(t_s))

    # -- output ----------------------------------------------------------------------
    def send(self, port: int, channel: int, data: bytes) -> None:
        self.link.send(crtp.Packet(port, channel, data).encode())

    def _event(self, text: str) -> None:
        if self.verbose:
            print(f"crazyflie {self.cfg.index + 1}: {text}", file=sys.stderr, flush=True)
        line = (f"SUP: {text}\n").encode("ascii", "replace")
        for i in range(0, len(line), crtp.MAX_DATA):
            self.send(crtp.CONSOLE, 0, line[i:i + crtp.MAX_DATA])

    # -- log blocks --------------------------------------------------------------------
    def _block_changed(self, block: Block) -> None:
        timer = self._block_timers.pop(block.ident, None)
        if timer is not None:
            timer.cancel()
        if block.started and self.log.blocks.get(block.ident) is block:
            self._block_timers[block.ident] = Periodic(lambda: self._send_block(block), block.period_ms / 1000.0)

    def _send_block(self, block: Block) -> None:
        t = self.clock()
        values = catalog.Values(catalog.sample(self.vehicle, t))
        self.send(crtp.LOGGING, DATA_CHANNEL, LogBlocks.pack(block, int(t * 1000.0), values))
        self.log_packets += 1

    # -- input -------------------------------------------------------------------------
    def _datagram(self, data: bytes) -> None:
        if crtp.is_null(data):
            self.link.send(data)
            return
        pk = crtp.decode(data)
        if pk is None:
            return
        handler = self._HANDLERS.get(pk.port)
        if handler is not None:
            handler(self, pk.channel, pk.data)

    def _linkctrl(self, channel: int, data: bytes) -> None:
        if channel == LINK_ECHO:
            self.send(crtp.LINKCTRL, LINK_ECHO, data)
        elif channel == LINK_SOURCE:
            self.send(crtp.LINKCTRL, LINK_SOURCE, SOURCE_MAGIC.ljust(crtp.MAX_DATA, b"\0"))

    def _platform(self, channel: int, data: bytes) -> None:
        if not data:
            return
        if channel == VERSION_COMMAND:
            if data[0] == VERSION_GET_PROTOCOL:
                self.send(crtp.PLATFORM, VERSION_COMMAND, bytes((VERSION_GET_PROTOCOL, PROTOCOL_VERSION)))
            elif data[0] == VERSION_GET_FIRMWARE:
                self.send(crtp.PLATFORM, VERSION_COMMAND,
                          bytes((VERSION_GET_FIRMWARE,)) + catalog.FIRMWARE_VERSION.encode("ascii"))
            elif data[0] == VERSION_GET_DEVICE_TYPE:
                self.send(crtp.PLATFORM, VERSION_COMMAND, bytes((VERSION_GET_DEVICE_TYPE,)) + b"CF21SITL")
        elif channel == PLATFORM_COMMAND:
            t = self.clock()
            if data[0] == PLATFORM_REQUEST_ARMING and len(data) >= 2:
                self.vehicle.request_arming(t, bool(data[1]))
            self.send(crtp.PLATFORM, PLATFORM_COMMAND, data)

    def _logging(self, channel: int, data: bytes) -> None:
        if channel == 0:
            reply = self.log.toc.answer(data)
        elif channel == SETTINGS_CHANNEL:
            reply = self.log.answer(data)
        else:
            return
        if reply is not None:
            self.send(crtp.LOGGING, channel, reply)

    def _param(self, channel: int, data: bytes) -> None:
        for ch, reply in self.params.answer(channel, data):
            self.send(crtp.PARAM, ch, reply)

    def _mem(self, channel: int, data: bytes) -> None:
        if channel != MEM_INFO_CHANNEL or not data:
            return
        if data[0] == MEM_CMD_INFO_NBR:
            self.send(crtp.MEM, MEM_INFO_CHANNEL, bytes((MEM_CMD_INFO_NBR, 0)))
        elif data[0] == MEM_CMD_INFO_VER:
            self.send(crtp.MEM, MEM_INFO_CHANNEL, bytes((MEM_CMD_INFO_VER, 1)))

    def _generic_commander(self, channel: int, data: bytes) -> None:
        commander.generic(self.vehicle, self.clock(), channel, data)

    def _rpyt(self, channel: int, data: bytes) -> None:
        commander.legacy_rpyt(self.vehicle, self.clock(), data)

    def _high_level(self, channel: int, data: bytes) -> None:
        reply = self.high_level.answer(self.clock(), data)
        if reply is not None:
            self.send(crtp.SETPOINT_HL, channel, reply)

    def _localization(self, channel: int, data: bytes) -> None:
        msg = loc.decode(channel, data)
        if msg is None:
            return
        t = self.clock()
        if msg.kind == "extpos":
            self.vehicle.external_position(t, msg.position)
        elif msg.kind == "extpose":
            self.vehicle.external_position(t, msg.position, math.degrees(loc.yaw_from_quaternion(msg.quaternion)))
        elif msg.kind == "emergency_stop":
            self.vehicle.emergency_stop(t)
        elif msg.kind == "emergency_stop_watchdog":
            self.vehicle.supervisor.feed_watchdog(t)

    def _supervisor(self, channel: int, data: bytes) -> None:
        if not data:
            return
        t = self.clock()
        cmd = data[0]
        if channel == SUP_INFO and cmd == SUP_GET_STATE_BITFIELD:
            self.vehicle.advance(t)
            bits = self.vehicle.info_bits(t)
            self.send(crtp.SUPERVISOR, SUP_INFO, struct.pack("<BH", SUP_RESPONSE | cmd, bits))
        elif channel == SUP_COMMAND:
            if cmd == SUP_ARM and len(data) >= 2:
                ok = self.vehicle.request_arming(t, bool(data[1]))
                self.send(crtp.SUPERVISOR, SUP_COMMAND,
                          bytes((SUP_RESPONSE | cmd, int(ok), int(self.vehicle.supervisor.armed))))
            elif cmd == SUP_RECOVER:
                self.send(crtp.SUPERVISOR, SUP_COMMAND, bytes((SUP_RESPONSE | cmd, 1, 1)))
            elif cmd == SUP_EMERGENCY_STOP:
                self.vehicle.emergency_stop(t)
            elif cmd == SUP_EMERGENCY_STOP_WATCHDOG:
                self.vehicle.supervisor.feed_watchdog(t)

    _HANDLERS = {
        crtp.LINKCTRL: _linkctrl,
        crtp.PLATFORM: _platform,
        crtp.LOGGING: _logging,
        crtp.PARAM: _param,
        crtp.MEM: _mem,
        crtp.COMMANDER_GENERIC: _generic_commander,
        crtp.COMMANDER: _rpyt,
        crtp.SETPOINT_HL: _high_level,
        crtp.LOCALIZATION: _localization,
        crtp.SUPERVISOR: _supervisor,
    }
