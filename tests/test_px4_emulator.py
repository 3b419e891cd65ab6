"""``hail emulate px4``: a PX4-like MAVLink vehicle, tested with a pymavlink client and the real MAVSDK.

Each end-to-end test starts the emulator as a process on free loopback ports and
stops it with a signal (it must exit 0 and close its sockets); clients bind the
ports the emulator sends to, as a ground station or ``udpin://`` MAVSDK does. The
vehicle state machine is also tested alone on a hand-driven clock.
"""

from __future__ import annotations

import asyncio
import math
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager

import pytest

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink's mavutil picks its wire protocol

mavutil = pytest.importorskip("pymavlink.mavutil")

pytestmark = pytest.mark.slow  # emulator processes on loopback, in real time
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from hail_drivers.mavsdk.emulator import cli as emu_cli  # noqa: E402
from hail_drivers.mavsdk.emulator.modes import Mode, decode_custom_mode, mode_from_set_mode  # noqa: E402
from hail_drivers.mavsdk.emulator.params import INT32, REAL32, Param, ParamTable, from_wire, to_wire  # noqa: E402
from hail_drivers.mavsdk.emulator.setpoints import decode_local_ned  # noqa: E402
from hail_drivers.mavsdk.emulator.vehicle import (  # noqa: E402
    ACCEPTED, IN_AIR, ON_GROUND, TEMPORARILY_REJECTED, Vehicle)
from hail.types import Geodetic, Vec3  # noqa: E402
from px4_harness import FAST, ORIGIN, Emulator, free_port, free_port_range  # noqa: E402
NAN = math.nan
GCS_SYSID, GCS_COMPID = 245, 190


# -- harness ---------------------------------------------------------------------------------


def _clients(n: int):
    """n pymavlink ``udpin`` connections on consecutive free loopback ports: (base port, connections)."""
    for _ in range(100):
        base = free_port_range(n)
        conns = []
        try:
            for i in range(n):
                conns.append(mavutil.mavlink_connection(f"udpin:127.0.0.1:{base + i}", dialect="common",
                                                        source_system=GCS_SYSID, source_component=GCS_COMPID))
        except OSError:
            for c in conns:
                c.close()
            continue
        return base, conns
    raise RuntimeError("no free UDP ports on 127.0.0.1")




@contextmanager
def emulator(*args: str, count: int = 1, fix_delay: float = 0.2):
    base, conns = _clients(count)
    emu = None
    try:
        emu = Emulator(["--base-port", str(base), "--count", str(count), "--fix-delay", str(fix_delay), *args], count)
        yield emu, conns
    finally:
        code = emu.stop() if emu is not None else 0
        for c in conns:
            c.close()
        if emu is not None:
            assert code == 0, f"emulator exited {code}: {emu.stderr}"


def recv(conn, types, timeout=3.0, cond=lambda m: True):
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        m = conn.recv_match(type=types, blocking=True, timeout=min(left, 0.2))
        if m is not None and cond(m):
            return m
    return None


def drain(conn, seconds: float, types=None) -> list:
    out, deadline = [], time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        m = conn.recv_match(type=types, blocking=True, timeout=min(left, 0.1))
        if m is not None:
            out.append(m)
    return out


def connect(conn, sysid: int = 1):
    hb = recv(conn, "HEARTBEAT", 5)  # also tells the connection where to send
    assert hb is not None and hb.get_srcSystem() == sysid
    return hb


def command(conn, cmd: int, *params: float, sysid: int = 1, timeout: float = 2.0):
    p = list(params) + [NAN] * (7 - len(params))
    conn.mav.command_long_send(sysid, 1, cmd, 0, *p)
    ack = recv(conn, "COMMAND_ACK", timeout, lambda m: m.command == cmd)
    return None if ack is None else ack.result


def command_int(conn, cmd: int, frame: int, p1=NAN, p2=NAN, p3=NAN, p4=NAN, x=0, y=0, z=NAN, sysid: int = 1):
    conn.mav.command_int_send(sysid, 1, frame, cmd, 0, 0, p1, p2, p3, p4, x, y, z)
    ack = recv(conn, "COMMAND_ACK", 2.0, lambda m: m.command == cmd)
    return None if ack is None else ack.result


def mode_of(hb) -> Mode | None:
    return decode_custom_mode(hb.custom_mode)


def wait_mode(conn, mode: Mode, timeout=3.0):
    return recv(conn, "HEARTBEAT", timeout, lambda m: mode_of(m) is mode)


def wait_fix(conn, timeout=3.0):
    return recv(conn, "GPS_RAW_INT", timeout, lambda m: m.fix_type >= 3)


def set_mode(conn, mode: Mode) -> int:
    return command(conn, mav.MAV_CMD_DO_SET_MODE, 1, mode.main, mode.sub)


