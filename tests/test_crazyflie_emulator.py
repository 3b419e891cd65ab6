"""The Crazyflie emulator: its pure pieces on a fake clock (framing, TOCs and their CRC, log blocks,
params, the high-level commander's timing, the supervisor's refusals, the notify-setpoint-stop rule,
the commander watchdog, the estimate) and, slow, the emulator process over 127.0.0.1 driven by the
real cflib (connect cold and warm, a scripted flight, mocap) and by raw CRTP (faults).

Every cflib connection points its TOC cache at the test's tmp_path.
"""

from __future__ import annotations

import asyncio
import errno
import json
import math
import re
import signal
import socket
import struct
import time

import pytest
from cflib.crazyflie.commander import Commander
from cflib.crazyflie.high_level_commander import HighLevelCommander
from cflib.crazyflie.log import LogTocElement
from cflib.crazyflie.param import ParamTocElement
from crazyflie_harness import (
    CfClient,
    Emulator,
    RawLink,
    free_port_range,
    udp_port_free,
)
from hail_drivers.crazyflie.emulator import catalog, cli, commander, crtp, log_blocks
from hail_drivers.crazyflie.emulator import supervisor as S
from hail_drivers.crazyflie.emulator import toc as T
from hail_drivers.crazyflie.emulator.localization import (
    Estimate,
    quaternion_from_yaw,
    yaw_from_quaternion,
)
from hail_drivers.crazyflie.emulator.params import Param, ParamTable
from hail_drivers.crazyflie.emulator.vehicle import Vehicle

from hail.types import Vec3


# -- framing -------------------------------------------------------------------------------------------------
def test_packets_round_trip_with_port_and_channel_in_the_header():
    pk = crtp.Packet(crtp.LOGGING, 2, b"\x01\x02")
    raw = pk.encode()
    assert raw[0] == (5 << 4) | 0x0C | 2 and raw[1:] == b"\x01\x02"
    assert crtp.decode(raw) == pk
    assert crtp.decode(bytes((0x52,)) + b"x") == crtp.Packet(5, 2, b"x")  # bits 2-3 ignored
    assert crtp.decode(b"") is None
    assert crtp.is_null(b"\xff") and not crtp.is_null(b"\xff\x00")
    with pytest.raises(ValueError):
        crtp.Packet(1, 0, bytes(31)).encode()


# -- TOCs ------------------------------------------------------------------------------------------------------
def _log_toc(*entries):
    return T.Toc("log", [T.Entry(g, n, t) for g, n, t in entries])


def test_the_toc_crc_changes_when_the_toc_changes():
    base = _log_toc(("a", "x", T.LOG_FLOAT), ("a", "y", T.LOG_FLOAT))
    same = _log_toc(("a", "x", T.LOG_FLOAT), ("a", "y", T.LOG_FLOAT))
    assert base.crc == same.crc
    variants = [_log_toc(("a", "x", T.LOG_FLOAT)),
                _log_toc(("a", "x", T.LOG_FLOAT), ("a", "y", T.LOG_FLOAT), ("a", "z", T.LOG_FLOAT)),
                _log_toc(("a", "x", T.LOG_FLOAT), ("a", "w", T.LOG_FLOAT)),
                _log_toc(("a", "x", T.LOG_FLOAT), ("a", "y", T.LOG_INT16)),
                _log_toc(("a", "y", T.LOG_FLOAT), ("a", "x", T.LOG_FLOAT))]
    assert len({base.crc, *(v.crc for v in variants)}) == 1 + len(variants)
    # cflib keys its cache by the CRC alone: the log and param tables must not collide
    assert T.Toc("param", base.entries).crc != base.crc


def test_toc_replies_decode_with_cflibs_own_elements():
    info = catalog.LOG_TOC.answer(bytes((T.CMD_GET_INFO_V2,)))
    cmd, count, crc, blocks, ops = struct.unpack("<BHIBB", info)
    assert (cmd, count, crc, blocks, ops) == (T.CMD_GET_INFO_V2, len(catalog.LOG_TOC), catalog.LOG_TOC.crc, 16, 128)
    names = {}
    for i in range(count):
        item = catalog.LOG_TOC.answer(bytes((T.CMD_GET_ITEM_V2, i & 0xFF, i >> 8)))
        assert item[0] == T.CMD_GET_ITEM_V2 and struct.unpack_from("<H", item, 1)[0] == i
        el = LogTocElement(i, bytearray(item[3:]))
        names[f"{el.group}.{el.name}"] = el.ctype
    assert names["stateEstimate.x"] == "float" and names["pm.vbat"] == "float"
    assert names["supervisor.info"] == "uint16_t" and names["pm.state"] == "int8_t"
    assert catalog.LOG_TOC.answer(bytes((T.CMD_GET_ITEM_V2, 0xFF, 0x7F))) == bytes((T.CMD_GET_ITEM_V2,))

    table = catalog.param_table(Vehicle(Vec3()), 1, lambda g: None, lambda: None, lambda: None)
    _, pcount, pcrc = struct.unpack("<BHI", table.toc.answer(bytes((T.CMD_GET_INFO_V2,))))
    assert pcount == len(table.params) and pcrc == table.toc.crc != catalog.LOG_TOC.crc
    elements = {}
    for i in range(pcount):
        item = table.toc.answer(bytes((T.CMD_GET_ITEM_V2, i & 0xFF, i >> 8)))
        el = ParamTocElement(i, bytearray(item[3:]))
        elements[f"{el.group}.{el.name}"] = el
    assert elements["commander.enHighLevel"].ctype == "uint8_t"
    assert elements["firmware.revision0"].access == ParamTocElement.RO_ACCESS
    assert elements["stabilizer.estimator"].access == ParamTocElement.RW_ACCESS
    assert not any(e.extended for e in elements.values())  # no extended-type round trips at connect


# -- log blocks ----------------------------------------------------------------------------------------------
def _v2(*ops):
    return b"".join(struct.pack("<BH", t, i) for t, i in ops)


def test_log_blocks_create_append_start_stop_delete_and_their_errors():
    changes = []
    blocks = log_blocks.LogBlocks(catalog.LOG_TOC, lambda b: changes.append((b.ident, b.started)))
    x = catalog.LOG_TOC.index("stateEstimate.x")
    info = catalog.LOG_TOC.index("supervisor.info")
    create = bytes((log_blocks.CMD_CREATE_V2, 1)) + _v2((T.LOG_FLOAT, x))
    assert blocks.answer(create) == bytes((log_blocks.CMD_CREATE_V2, 1, 0))
    assert blocks.answer(create) == bytes((log_blocks.CMD_CREATE_V2, 1, errno.EEXIST))
    assert blocks.answer(bytes((log_blocks.CMD_APPEND_V2, 1)) + _v2((T.LOG_UINT16, info))) == bytes((7, 1, 0))
    assert blocks.answer(bytes((log_blocks.CMD_APPEND_V2, 9)) + _v2((T.LOG_UINT16, info)))[2] == errno.ENOENT
    assert blocks.answer(bytes((log_blocks.CMD_CREATE_V2, 2)) + _v2((T.LOG_FLOAT, 999)))[2] == errno.ENOENT
    too_big = bytes((log_blocks.CMD_CREATE_V2, 3)) + _v2(*[(T.LOG_FLOAT, x)] * 7)  # 28 bytes > 26
    assert blocks.answer(too_big)[2] == errno.E2BIG and 3 not in blocks.blocks
    assert blocks.answer(bytes((log_blocks.CMD_START, 1, 5))) == bytes((log_blocks.CMD_START, 1, 0))
    assert blocks.blocks[1].period_ms == 50 and changes[-1] == (1, True)
    assert blocks.answer(bytes((log_blocks.CMD_STOP, 1))) == bytes((log_blocks.CMD_STOP, 1, 0))
    assert changes[-1] == (1, False)
    assert blocks.answer(bytes((log_blocks.CMD_START, 4, 5)))[2] == errno.ENOENT
    assert blocks.answer(bytes((log_blocks.CMD_DELETE, 1))) == bytes((log_blocks.CMD_DELETE, 1, 0))
    assert blocks.answer(bytes((log_blocks.CMD_DELETE, 1)))[2] == errno.ENOENT
    for i in range(16):
        assert blocks.answer(bytes((log_blocks.CMD_CREATE_V2, 10 + i)) + _v2((T.LOG_UINT8, x)))[2] == 0
    assert blocks.answer(bytes((log_blocks.CMD_CREATE_V2, 40)) + _v2((T.LOG_UINT8, x)))[2] == errno.ENOMEM
    assert blocks.answer(bytes((log_blocks.CMD_RESET, 0))) == bytes((log_blocks.CMD_RESET, 0, 0))
    assert blocks.blocks == {}
    assert blocks.answer(bytes((0x55, 1)))[2] == errno.ENOEXEC


def test_a_log_data_packet_has_the_24_bit_timestamp_then_each_value_as_asked():
    block = log_blocks.Block(7, [(0, T.LOG_FLOAT), (1, T.LOG_UINT16), (2, T.LOG_INT8), (3, T.LOG_FP16)])
    data = log_blocks.LogBlocks.pack(block, 0x1234567, [1.5, 70000.0, -3.7, 2.5])
    assert data[0] == 7 and data[1:4] == bytes((0x67, 0x45, 0x23))  # wraps at 24 bits
    f, u16, i8, h = struct.unpack("<fHbe", data[4:])
    assert (f, u16, i8, h) == (1.5, 65535, -3, 2.5)  # saturated, truncated toward zero
    assert len(data) == 4 + block.size


# -- params --------------------------------------------------------------------------------------------------
def test_param_read_write_and_set_by_name_replies():
    written = []
    table = ParamTable([Param("g", "a", T.PARAM_UINT8, 3), Param("g", "ro", T.PARAM_UINT32, 9, read_only=True),
                        Param("g", "f", T.PARAM_FLOAT, 0.5, on_write=written.append)])
    assert table.answer(1, b"\x00\x00") == [(1, b"\x00\x00\x00\x03")]
    assert table.answer(1, b"\x09\x00") == [(1, b"\x09\x00" + bytes((errno.ENOENT,)))]
    assert table.answer(2, b"\x02\x00" + struct.pack("<f", 2.25)) == [(2, b"\x02\x00" + struct.pack("<f", 2.25))]
    assert written == [2.25] and table.get("g.f") == 2.25
    assert table.answer(2, b"\x01\x00" + struct.pack("<L", 5)) == [(2, b"\x01\x00" + struct.pack("<L", 9))]
    reply = table.answer(3, b"\x00g\x00a\x00" + bytes((T.PARAM_UINT8, 42)))
    assert reply == [(3, b"\x00g\x00a\x00\x00"), (3, struct.pack("<BHB", 1, 0, 42))]
    assert table.answer(3, b"\x00g\x00nope\x00" + bytes((T.PARAM_UINT8, 1)))[0][1][-1] == errno.ENOENT