def take_off(conn):
    """Arm and take off to MIS_TAKEOFF_ALT; returns once the vehicle holds there."""
    wait_fix(conn)
    assert command(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert command(conn, mav.MAV_CMD_NAV_TAKEOFF) == mav.MAV_RESULT_ACCEPTED
    assert wait_mode(conn, Mode.AUTO_LOITER, 5) is not None


def param_set(conn, name: str, value, param_type=REAL32):
    wire = to_wire(Param(name, param_type, value, ""))
    conn.mav.param_set_send(1, 1, name.encode(), wire, param_type)
    return recv(conn, "PARAM_VALUE", 2, lambda m: m.param_id == name)


# -- the protocol, end to end ------------------------------------------------------------------


def test_heartbeat_is_px4_with_custom_mode_and_autopilot_version():
    with emulator() as (emu, (conn,)):
        hb = connect(conn)
        assert hb.autopilot == mav.MAV_AUTOPILOT_PX4 and hb.type == mav.MAV_TYPE_QUADROTOR
        assert hb.get_srcComponent() == 1
        assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode == (4 << 16) | (3 << 24) and mode_of(hb) is Mode.AUTO_LOITER
        assert hb.system_status == mav.MAV_STATE_STANDBY
        # AUTOPILOT_VERSION both ways a client asks for it, the message before its ack
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                   0, 0, 0, 0, 0, 0)
        got = [m.get_type() for m in drain(conn, 0.5, ["AUTOPILOT_VERSION", "COMMAND_ACK"])]
        assert got[:2] == ["AUTOPILOT_VERSION", "COMMAND_ACK"]
        assert command(conn, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == mav.MAV_RESULT_ACCEPTED
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, 1, 0, 0, 0, 0, 0, 0)
        av = recv(conn, "AUTOPILOT_VERSION", 2)
        assert av.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        assert av.capabilities & mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        assert av.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert av.flight_sw_version >> 24 == 1
        # acks are addressed to the sender; an unknown command is UNSUPPORTED; an unknown message DENIED
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_DO_ORBIT, 0, *[0] * 7)
        ack = recv(conn, "COMMAND_ACK", 2, lambda m: m.command == mav.MAV_CMD_DO_ORBIT)
        assert ack.result == mav.MAV_RESULT_UNSUPPORTED
        assert (ack.target_system, ack.target_component) == (GCS_SYSID, GCS_COMPID)
        assert command(conn, mav.MAV_CMD_REQUEST_MESSAGE, 9999) == mav.MAV_RESULT_DENIED
        # where LOCAL_POSITION_NED is zero, on request (the vehicle boots at --origin)
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
                                   0, 0, 0, 0, 0, 0)
        origin = recv(conn, "GPS_GLOBAL_ORIGIN", 2)
        assert (origin.latitude, origin.longitude, origin.altitude) == (473977420, 85455940, 488000)
        # telemetry the driver and a ground station need, at their rates
        seen = {m.get_type() for m in drain(conn, 2.1)}  # HOME_POSITION comes at 0.5 Hz
        assert {"GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "EXTENDED_SYS_STATE", "SYS_STATUS",
                "BATTERY_STATUS", "HOME_POSITION", "GPS_RAW_INT", "ALTITUDE"} <= seen


def test_ground_station_protocols_ping_timesync_mission_list_and_set_mode():
    with emulator() as (emu, (conn,)):
        connect(conn)
        wait_fix(conn)
        conn.mav.ping_send(123456, 7, 0, 0)
        pong = recv(conn, "PING", 2)
        assert (pong.seq, pong.time_usec, pong.target_system, pong.target_component) == (7, 123456, GCS_SYSID,
                                                                                          GCS_COMPID)
        conn.mav.timesync_send(0, 987654321)
        ts = recv(conn, "TIMESYNC", 2)
        assert ts.ts1 == 987654321 and ts.tc1 > 0
        conn.mav.mission_request_list_send(1, 1, mav.MAV_MISSION_TYPE_MISSION)
        assert recv(conn, "MISSION_COUNT", 2).count == 0  # no mission on board
        assert set_mode(conn, Mode.AUTO_MISSION) == mav.MAV_RESULT_TEMPORARILY_REJECTED
        assert command(conn, mav.MAV_CMD_MISSION_START) == mav.MAV_RESULT_DENIED
        # the deprecated SET_MODE message still works, answered like DO_SET_MODE
        conn.mav.set_mode_send(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Mode.AUTO_LAND.custom_mode)
        ack = recv(conn, "COMMAND_ACK", 2, lambda m: m.command == mav.MAV_CMD_DO_SET_MODE)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        assert wait_mode(conn, Mode.AUTO_LAND, 2) is not None