# -- the high-level commander on a fake clock ---------------------------------------------------------------------
def _flying(t0: float = 0.0, height: float = 1.0) -> Vehicle:
    v = Vehicle(Vec3(), t0)
    assert v.request_arming(t0, True)
    assert v.takeoff(t0, height, None, 2.0) == 0
    v.advance(t0 + 2.0)
    return v


def test_takeoff_and_go_to_arrive_exactly_at_their_duration():
    v = Vehicle(Vec3(1.0, 2.0, 0.0), 10.0)
    assert v.request_arming(10.0, True)
    assert v.takeoff(10.0, 1.5, None, 3.0) == 0
    assert v.estimated(11.5)[0] == pytest.approx(Vec3(1.0, 2.0, 0.75), abs=1e-9)  # symmetric: half way at half time
    assert v.estimated(12.9)[0].z < 1.5
    assert v.estimated(13.0) == (Vec3(1.0, 2.0, 1.5), Vec3())
    assert v.takeoff(13.0, 2.0, None, 1.0) == 1  # the planner takes off only when stopped
    assert v.go_to(14.0, Vec3(4.0, 6.0, 1.5), 90.0, 2.5) == 0
    assert v.estimated(16.45)[0] != Vec3(4.0, 6.0, 1.5)
    assert v.estimated(16.5) == (Vec3(4.0, 6.0, 1.5), Vec3())
    assert v.yaw.at(16.5) == pytest.approx(90.0)
    # peak speed of the 7th-order rest-to-rest polynomial: 35/16 of the average
    peak = max(v.estimated(14.0 + k * 0.01)[1].norm() for k in range(251))
    assert peak == pytest.approx(35 / 16 * 5.0 / 2.5, rel=0.02)
    assert v.go_to(17.0, Vec3(1.0, 0.0, 0.0), 0.0, 1.0, relative=True, linear=True) == 0
    assert v.estimated(17.5)[1] == pytest.approx(Vec3(1.0, 0.0, 0.0))  # linear: constant speed
    assert v.estimated(18.0)[0] == Vec3(5.0, 6.0, 1.5)


def test_land_touches_down_at_its_duration_and_stops_the_motors():
    v = _flying()
    assert v.land(3.0, 0.0, None, 2.0) == 0
    assert v.land(3.5, 0.0, None, 2.0) == 1  # already landing
    v.advance(5.0)
    assert not v.flight.in_air and v.estimated(5.0)[0] == Vec3(0.0, 0.0, 0.0)
    assert not v.motors_on and v.hl_state == "idle"
    bits = v.info_bits(5.5)
    assert bits & S.IS_FLYING and bits & S.IS_ARMED  # the firmware's 2 s flying hysteresis
    v.advance(7.5)
    assert not v.info_bits(7.5) & S.IS_FLYING
    v.advance(10.6)  # 3 s landed: disarmed
    assert not v.info_bits(10.6) & S.IS_ARMED and v.info_bits(10.6) & S.CAN_BE_ARMED


def test_an_unarmed_takeoff_is_planned_but_the_vehicle_stays_on_the_ground():
    v = Vehicle(Vec3(), 0.0)
    assert v.info_bits(0.0) & S.CAN_BE_ARMED and not v.info_bits(0.0) & S.CAN_FLY
    assert v.takeoff(0.0, 1.0, None, 1.0) == 0  # the firmware answers 0 ...
    v.advance(2.0)
    assert v.estimated(2.0)[0] == Vec3() and not v.flight.in_air  # ... and the motors stay off
    assert v.info_bits(2.0) & S.HL_CONTROL_ACTIVE


def test_supervisor_refusals_emergency_stop_locks_and_the_vehicle_falls():
    v = _flying()
    v.emergency_stop(3.0)
    assert v.info_bits(3.0) & S.IS_LOCKED and not v.info_bits(3.0) & (S.IS_ARMED | S.CAN_BE_ARMED | S.CAN_FLY)
    fall_s = math.sqrt(2 * 1.0 / 9.81)
    v.advance(3.0 + fall_s + 0.01)
    assert not v.flight.in_air and v.truth(3.5)[0].z == 0.0
    assert not v.request_arming(4.0, True)  # locked until a reboot
    assert v.takeoff(4.0, 1.0, None, 1.0) == 0 and v.estimated(6.0)[0].z == 0.0  # planned, not flown
    assert v.request_arming(4.0, False)  # disarming what is disarmed succeeds


def test_an_auto_arming_crazyflie_arms_itself_and_stays_armed_after_landing():
    v = Vehicle(Vec3(), 0.0, auto_arm=True)
    v.advance(0.1)
    assert v.info_bits(0.1) & S.IS_ARMED and v.info_bits(0.1) & S.IS_AUTO_ARMED
    assert v.takeoff(0.1, 1.0, None, 1.0) == 0
    assert v.land(1.1, 0.0, None, 1.0) == 0
    v.advance(40.0)
    assert v.supervisor.armed and not v.flight.in_air


def test_armed_without_flying_disarms_after_the_preflight_timeout():
    v = Vehicle(Vec3(), 0.0)
    assert v.request_arming(0.0, True) and v.request_arming(1.0, True)
    v.advance(29.0)
    assert v.supervisor.armed
    v.advance(30.2)
    assert not v.supervisor.armed