def test_replies_to_whoever_last_sent_and_can_listen_on_a_fixed_port():
    listen = free_port()
    nobody = free_port()  # the configured peer is not there: the vehicle still answers who talks to it
    while nobody == listen:
        nobody = free_port()
    emu = Emulator(["--base-port", str(nobody), "--listen-base-port", str(listen)])
    client = mavutil.mavlink_connection(f"udpout:127.0.0.1:{listen}", dialect="common", source_system=GCS_SYSID,
                                        source_component=GCS_COMPID)
    try:
        assert f"udp 127.0.0.1:{listen} -> 127.0.0.1:{nobody}" in emu.lines[0]
        client.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
        hb = recv(client, "HEARTBEAT", 3)
        assert hb is not None and hb.autopilot == mav.MAV_AUTOPILOT_PX4
        assert command(client, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
    finally:
        client.close()
        assert emu.stop() == 0, emu.stderr


def test_latency_delays_each_way():
    with emulator("--latency-ms", "150") as (emu, (conn,)):
        connect(conn)
        t0 = time.monotonic()
        assert command(conn, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
        assert 0.29 < time.monotonic() - t0 < 1.0  # 150 ms out, 150 ms back


def test_message_interval_changes_a_stream_rate():
    with emulator("--rate-hz", "10") as (emu, (conn,)):
        connect(conn)
        wait_fix(conn)
        n = sum(1 for _ in drain(conn, 1.0, "LOCAL_POSITION_NED"))
        assert 7 <= n <= 13
        assert command(conn, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                       20000) == mav.MAV_RESULT_ACCEPTED  # 50 Hz
        n = sum(1 for _ in drain(conn, 1.0, "LOCAL_POSITION_NED"))
        assert 40 <= n <= 55
        assert command(conn, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                       -1) == mav.MAV_RESULT_ACCEPTED
        drain(conn, 0.1)
        assert drain(conn, 0.5, "LOCAL_POSITION_NED") == []
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, mav.MAVLINK_MSG_ID_MESSAGE_INTERVAL,
                                   mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0, 0, 0, 0, 0)
        mi = recv(conn, "MESSAGE_INTERVAL", 2)
        assert mi.message_id == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT and mi.interval_us == 100000
        assert command(conn, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == mav.MAV_RESULT_FAILED


def test_param_read_and_set_round_trip():
    with emulator() as (emu, (conn,)):
        connect(conn)
        conn.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
        pv = recv(conn, "PARAM_VALUE", 2, lambda m: m.param_id == "MIS_TAKEOFF_ALT")
        assert pv.param_value == pytest.approx(2.5) and pv.param_type == mav.MAV_PARAM_TYPE_REAL32
        pv = param_set(conn, "MIS_TAKEOFF_ALT", 4.25)
        assert pv.param_value == 4.25
        conn.mav.param_request_read_send(1, 1, b"", pv.param_index)  # by index this time
        again = recv(conn, "PARAM_VALUE", 2, lambda m: m.param_index == pv.param_index)
        assert (again.param_id, again.param_value) == ("MIS_TAKEOFF_ALT", 4.25)
        # INT32 parameters travel bytewise, as PX4 sends them
        pv = param_set(conn, "NAV_RCL_ACT", 3, INT32)
        assert pv.param_type == mav.MAV_PARAM_TYPE_INT32 and from_wire(INT32, pv.param_value) == 3
        # the whole list: a consistent count and dense indices
        conn.mav.param_request_list_send(1, 1)
        values = drain(conn, 0.6, "PARAM_VALUE")
        count = values[0].param_count
        assert {v.param_count for v in values} == {count} and {v.param_index for v in values} == set(range(count))
        names = {v.param_id for v in values}
        assert {"MPC_XY_VEL_MAX", "MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "NAV_RCL_ACT", "MPC_XY_CRUISE"} <= names
        sys_id = next(v for v in values if v.param_id == "MAV_SYS_ID")
        assert from_wire(INT32, sys_id.param_value) == 1
        # the new takeoff altitude is used
        take_off(conn)
        gp = recv(conn, "GLOBAL_POSITION_INT", 2)
        assert gp.relative_alt == pytest.approx(4250, abs=30)


def test_arming_is_refused_before_the_position_fix_then_accepted():
    with emulator(*FAST, fix_delay=1.5) as (emu, (conn,)):
        connect(conn)
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        said = drain(conn, 0.5, ["STATUSTEXT", "COMMAND_ACK"])
        assert [m.result for m in said if m.get_type() == "COMMAND_ACK"] == [mav.MAV_RESULT_TEMPORARILY_REJECTED]
        assert any(m.get_type() == "STATUSTEXT" and m.text.startswith("Arming denied") for m in said)
        assert command(conn, mav.MAV_CMD_NAV_TAKEOFF) == mav.MAV_RESULT_TEMPORARILY_REJECTED
        gps = recv(conn, "GPS_RAW_INT", 2)
        assert gps.fix_type < 3
        status = recv(conn, "SYS_STATUS", 2)
        assert not status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
        assert not status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_SENSOR_GPS
        assert recv(conn, "GLOBAL_POSITION_INT", 0.2) is None  # no position before the fix
        assert wait_fix(conn, 4) is not None
        armable = mav.MAV_SYS_STATUS_PREARM_CHECK
        status = recv(conn, "SYS_STATUS", 2, lambda m: m.onboard_control_sensors_health & armable)
        assert status is not None and status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_SENSOR_GPS
        assert recv(conn, "HOME_POSITION", 3) is not None
        assert command(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        hb = recv(conn, "HEARTBEAT", 2, lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb is not None and hb.system_status == mav.MAV_STATE_ACTIVE
        assert command(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_ACCEPTED
        assert recv(conn, "HEARTBEAT", 2, lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED) is not None


def test_takeoff_climbs_reports_in_air_then_lands_and_disarms():
    with emulator(*FAST, "--param", "MPC_TKO_SPEED=2", "--param", "MPC_LAND_SPEED=3",
                  "--param", "COM_DISARM_LAND=0.3") as (emu, (conn,)):
        connect(conn)
        wait_fix(conn)
        assert recv(conn, "EXTENDED_SYS_STATE", 2).landed_state == mav.MAV_LANDED_STATE_ON_GROUND
        assert command(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        assert command(conn, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, ORIGIN[2] + 3.0) == 0
        assert wait_mode(conn, Mode.AUTO_TAKEOFF, 2) is not None
        assert recv(conn, "EXTENDED_SYS_STATE", 2, lambda m: m.landed_state == mav.MAV_LANDED_STATE_TAKEOFF)
        assert command(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_TEMPORARILY_REJECTED  # flying
        assert wait_mode(conn, Mode.AUTO_LOITER, 4) is not None  # takeoff done: hold
        assert recv(conn, "EXTENDED_SYS_STATE", 2, lambda m: m.landed_state == mav.MAV_LANDED_STATE_IN_AIR)
        gp = recv(conn, "GLOBAL_POSITION_INT", 1)
        assert gp.relative_alt == pytest.approx(3000, abs=20) and gp.alt == pytest.approx(491000, abs=20)
        lp = recv(conn, "LOCAL_POSITION_NED", 1)
        assert lp.z == pytest.approx(-3.0, abs=0.02) and abs(lp.vz) < 0.01
        # arming an armed vehicle in the air: acknowledged as PX4 does, and nothing changes
        assert command(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        hb = recv(conn, "HEARTBEAT", 2)
        assert hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED and decode_custom_mode(hb.custom_mode) is Mode.AUTO_LOITER
        assert recv(conn, "LOCAL_POSITION_NED", 1).z == pytest.approx(-3.0, abs=0.02)
        assert command(conn, mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
        assert wait_mode(conn, Mode.AUTO_LAND, 2) is not None
        assert recv(conn, "EXTENDED_SYS_STATE", 2, lambda m: m.landed_state == mav.MAV_LANDED_STATE_LANDING)
        assert recv(conn, "EXTENDED_SYS_STATE", 3, lambda m: m.landed_state == mav.MAV_LANDED_STATE_ON_GROUND)
        hb = recv(conn, "HEARTBEAT", 3, lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb is not None  # disarmed on touchdown
        assert recv(conn, "GLOBAL_POSITION_INT", 1).relative_alt == pytest.approx(0, abs=20)


def _stream_velocity(conn, vn: float, seconds: float, rate_hz: float = 10.0, collect=()):
    """Send a velocity setpoint (NED) at ``rate_hz`` for ``seconds``; returns the messages of ``collect`` types."""
    mask = 0b0000_1101_1100_0111  # ignore position, acceleration, yaw rate (as MAVSDK's set_velocity_ned)
    got, deadline = [], time.monotonic() + seconds
    while time.monotonic() < deadline:
        conn.mav.set_position_target_local_ned_send(0, 1, 1, mav.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0, vn, 0.0, 0.0,
                                                    0, 0, 0, 0.0, 0)
        got += drain(conn, 1.0 / rate_hz, list(collect) or None)
    return [m for m in got if not collect or m.get_type() in collect]


def test_offboard_needs_a_setpoint_stream_follows_velocity_and_falls_back_to_hold():
    with emulator(*FAST, "--param", "MPC_TKO_SPEED=3") as (emu, (conn,)):
        connect(conn)
        take_off(conn)
        assert set_mode(conn, Mode.OFFBOARD) == mav.MAV_RESULT_TEMPORARILY_REJECTED  # nothing streamed
        # one stale setpoint is not a stream
        _stream_velocity(conn, 2.0, 0.05)
        drain(conn, 0.7)
        assert set_mode(conn, Mode.OFFBOARD) == mav.MAV_RESULT_TEMPORARILY_REJECTED
        _stream_velocity(conn, 2.0, 0.5)
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, Mode.OFFBOARD.main, 0, 0, 0, 0, 0)
        got = _stream_velocity(conn, 2.0, 2.0, collect=("COMMAND_ACK", "HEARTBEAT", "LOCAL_POSITION_NED"))
        acks = [m for m in got if m.get_type() == "COMMAND_ACK" and m.command == mav.MAV_CMD_DO_SET_MODE]
        assert acks and acks[0].result == mav.MAV_RESULT_ACCEPTED
        assert any(m.get_type() == "HEARTBEAT" and mode_of(m) is Mode.OFFBOARD for m in got)
        local = [m for m in got if m.get_type() == "LOCAL_POSITION_NED"]
        assert local[-1].vx == pytest.approx(2.0, abs=0.01) and abs(local[-1].vy) < 0.01  # 2 m/s north
        assert local[-1].x > local[0].x + 1.5
        # setpoints stop: COM_OF_LOSS_T (1 s) later it holds
        t_stop = time.monotonic()
        hb = wait_mode(conn, Mode.AUTO_LOITER, 3)
        assert hb is not None and 0.9 < time.monotonic() - t_stop < 2.2
        assert recv(conn, "LOCAL_POSITION_NED", 3, lambda m: math.hypot(m.vx, m.vy) < 0.01) is not None


def test_reposition_only_as_command_int_in_frame_5_at_the_changed_speed():
    with emulator(*FAST, "--param", "MPC_TKO_SPEED=3", "--max-accel", "8") as (emu, (conn,)):
        connect(conn)
        take_off(conn)
        gp = recv(conn, "GLOBAL_POSITION_INT", 1)
        lat, lon, alt_m = gp.lat + 1080, gp.lon, gp.alt / 1000.0  # about 12 m north
        # COMMAND_LONG and COMMAND_INT in MAV_FRAME_GLOBAL (0, what MAVSDK's goto_location sends) are refused
        assert command(conn, mav.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, lat * 1e-7, lon * 1e-7, alt_m) \
            == mav.MAV_RESULT_UNSUPPORTED
        assert command_int(conn, mav.MAV_CMD_DO_REPOSITION, mav.MAV_FRAME_GLOBAL, -1, 1, 0, NAN, lat, lon, alt_m) \
            == mav.MAV_RESULT_UNSUPPORTED
        assert command_int(conn, mav.MAV_CMD_DO_REPOSITION, mav.MAV_FRAME_GLOBAL_INT, -1, 0, 0, NAN, lat, lon, alt_m) \
            == mav.MAV_RESULT_UNSUPPORTED  # without the change-mode flag
        assert command(conn, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 4.0, -1, 0) == mav.MAV_RESULT_ACCEPTED
        assert command_int(conn, mav.MAV_CMD_DO_REPOSITION, mav.MAV_FRAME_GLOBAL_INT, -1, 1, 0, NAN, lat, lon, alt_m) \
            == mav.MAV_RESULT_ACCEPTED
        samples = drain(conn, 2.0, "GLOBAL_POSITION_INT")
        speeds = [math.hypot(m.vx, m.vy) / 100 for m in samples]
        assert max(speeds) == pytest.approx(4.0, abs=0.02)  # the commanded ground speed, not MPC_XY_CRUISE
        assert all(m.vx >= 0 and abs(m.vy) <= 1 for m in samples)  # northwards
        final = recv(conn, "GLOBAL_POSITION_INT", 5, lambda m: abs(m.lat - lat) < 10 and m.vx == 0 and m.vy == 0)
        assert final is not None and final.alt == pytest.approx(gp.alt, abs=20)
        hb = recv(conn, "HEARTBEAT", 2)
        assert mode_of(hb) is Mode.AUTO_LOITER


def test_denied_commands_are_denied():
    with emulator("--deny", "400", "--deny", "NAV_TAKEOFF") as (emu, (conn,)):
        connect(conn)
        wait_fix(conn)
        assert command(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_DENIED
        assert command(conn, mav.MAV_CMD_NAV_TAKEOFF) == mav.MAV_RESULT_DENIED
        assert command(conn, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION) == 0  # others still work
        hb = recv(conn, "HEARTBEAT", 2)
        assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED


def test_loss_drops_about_that_fraction_each_way():
    with emulator("--loss", "0.2", "--rate-hz", "50", "--seed", "7") as (emu, (conn,)):
        connect(conn)
        # downlink: gaps in the sequence numbers of what arrived
        msgs = drain(conn, 2.0)
        seqs = [m.get_seq() for m in msgs if m.get_srcSystem() == 1]
        sent = sum((b - a) % 256 for a, b in zip(seqs, seqs[1:]))
        lost = sent - (len(seqs) - 1)
        assert sent > 300 and 0.14 < lost / sent < 0.26
        # both ways: a request and its answer each survive with probability 0.8
        n_req = 300
        for i in range(n_req):
            conn.mav.param_request_read_send(1, 1, b"", i % 20)
        answers = drain(conn, 1.0, "PARAM_VALUE")
        assert 0.54 < len(answers) / n_req < 0.74
    assert "dropped" in emu.stderr


def test_drop_link_after_silences_the_vehicle():
    with emulator("--drop-link-after", "0.8") as (emu, (conn,)):
        connect(conn)
        assert command(conn, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
        while emu.proc.poll() is None and recv(conn, None, 0.3) is not None:
            pass  # until it goes quiet
        assert drain(conn, 0.8) == []
        assert command(conn, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                       timeout=1.0) is None
        assert emu.proc.poll() is None  # silent, not dead


def test_two_vehicles_have_distinct_system_ids_and_ports():
    with emulator(count=2) as (emu, (a, b)):
        ha, hb = connect(a, 1), connect(b, 2)
        assert ha.autopilot == hb.autopilot == mav.MAV_AUTOPILOT_PX4
        assert {m.get_srcSystem() for m in drain(a, 0.5)} == {1}
        assert {m.get_srcSystem() for m in drain(b, 0.5)} == {2}
        # a command for system 2 sent on vehicle 1's link is not vehicle 1's
        assert command(a, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, sysid=2,
                       timeout=0.5) is None
        assert command(b, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, sysid=2) == 0
        pa, pb = recv(a, "GLOBAL_POSITION_INT", 2), recv(b, "GLOBAL_POSITION_INT", 2)
        assert pa.lat == pb.lat and pb.lon > pa.lon  # vehicle 2 boots 5 m east
        lines = [line for line in emu.lines if line.startswith("px4 sysid")]
        assert len(lines) == 2 and "sysid 2" in lines[1] and "origin" in lines[1]


def test_hail_emulate_cli_runs_and_stops_on_sigterm():
    base, (conn,) = _clients(1)
    proc = subprocess.Popen([sys.executable, "-m", "hail.cli", "emulate", "px4", "--base-port", str(base)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stdout.readline()
        assert first.startswith("px4 sysid 1: udp 127.0.0.1:") and f"-> 127.0.0.1:{base}" in first
        assert "origin 47.3977420,8.5455940,488.00" in first
        connect(conn)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        assert "px4 sysid 1: sent" in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        conn.close()


def test_bad_options_exit_2_with_one_line():
    proc = subprocess.run([sys.executable, "-m", "hail.cli", "emulate", "px4", "--loss", "1.5"], capture_output=True,
                          text=True, timeout=30)
    assert proc.returncode == 2 and proc.stderr.strip().startswith("hail: error:")
    assert emu_cli.main(["--deny", "NOT_A_COMMAND"]) == 2
    assert emu_cli.main(["--origin", "1,2"]) == 2
    assert emu_cli.main(["--no-ack", "NO_SUCH_COMMAND"]) == 2
    assert emu_cli.parse_command_id("MAV_CMD_NAV_TAKEOFF") == emu_cli.parse_command_id("nav_takeoff") == 22


# -- through the real MAVSDK ---------------------------------------------------------------------


async def _next(agen, timeout_s: float = 5.0):
    """The next item of a MAVSDK subscription, within a timeout."""
    try:
        return await asyncio.wait_for(agen.__anext__(), timeout_s)
    finally:
        await agen.aclose()


async def _until(make_agen, cond, timeout_s: float = 8.0):
    async def run():
        agen = make_agen()
        try:
            async for item in agen:
                if cond(item):
                    return item
        finally:
            await agen.aclose()
    return await asyncio.wait_for(run(), timeout_s)


@pytest.mark.realtime
async def test_mavsdk_connects_reads_position_arms_takes_off_and_sees_px4_modes():
    sdk_mod = pytest.importorskip("mavsdk.asyncio")
    from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    port = free_port()
    emu = Emulator(["--base-port", str(port), "--fix-delay", "0.3", "--param", "MPC_TKO_SPEED=1", *FAST])
    sdk = None
    try:
        sdk = sdk_mod.Mavsdk(sdk_mod.Configuration.create_with_component_type(sdk_mod.ComponentType.GROUND_STATION))
        await asyncio.wait_for(sdk.add_any_connection(f"udpin://127.0.0.1:{port}"), 5)
        system = await asyncio.wait_for(sdk.first_autopilot(timeout_s=5.0), 8)
        assert system is not None and await system.get_system_id() == 1
        assert (await system.autopilot_type()).name.upper() == "PX4"
        telemetry, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)

        health = await _until(telemetry.subscribe_health, lambda h: h.is_armable and h.is_home_position_ok)
        assert health.is_global_position_ok and health.is_local_position_ok
        position = await _next(telemetry.subscribe_position())
        assert position.latitude_deg == pytest.approx(ORIGIN[0], abs=1e-6)
        assert position.longitude_deg == pytest.approx(ORIGIN[1], abs=1e-6)
        assert position.absolute_altitude_m == pytest.approx(ORIGIN[2], abs=0.05)
        assert (await _next(telemetry.subscribe_flight_mode())).name == "HOLD"
        assert await asyncio.wait_for(action.get_takeoff_altitude(), 5) == pytest.approx(2.5)

        await asyncio.wait_for(action.arm(), 5)
        await asyncio.wait_for(action.takeoff(), 5)
        assert (await _until(telemetry.subscribe_flight_mode, lambda m: m.name == "TAKEOFF", 3)).name == "TAKEOFF"
        assert await _until(telemetry.subscribe_in_air, bool, 3)
        await _until(telemetry.subscribe_flight_mode, lambda m: m.name == "HOLD", 5)
        position = await _next(telemetry.subscribe_position())
        assert position.relative_altitude_m == pytest.approx(2.5, abs=0.05)

        # MAVSDK's goto_location sends DO_REPOSITION in frame 0, which current PX4 refuses
        with pytest.raises(ActionError) as refused:
            await asyncio.wait_for(action.goto_location(position.latitude_deg + 1e-4, position.longitude_deg,
                                                        position.absolute_altitude_m, 0.0), 5)
        assert refused.value.result.name == "UNSUPPORTED"

        # offboard through MAVSDK's own setpoint stream (20 Hz)
        await asyncio.wait_for(offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0)), 5)
        await asyncio.wait_for(offboard.start(), 5)
        assert (await _until(telemetry.subscribe_flight_mode, lambda m: m.name == "OFFBOARD", 3)).name == "OFFBOARD"
        velocity = await _until(telemetry.subscribe_velocity_ned, lambda v: v.north_m_s > 0.99, 3)
        assert velocity.north_m_s == pytest.approx(1.0, abs=0.02)
        await asyncio.wait_for(offboard.stop(), 5)
        assert (await _until(telemetry.subscribe_flight_mode, lambda m: m.name == "HOLD", 3)).name == "HOLD"

        await asyncio.wait_for(action.land(), 5)
        assert (await _until(telemetry.subscribe_flight_mode, lambda m: m.name == "LAND", 3)).name == "LAND"
    finally:
        if sdk is not None:
            sdk.destroy()
        assert emu.stop() == 0, emu.stderr


# -- the vehicle alone, on a hand-driven clock ---------------------------------------------------


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _vehicle(**params) -> tuple[Vehicle, Clock, list[str]]:
    clock, texts = Clock(), []
    v = Vehicle(Geodetic(*ORIGIN), ParamTable(params), clock, text=lambda sev, msg: texts.append(msg),
                fix_delay_s=0.0)
    v.tick()
    return v, clock, texts


def _run(v: Vehicle, clock: Clock, seconds: float, every=None) -> None:
    steps = int(round(seconds * 20))
    for _ in range(steps):
        clock.t = round(clock.t + 0.05, 10)
        if every is not None:
            every()
        v.tick()


def _airborne(**params):
    v, clock, texts = _vehicle(MPC_TKO_SPEED=5.0, **params)
    assert v.arm() == ACCEPTED and v.takeoff() == ACCEPTED
    _run(v, clock, 1.0)
    assert v.mode is Mode.AUTO_LOITER and v.state()[0].z == pytest.approx(2.5)
    return v, clock, texts


class _LocalNed:
    """A SET_POSITION_TARGET_LOCAL_NED as pymavlink decodes it."""

    def __init__(self, mask, x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0, yaw=0.0, frame=mav.MAV_FRAME_LOCAL_NED):
        self.type_mask, self.coordinate_frame = mask, frame
        self.x, self.y, self.z, self.vx, self.vy, self.vz, self.yaw = x, y, z, vx, vy, vz, yaw


POSITION_ONLY = 0b0000_1101_1111_1000  # x, y, z and yaw
POSITION_AND_VELOCITY = 0b0000_1101_1100_0000
VELOCITY_XY_ALT_IGNORED = 0b0000_1101_1110_0111  # vx, vy only: z neither position nor velocity


def _offboard(v: Vehicle, clock: Clock, sp: _LocalNed) -> None:
    v.on_setpoint(decode_local_ned(sp, clock(), v.state()[0], v.yaw))


def test_vehicle_offboard_position_setpoint_flies_there_within_the_speed_limit():
    v, clock, _ = _airborne(MPC_XY_VEL_MAX=4.0)
    target = _LocalNed(POSITION_ONLY, x=10.0, y=-6.0, z=-5.0)  # 10 m north, 6 m west, 5 m up
    _offboard(v, clock, target)
    assert v.set_mode(Mode.OFFBOARD) == ACCEPTED
    peak = 0.0
    for _ in range(200):
        _run(v, clock, 0.05, every=lambda: _offboard(v, clock, target))
        peak = max(peak, v.state()[1].norm_xy())
    p, vel = v.state()
    assert (p.x, p.y, p.z) == pytest.approx((-6.0, 10.0, 5.0), abs=1e-6) and vel.norm() == 0
    assert peak == pytest.approx(4.0, abs=1e-6)


def test_vehicle_offboard_tracks_a_moving_setpoint_with_velocity_feed_forward():
    v, clock, _ = _airborne()
    _offboard(v, clock, _LocalNed(POSITION_AND_VELOCITY, z=-2.5, vx=1.5))
    assert v.set_mode(Mode.OFFBOARD) == ACCEPTED
    for _ in range(160):  # the reference moves north at 1.5 m/s; 8 s
        _run(v, clock, 0.05)
        _offboard(v, clock, _LocalNed(POSITION_AND_VELOCITY, x=1.5 * clock.t - 1.5, z=-2.5, vx=1.5))
    p, vel = v.state()
    assert vel.y == pytest.approx(1.5, abs=0.02) and vel.x == pytest.approx(0, abs=1e-6)
    assert p.y == pytest.approx(1.5 * clock.t - 1.5, abs=0.3)  # on the reference, less a small lag


def test_vehicle_offboard_type_mask_leaves_unset_axes_alone_and_falls_back_to_hold():
    v, clock, texts = _airborne()
    sp = _LocalNed(VELOCITY_XY_ALT_IGNORED, vx=0.0, vy=2.0, vz=-9.0, z=-50.0)  # vz and z are masked out
    _offboard(v, clock, sp)
    assert v.set_mode(Mode.OFFBOARD) == ACCEPTED
    _run(v, clock, 3.0, every=lambda: _offboard(v, clock, sp))
    p, vel = v.state()
    assert vel.x == pytest.approx(2.0) and vel.z == 0 and p.z == pytest.approx(2.5)
    _run(v, clock, 0.95)  # setpoints stop; COM_OF_LOSS_T is 1 s
    assert v.mode is Mode.OFFBOARD
    _run(v, clock, 0.1)
    assert v.mode is Mode.AUTO_LOITER and any("no offboard signal" in t for t in texts)
    _run(v, clock, 1.0)
    assert v.state()[1].norm() == 0  # braked at MPC_ACC_HOR


def test_vehicle_offboard_descent_touches_down_disarms_and_can_climb_again():
    v, clock, texts = _airborne(COM_DISARM_LAND=1.0)
    down = _LocalNed(0b0000_1101_1100_0111, vz=1.0)  # 1 m/s down
    _offboard(v, clock, down)
    assert v.set_mode(Mode.OFFBOARD) == ACCEPTED
    _run(v, clock, 3.0, every=lambda: _offboard(v, clock, down))
    assert v.landed_state == ON_GROUND and v.state()[0].z == 0 and v.armed
    up = _LocalNed(0b0000_1101_1100_0111, vz=-1.0)
    _run(v, clock, 0.5, every=lambda: _offboard(v, clock, up))  # before COM_DISARM_LAND: climbs again
    assert v.landed_state == IN_AIR and v.state()[0].z > 0.2
    _run(v, clock, 3.0, every=lambda: _offboard(v, clock, down))
    assert not v.armed and any("Disarmed by landing" in t for t in texts)


def test_vehicle_reposition_below_the_ground_lands_beneath_the_target_then_disarms():
    v, clock, texts = _airborne(COM_DISARM_LAND=1.0)
    assert v.reposition(Vec3(4.0, 3.0, -20.0), 5.0) == ACCEPTED
    lowest = math.inf
    for _ in range(60):
        _run(v, clock, 0.05)
        lowest = min(lowest, v.state()[0].z)
    p, vel = v.state()
    assert lowest == 0.0 and p == pytest.approx((4.0, 3.0, 0.0), abs=1e-6) and vel.norm() == 0
    assert v.landed_state == ON_GROUND and v.armed and any("Landing detected" in t for t in texts)
    _run(v, clock, 1.1)
    assert not v.armed and any("Disarmed by landing" in t for t in texts)


def test_vehicle_arm_in_the_air_is_accepted_and_changes_nothing():
    v, clock, texts = _airborne()
    before = (v.state(), v.mode, v.landed_state, len(texts))
    assert v.arm() == ACCEPTED
    assert v.arm(force=True) == ACCEPTED
    _run(v, clock, 1.0)
    assert (v.state(), v.mode, v.landed_state, len(texts)) == before and v.armed


def test_vehicle_rtl_returns_home_and_lands():
    v, clock, _ = _airborne(RTL_RETURN_ALT=4.0, MPC_Z_VEL_MAX_UP=5.0, MPC_LAND_SPEED=4.0, COM_DISARM_LAND=0.5)
    assert v.reposition(Vec3(20.0, 0.0, math.nan), 10.0) == ACCEPTED
    _run(v, clock, 6.0)
    assert v.state()[0].x == pytest.approx(20.0)
    assert v.rtl() == ACCEPTED
    _run(v, clock, 1.0)
    assert v.state()[0].z == pytest.approx(4.0)  # climbed to RTL_RETURN_ALT first
    _run(v, clock, 8.0)
    assert v.state()[0] == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    assert v.landed_state == ON_GROUND and not v.armed and v.mode is Mode.AUTO_LOITER


def test_vehicle_position_mode_flies_the_sticks_and_returns_when_they_stop():
    v, clock, texts = _airborne(MPC_VEL_MANUAL=4.0, NAV_RCL_ACT=2, RTL_RETURN_ALT=3.0)
    sticks = lambda: v.on_manual_control(0.5, 0.0, 0.5, 0.0)  # noqa: E731 - half forward, hover throttle
    sticks()
    assert v.set_mode(Mode.POSCTL) == ACCEPTED
    _run(v, clock, 2.0, every=sticks)
    p, vel = v.state()
    assert vel.y == pytest.approx(2.0) and vel.x == pytest.approx(0, abs=1e-9) and vel.z == 0  # north, level
    _run(v, clock, 0.6)  # COM_RC_LOSS_T is 0.5 s
    assert v.mode is Mode.AUTO_RTL and any("manual control lost" in t for t in texts)


def test_vehicle_auto_disarms_when_armed_without_taking_off():
    v, clock, texts = _vehicle(COM_DISARM_PRFLT=2.0)
    assert v.arm() == ACCEPTED
    _run(v, clock, 1.9)
    assert v.armed
    _run(v, clock, 0.2)
    assert not v.armed and any("preflight" in t for t in texts)


def test_vehicle_takeoff_mode_while_disarmed_waits_for_arming():
    v, clock, _ = _vehicle(MPC_TKO_SPEED=5.0)
    assert v.takeoff() == ACCEPTED and v.mode is Mode.AUTO_TAKEOFF
    _run(v, clock, 1.0)
    assert v.landed_state == ON_GROUND
    assert v.arm() == ACCEPTED
    _run(v, clock, 1.0)
    assert v.landed_state == IN_AIR and v.state()[0].z == pytest.approx(2.5)


def test_vehicle_modes_need_what_px4_needs():
    v, clock, texts = _vehicle()
    assert v.set_mode(Mode.POSCTL) == TEMPORARILY_REJECTED  # no manual control input
    assert v.set_mode(Mode.AUTO_MISSION) == TEMPORARILY_REJECTED  # no mission
    v.on_manual_control(0.0, 0.0, 0.5, 0.0)
    assert v.set_mode(Mode.POSCTL) == ACCEPTED
    assert any("POSCTL is currently not possible: no manual control" in t for t in texts)


def test_modes_and_params_encode_as_px4_does():
    for mode in Mode:
        assert decode_custom_mode(mode.custom_mode) is mode
        assert mode_from_set_mode(1, mode.main, mode.sub) is mode
    assert Mode.AUTO_LOITER.custom_mode == 0x03040000 and Mode.OFFBOARD.custom_mode == 0x00060000
    assert mode_from_set_mode(1, 4, 0) is Mode.AUTO_MISSION
    assert Mode.AUTO_LOITER.label == "AUTO.LOITER"
    p = ParamTable().lookup("NAV_RCL_ACT")
    assert from_wire(INT32, to_wire(p)) == 2 and to_wire(p) != 2.0  # bytewise, not a float conversion