def test_a_high_level_command_after_setpoints_is_ignored_until_notify_setpoint_stop():
    v = _flying()
    for k in range(10):  # 0.5 m/s east for 1 s, streamed at 10 Hz
        v.setpoint_velocity(3.0 + k * 0.1, Vec3(0.5, 0.0, 0.0), 0.0)
    assert v.go_to(4.0, Vec3(0.0, 3.0, 1.0), 0.0, 1.0) == 0  # answered ...
    v.setpoint_velocity(4.0, Vec3(0.5, 0.0, 0.0), 0.0)
    assert v.estimated(4.4)[0] == pytest.approx(Vec3(0.7, 0.0, 1.0))  # ... but not flown
    v.notify_setpoint_stop(4.4, 100)
    assert v.go_to(4.45, Vec3(0.0, 3.0, 1.0), 0.0, 1.5) == 0
    assert v.estimated(5.95) == (Vec3(0.0, 3.0, 1.0), Vec3())


def test_notify_setpoint_stop_without_a_high_level_command_cuts_the_motors():
    v = _flying()
    v.setpoint_velocity(3.0, Vec3(0.0, 0.0, 0.0), 0.0)
    v.notify_setpoint_stop(3.1, 200)  # current firmware ignores remain_valid_ms
    v.advance(3.105)
    assert v.motors_on
    v.advance(3.111)
    assert not v.motors_on  # the stopped high-level commander's next step: motors off
    v.advance(4.0)
    assert not v.flight.in_air
    legacy = Vehicle(Vec3(), 0.0, legacy_notify_stop=True)
    legacy.request_arming(0.0, True)
    legacy.takeoff(0.0, 1.0, None, 1.0)
    legacy.setpoint_velocity(3.0, Vec3(0.0, 0.0, 0.0), 0.0)
    legacy.notify_setpoint_stop(3.1, 200)
    legacy.advance(3.25)
    assert legacy.motors_on  # older firmware: the last setpoint stays valid for remain_valid_ms
    legacy.advance(3.31)
    assert not legacy.motors_on


def test_the_commander_watchdog_levels_out_then_locks():
    v = _flying()
    v.setpoint_velocity(3.0, Vec3(1.0, 0.0, 0.5), 0.0)
    v.advance(3.4)
    assert v.estimated(3.4)[1] == Vec3(1.0, 0.0, 0.5)
    v.advance(3.6)  # older than 0.5 s: level out, height kept, coasting on
    p, vel = v.estimated(3.6)
    assert vel == Vec3(1.0, 0.0, 0.0) and p.z == pytest.approx(1.25)
    v.advance(5.1)  # older than 2 s: locked, motors off
    assert v.supervisor.locked and not v.motors_on
    v.advance(6.0)
    assert not v.flight.in_air


def test_commander_packets_built_by_cflib_are_decoded_and_answered():
    class FakeCf:
        class platform:
            @staticmethod
            def get_protocol_version():
                return 12

        def __init__(self):
            self.packets = []

        def send_packet(self, pk, **kw):
            self.packets.append((pk.port, pk.channel, bytes(pk.data)))

    fake = FakeCf()
    hlc, cmd = HighLevelCommander(fake), Commander(fake)
    v = Vehicle(Vec3(), 0.0)
    hl = commander.HighLevel(v)
    v.request_arming(0.0, True)
    hlc.takeoff(0.8, 2.0)
    port, ch, data = fake.packets[-1]
    assert port == crtp.SETPOINT_HL
    assert hl.answer(0.0, data) == data[:3] + b"\x00"
    hlc.go_to(1.0, -1.0, 0.8, math.pi / 2, 4.0)
    assert hl.answer(2.0, fake.packets[-1][2])[3] == 0
    assert v.estimated(6.0)[0] == pytest.approx(Vec3(1.0, -1.0, 0.8), abs=1e-6)
    assert v.yaw.at(6.0) == pytest.approx(90.0)
    hlc.set_group_mask(0b10)
    hl.answer(6.0, fake.packets[-1][2])
    hlc.go_to(0.0, 0.0, 0.8, 0.0, 1.0, group_mask=0b01)  # another group: answered 0, ignored
    assert hl.answer(6.0, fake.packets[-1][2])[3] == 0 and v.estimated(7.5)[0].x == pytest.approx(1.0)
    assert hl.answer(6.0, bytes((99, 0)))[3] == errno.ENOEXEC
    cmd.send_velocity_world_setpoint(0.2, 0.0, 0.0, 10.0)
    port, ch, data = fake.packets[-1]
    commander.generic(v, 8.0, ch, data)
    assert v.estimated(8.4)[1] == pytest.approx(Vec3(0.2, 0.0, 0.0)) and v.yaw.at(8.4) == pytest.approx(94.0)
    cmd.send_hover_setpoint(0.0, 0.3, 0.0, 1.3)  # body frame: at yaw 94 deg, +y is west
    commander.generic(v, 8.4, fake.packets[-1][1], fake.packets[-1][2])
    _, vel = v.estimated(8.5)
    assert vel.x == pytest.approx(-0.3 * math.sin(math.radians(94.0)), abs=1e-6) and vel.z == pytest.approx(1.0)
    cmd.send_notify_setpoint_stop(50)
    commander.generic(v, 9.2, fake.packets[-1][1], fake.packets[-1][2])
    assert v.source == "relaxed"
    cmd.send_position_setpoint(0.0, 0.0, 1.0, 0.0)
    commander.generic(v, 9.3, fake.packets[-1][1], fake.packets[-1][2])
    assert v.source == "low-level" and v.target == Vec3(0.0, 0.0, 1.0)


# -- the estimate ------------------------------------------------------------------------------------------------
def test_a_mocap_only_estimate_starts_at_the_origin_follows_extpos_and_goes_stale():
    v = Vehicle(Vec3(2.0, 1.0, 0.0), 0.0, mocap_only=True)
    assert v.estimated(0.0)[0] == Vec3() and v.estimate.variance_m2(0.0) == 100.0
    v.external_position(0.1, Vec3(2.5, 1.0, 0.0))
    assert v.estimated(0.2)[0] == Vec3(2.5, 1.0, 0.0) and v.estimate.variance_m2(0.2) < 1e-3
    assert v.estimate.valid(0.6) and not v.estimate.valid(0.61)
    assert v.estimate.variance_m2(1.6) == pytest.approx(1.0, abs=1e-3)
    # commands are in the estimate's frame: the truth flies 0.5 m west of the target
    v.request_arming(1.0, True)
    v.external_position(1.0, Vec3(2.5, 1.0, 0.0))
    v.takeoff(1.0, 1.0, None, 1.0)
    v.go_to(2.0, Vec3(3.0, 1.0, 1.0), 0.0, 1.0)
    assert v.estimated(3.0)[0] == pytest.approx(Vec3(3.0, 1.0, 1.0)) and v.truth(3.0)[0].x == pytest.approx(2.5)
    assert Estimate(False, Vec3(5, 5, 0)).to_estimate(Vec3(5, 5, 0)) == Vec3(5, 5, 0)
    # a pose's orientation sets the estimated yaw; yaw commands are flown in the estimate's frame
    q = quaternion_from_yaw(math.radians(30.0))
    assert math.degrees(yaw_from_quaternion(q)) == pytest.approx(30.0)
    v.external_position(3.0, v.estimated(3.0)[0], math.degrees(yaw_from_quaternion(q)))
    assert v.estimated_yaw(3.0) == pytest.approx(30.0) and v.yaw.at(3.0) == pytest.approx(0.0)
    v.go_to(3.0, Vec3(3.0, 1.0, 1.0), 90.0, 1.0)
    assert v.estimated_yaw(4.0) == pytest.approx(90.0) and v.yaw.at(4.0) == pytest.approx(60.0)


# -- command line ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("argv", [["--count", "0"], ["--loss", "1.5"], ["--base-port", "65535", "--count", "2"],
                                  ["--start", "1,2", "--start", "3,4"], ["--start", "x,1"],
                                  ["--mocap-port", "19851", "--count", "3"], ["--latency-ms", "-1"],
                                  ["--drop-link-after", "nan"], ["--mocap-rate-hz", "0"]])
def test_bad_options_exit_2(argv, capsys):
    assert cli.main(argv) == 2
    assert "hail: error:" in capsys.readouterr().err


def test_configs_place_the_vehicles_and_their_ports():
    args = cli.build_parser().parse_args(["--count", "3", "--base-port", "20000", "--start", "1,2,0.5",
                                          "--spacing", "2", "--mocap-port", "21000"])
    cfgs = cli.configs(args)
    assert [c.port for c in cfgs] == [20000, 20001, 20002]
    assert [c.start for c in cfgs] == [Vec3(1, 2, 0.5), Vec3(2, 0, 0), Vec3(4, 0, 0)]
    assert [c.name for c in cfgs] == ["cf1", "cf2", "cf3"] and all(c.mocap_only for c in cfgs)


# -- the emulator process (slow) ----------------------------------------------------------------------------------
def _toc_item_requests(client: CfClient) -> int:
    return sum(1 for port, ch, data in client.sent
               if port in (crtp.LOGGING, crtp.PARAM) and ch == 0 and data[:1] == bytes((T.CMD_GET_ITEM_V2,)))


@pytest.mark.slow
def test_cflib_fully_connects_cold_then_warm_from_its_toc_cache(tmp_path):
    params = catalog.param_table(Vehicle(Vec3()), 1, lambda g: None, lambda: None, lambda: None)
    with Emulator() as emu:
        cold = CfClient(emu.uri(), tmp_path)
        try:
            cf = cold.cf
            assert cf.platform.get_protocol_version() == 12
            assert len(cf.log.toc.toc["stateEstimate"]) >= 7 and "info" in cf.log.toc.toc["supervisor"]
            assert int(cf.param.get_value("firmware.revision0")) == catalog.FIRMWARE_REVISION0
            assert int(cf.param.get_value("stabilizer.estimator")) == 2
            assert _toc_item_requests(cold) == len(catalog.LOG_TOC) + len(params.params)  # every item, once
        finally:
            cold.close()
        cached = sorted(p.name for p in tmp_path.glob("*.json"))
        assert cached == sorted(f"{crc:08X}.json" for crc in (catalog.LOG_TOC.crc, params.toc.crc))
        warm = CfClient(emu.uri(), tmp_path)
        try:
            assert _toc_item_requests(warm) == 0  # both TOCs came from the cache
            assert int(warm.cf.param.get_value("firmware.revision0")) == catalog.FIRMWARE_REVISION0
        finally:
            warm.close()


def _wait(samples, pred, timeout_s: float):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if samples and pred(samples[-1][1]):
            return samples[-1]
        time.sleep(0.01)
    raise AssertionError(f"not reached in {timeout_s} s: last sample {samples[-1] if samples else None}")


POSE = ["stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "supervisor.info"]


@pytest.mark.slow
def test_a_plain_cflib_script_flies_connect_log_arm_takeoff_go_to_land(tmp_path):
    with Emulator(["--start", "0.5,-0.5"]) as emu:
        client = CfClient(emu.uri(), tmp_path)
        try:
            cf = client.cf
            samples = client.log(POSE, 50)  # 20 Hz
            _wait(samples, lambda d: True, 2.0)
            assert samples[-1][1]["stateEstimate.x"] == pytest.approx(0.5)
            cf.high_level_commander.takeoff(1.0, 1.0)  # not armed: the motors stay off
            time.sleep(1.2)
            assert samples[-1][1]["stateEstimate.z"] == 0.0
            cf.high_level_commander.stop()
            cf.supervisor.send_arming_request(True)
            _wait(samples, lambda d: d["supervisor.info"] & S.IS_ARMED, 2.0)
            cf.high_level_commander.takeoff(1.0, 1.5)
            _wait(samples, lambda d: d["stateEstimate.z"] == pytest.approx(1.0, abs=1e-6), 4.0)
            start = len(samples)
            duration_s = 2.0
            cf.high_level_commander.go_to(2.0, 1.0, 1.0, 0.0, duration_s)
            # the polynomial ends flat: only the target itself (exact in float32) counts as arrived
            at_target = lambda d: (d["stateEstimate.x"], d["stateEstimate.y"]) == (2.0, 1.0)
            _wait(samples, at_target, 5.0)
            flight = samples[start - 1:]
            moved = [i for i, (_, d) in enumerate(flight) if d["stateEstimate.x"] != 0.5]
            departed_ms = flight[moved[0] - 1][0]  # the last sample still at the start
            arrived_ms = next(ts for ts, d in flight if at_target(d))
            # the vehicle's own clock (log timestamps): arrival d after the command, within two log periods
            assert duration_s - 0.01 <= (arrived_ms - departed_ms) / 1000.0 <= duration_s + 0.15
            # the position follows the smooth path: monotone along the line and never past the target
            # (to within the micrometres the segments stray from the polynomial between its knots)
            xs = [d["stateEstimate.x"] for _, d in flight]
            assert all(b >= a - 1e-5 for a, b in zip(xs, xs[1:])) and max(xs) <= 2.0 + 1e-5
            ts = [t for t, _ in samples]
            assert all(0 < b - a < 200 for a, b in zip(ts, ts[1:]))  # 20 Hz, none lost on loopback
            cf.high_level_commander.land(0.0, 1.5)
            _wait(samples, lambda d: d["stateEstimate.z"] == 0.0, 4.0)
            assert samples[-1][1]["stateEstimate.x"] == pytest.approx(2.0, abs=1e-4)
        finally:
            client.close()


@pytest.mark.slow
def test_velocity_setpoints_then_go_to_needs_notify_setpoint_stop(tmp_path):
    with Emulator() as emu:
        client = CfClient(emu.uri(), tmp_path)
        try:
            cf = client.cf
            samples = client.log(POSE, 20)
            cf.supervisor.send_arming_request(True)
            cf.high_level_commander.takeoff(1.0, 1.0)
            _wait(samples, lambda d: d["stateEstimate.z"] == pytest.approx(1.0, abs=1e-6), 3.0)
            for _ in range(10):
                cf.commander.send_velocity_world_setpoint(0.5, 0.0, 0.0, 0.0)
                time.sleep(0.05)
            cf.high_level_commander.go_to(0.0, 1.0, 1.0, 0.0, 0.5)  # ignored: the setpoints hold the priority
            cf.commander.send_velocity_world_setpoint(0.0, 0.0, 0.0, 0.0)
            time.sleep(0.6)
            assert samples[-1][1]["stateEstimate.y"] == 0.0 and samples[-1][1]["stateEstimate.x"] > 0.1
            cf.commander.send_notify_setpoint_stop(200)
            cf.high_level_commander.go_to(0.0, 1.0, 1.0, 0.0, 0.5)
            _wait(samples, lambda d: (d["stateEstimate.x"], d["stateEstimate.y"]) == (0.0, 1.0), 2.0)
        finally:
            client.close()


def _counters(stderr: str) -> list[tuple[int, int, int, int]]:
    """(sent, dropped out, received, dropped in) of each link, from the emulator's exit report."""
    pattern = r"sent (\d+) \(dropped (\d+)\), received (\d+) \(dropped (\d+)\)"
    return [tuple(int(g) for g in m.groups()) for m in re.finditer(pattern, stderr)]


def _echo_replies(link: RawLink, n: int) -> int:
    got = 0
    for i in range(n):
        link.send(crtp.LINKCTRL, 0, struct.pack("<I", i))
        if link.recv(0.02) is not None:
            got += 1
    return got


@pytest.mark.slow
def test_loss_drops_the_configured_fraction_each_way_and_logging_goes_on():
    with Emulator(["--loss", "0.1", "--seed", "7"]) as emu:
        link = RawLink(emu.base_port)
        try:
            n = 1000
            got = _echo_replies(link, n)
            assert 0.81 * n - 45 <= got <= 0.81 * n + 45  # 0.9 in x 0.9 out, about 3 sigma
            # a log block set up with resends streams on, short of the packets lost on the way out
            x = catalog.LOG_TOC.index("stateEstimate.x")
            ok = lambda cmd: (lambda pk: pk[0] == crtp.LOGGING and pk[1] == 1 and pk[2][0] == cmd)
            assert link.request(crtp.LOGGING, 1, bytes((log_blocks.CMD_RESET,)), ok(log_blocks.CMD_RESET))
            create = bytes((log_blocks.CMD_CREATE_V2, 1)) + struct.pack("<BH", T.LOG_FLOAT, x)
            assert link.request(crtp.LOGGING, 1, create, ok(log_blocks.CMD_CREATE_V2))[2][2] in (0, errno.EEXIST)
            assert link.request(crtp.LOGGING, 1, bytes((log_blocks.CMD_START, 1, 1)), ok(log_blocks.CMD_START))
            t_end = time.monotonic() + 2.0
            stamps = []
            while time.monotonic() < t_end:
                pk = link.recv(0.1)
                if pk and pk[0] == crtp.LOGGING and pk[1] == 2:
                    stamps.append(pk[2][1] | pk[2][2] << 8 | pk[2][3] << 16)
            span_ms = stamps[-1] - stamps[0]
            expected = span_ms / 10.0 + 1  # 100 Hz
            assert 0.9 * expected - 25 <= len(stamps) <= 0.9 * expected + 25
        finally:
            link.close()
    sent, dropped_out, received, dropped_in = _counters(emu.stderr)[0]
    assert dropped_out / (sent + dropped_out) == pytest.approx(0.1, abs=0.03)
    assert dropped_in / (received + dropped_in) == pytest.approx(0.1, abs=0.03)


@pytest.mark.slow
def test_drop_link_after_silences_both_ways():
    with Emulator(["--drop-link-after", "1.5"]) as emu:
        link = RawLink(emu.base_port)
        try:
            assert _echo_replies(link, 20) == 20
            deadline = time.monotonic() + 5.0
            while _echo_replies(link, 1) and time.monotonic() < deadline:
                pass  # until the drop
            assert _echo_replies(link, 30) == 0
        finally:
            link.close()
    sent, _, received, dropped_in = _counters(emu.stderr)[0]
    assert dropped_in >= 30 and sent == received  # what came in after the drop got no answer


@pytest.mark.slow
def test_every_crazyflie_of_one_process_answers_on_its_own_port():
    with Emulator(count=3) as emu:
        links = [RawLink(p) for p in emu.ports]
        try:
            for i, link in enumerate(links):
                pk = link.request(crtp.PARAM, 1, struct.pack("<H", 6), lambda pk: pk[0] == crtp.PARAM)
                assert struct.unpack("<L", pk[2][3:7])[0] == i + 1  # cpu.id2: the vehicle's serial
        finally:
            for link in links:
                link.close()
        assert len([line for line in emu.lines if line.startswith("crazyflie ")]) == 3
        assert emu.stop(signal.SIGTERM) == 0  # SIGTERM is a clean stop too
        assert all(udp_port_free(p) for p in emu.ports)


@pytest.mark.slow
def test_mocap_streams_true_poses_and_extpos_steers_the_estimate(tmp_path):
    base_port = free_port_range(3)
    mocap_port = base_port + 2  # the two Crazyflies take the two ports before it
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", mocap_port))
    sock.settimeout(2.0)
    try:
        with Emulator(["--mocap-port", str(mocap_port), "--start", "1,2", "--start=-1,0"], count=2,
                      base_port=base_port) as emu:
            frames = [json.loads(sock.recv(4096)) for _ in range(20)]
            assert all(set(f["bodies"]) == {"cf1", "cf2"} for f in frames)
            assert frames[-1]["bodies"]["cf1"] == [1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0]
            assert frames[-1]["bodies"]["cf2"][:3] == [-1.0, 0.0, 0.0]
            ts = [f["t"] for f in frames]
            assert all(b > a for a, b in zip(ts, ts[1:]))
            client = CfClient(emu.uri(0), tmp_path)
            try:
                samples = client.log(["stateEstimate.x", "stateEstimate.y", "kalman.varPX"], 20)
                _wait(samples, lambda d: True, 2.0)
                assert samples[-1][1]["stateEstimate.x"] == 0.0  # mocap-only: the filter starts at the origin
                assert samples[-1][1]["kalman.varPX"] >= 1.0
                for _ in range(10):
                    body = json.loads(sock.recv(4096))["bodies"]["cf1"]
                    client.cf.extpos.send_extpos(body[0] + 0.25, body[1], body[2])
                _wait(samples, lambda d: d["stateEstimate.x"] == pytest.approx(1.25) and d["kalman.varPX"] < 1e-3, 1.0)
                assert samples[-1][1]["stateEstimate.y"] == pytest.approx(2.0)
                _wait(samples, lambda d: d["kalman.varPX"] > 0.1, 2.0)  # no extpos for 0.5 s: invalid
            finally:
                client.close()
    finally:
        sock.close()


# -- one node and its link in-process (fast: real loopback sockets, no waiting on flight) --------------------------
class _Client(asyncio.DatagramProtocol):
    def __init__(self):
        self.got: asyncio.Queue = asyncio.Queue()

    def datagram_received(self, data, addr):
        self.got.put_nowait(data)


async def _node_and_client(**cfg):
    from hail_drivers.crazyflie.emulator.node import CrazyflieNode, NodeConfig
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    port = free_port_range(1)
    node = CrazyflieNode(NodeConfig(index=2, port=port, start=Vec3(1.0, 0.0, 0.0), **cfg), lambda: loop.time() - t0)
    await node.start()
    transport, client = await loop.create_datagram_endpoint(_Client, remote_addr=("127.0.0.1", port))
    return node, transport, client


async def _ask(transport, client, port: int, channel: int, data: bytes) -> tuple[int, int, bytes]:
    transport.sendto(crtp.Packet(port, channel, data).encode())
    pk = crtp.decode(await asyncio.wait_for(client.got.get(), 2.0))
    return pk.port, pk.channel, pk.data


@pytest.mark.realtime
async def test_the_node_answers_each_port_as_cflib_expects():
    node, transport, client = await _node_and_client()
    try:
        port, ch, data = await _ask(transport, client, crtp.LINKCTRL, 1, b"\x00")
        assert (port, ch) == (crtp.LINKCTRL, 1) and data[:18] == b"Bitcraze Crazyflie"
        assert await _ask(transport, client, crtp.LINKCTRL, 0, b"ping") == (crtp.LINKCTRL, 0, b"ping")
        assert await _ask(transport, client, crtp.PLATFORM, 1, b"\x00") == (crtp.PLATFORM, 1, b"\x00\x0c")
        assert (await _ask(transport, client, crtp.MEM, 0, b"\x01"))[2] == b"\x01\x00"
        port, ch, data = await _ask(transport, client, crtp.SUPERVISOR, 0, b"\x0c")
        assert data[0] == 0x8C and struct.unpack("<H", data[1:])[0] & S.CAN_BE_ARMED
        assert (await _ask(transport, client, crtp.SUPERVISOR, 1, b"\x01\x01"))[2] == b"\x81\x01\x01"
        takeoff = struct.pack("<BBff?f", commander.HL_TAKEOFF_2, 0, 1.0, 0.0, True, 1.0)
        assert (await _ask(transport, client, crtp.SETPOINT_HL, 0, takeoff))[2] == takeoff[:3] + b"\x00"
        assert node.vehicle.hl_state == "flying" and node.vehicle.flight.in_air
        ident = node.params.toc.index("cpu.id2")
        assert (await _ask(transport, client, crtp.PARAM, 1, struct.pack("<H", ident)))[2] == \
            struct.pack("<HBL", ident, 0, 3)
        transport.sendto(b"\xff")
        assert await asyncio.wait_for(client.got.get(), 2.0) == b"\xff"  # cflib's scan probe
        x = catalog.LOG_TOC.index("stateEstimate.x")
        create = bytes((log_blocks.CMD_CREATE_V2, 5)) + struct.pack("<BH", T.LOG_FLOAT, x)
        assert (await _ask(transport, client, crtp.LOGGING, 1, create))[2] == bytes((6, 5, 0))
        assert (await _ask(transport, client, crtp.LOGGING, 1, bytes((log_blocks.CMD_START, 5, 1))))[2] == \
            bytes((3, 5, 0))
        port, ch, data = crtp.decode(await asyncio.wait_for(client.got.get(), 2.0))
        assert (port, ch, data[0], len(data)) == (crtp.LOGGING, 2, 5, 8)
        assert struct.unpack("<f", data[4:])[0] == pytest.approx(1.0)
        node.log.answer(bytes((log_blocks.CMD_DELETE, 5)))
        assert not node._block_timers
    finally:
        transport.close()
        node.close()
    assert node.link.closed


@pytest.mark.realtime
async def test_link_faults_drop_a_seeded_fraction_delay_and_fall_silent():
    from hail_drivers.crazyflie.emulator.link import Faults, UdpLink
    loop = asyncio.get_running_loop()

    async def delivered(faults, clock=lambda: 0.0, n=400, before=lambda i: None):
        got = []
        link = UdpLink(lambda d: got.append((int.from_bytes(d, "little"), loop.time())), faults, seed=11, clock=clock)
        port = free_port_range(1)
        await link.open(port)
        transport, _ = await loop.create_datagram_endpoint(asyncio.DatagramProtocol, remote_addr=("127.0.0.1", port))
        sent_at = {}
        try:
            for i in range(n):
                before(i)
                sent_at[i] = loop.time()
                transport.sendto(i.to_bytes(2, "little"))
                if i % 50 == 49:
                    await asyncio.sleep(0.01)  # each batch delivered before the next
            await asyncio.sleep(faults.latency_s + 0.1)
        finally:
            transport.close()
            link.close()
        return got, sent_at, link.stats

    got, _, stats = await delivered(Faults(loss=0.3))
    assert 0.7 * 400 - 40 <= len(got) <= 0.7 * 400 + 40 and stats.dropped_in == 400 - len(got)
    again, _, _ = await delivered(Faults(loss=0.3))
    assert [i for i, _ in again] == [i for i, _ in got]  # the same seed drops the same datagrams
    got, sent_at, _ = await delivered(Faults(latency_s=0.05), n=20)
    assert len(got) == 20 and all(t - sent_at[i] >= 0.049 for i, t in got)
    now = [0.0]
    got, _, stats = await delivered(Faults(drop_after_s=1.0), clock=lambda: now[0], n=200,
                                    before=lambda i: now.__setitem__(0, 0.5 if i < 100 else 1.5))
    assert [i for i, _ in got] == list(range(100)) and stats.dropped_in == 100  # silent from 1 s of link time on


@pytest.mark.realtime
async def test_malformed_packets_on_every_port_are_dropped_without_an_error():
    import random

    from hail_drivers.crazyflie.emulator.node import CrazyflieNode, NodeConfig
    now = [0.0]  # a clock the test steps: 10 ms a packet
    node = CrazyflieNode(NodeConfig(index=0, port=0, start=Vec3()), lambda: now[0])
    rng = random.Random(5)
    try:  # not started: no socket, what it answers goes nowhere
        node.vehicle.request_arming(0.0, True)
        for k in range(20000):
            now[0] = k / 100.0
            port = rng.choice([0, 2, 3, 4, 5, 6, 7, 8, 9, 13, 15, rng.randrange(16)])
            body = bytes(rng.randrange(256) for _ in range(rng.randrange(31)))
            if body and rng.random() < 0.5:  # a valid command byte with a short or odd payload
                body = bytes((rng.choice([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 0x0C]),)) + body[1:]
            node._datagram(bytes(((port << 4) | 0x0C | rng.randrange(4),)) + body)
        node.vehicle.advance(k / 100.0 + 1.0)
        p, v = node.vehicle.truth(k / 100.0 + 1.0)
        assert p.is_finite() and v.is_finite()
    finally:
        node.close()
