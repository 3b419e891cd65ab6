"""Telemetry streams: what PX4 sends unasked, at which rate, and how each message is built.

Each stream is a message id with a default rate (0: off until asked for), a builder
and a ``Periodic`` timer. MAV_CMD_SET_MESSAGE_INTERVAL changes a rate,
MAV_CMD_GET_MESSAGE_INTERVAL and MAV_CMD_REQUEST_MESSAGE(MESSAGE_INTERVAL) report
it, MAV_CMD_REQUEST_MESSAGE sends one message now. A builder returns None when PX4
would have nothing to say (no position before the GPS fix, no home before it is set).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import common as mav

from .timers import Periodic
from .vehicle import Vehicle

UINT16_MAX = 65535
INT16_MAX = 32767
MAX_RATE_HZ = 200.0

_SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
            | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mav.MAV_SYS_STATUS_SENSOR_GPS
            | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | mav.MAV_SYS_STATUS_SENSOR_YAW_POSITION | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | mav.MAV_SYS_STATUS_AHRS | mav.MAV_SYS_STATUS_SENSOR_BATTERY | mav.MAV_SYS_STATUS_PREARM_CHECK)

BATTERY_CELLS = 4
BATTERY_CAPACITY_MAH = 5000


@dataclass
class Stream:
    msg_id: int
    default_hz: float
    build: Callable[[], object]
    timer: Periodic | None = None


def _cell_mv(fraction: float) -> int:
    return int(round(1000 * (3.5 + 0.7 * fraction)))


STREAM_NAMES = ("HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED",
                "ATTITUDE", "ATTITUDE_QUATERNION", "BATTERY_STATUS", "HOME_POSITION", "GPS_RAW_INT", "ALTITUDE",
                "VFR_HUD", "SYSTEM_TIME", "GPS_GLOBAL_ORIGIN")


class Telemetry:
    """The streams of one vehicle (``STREAM_NAMES``); ``send(msg)`` puts a built message on the link.

    ``rates_hz`` replaces default rates by message id (0: off until asked for).
    """

    def __init__(self, vehicle: Vehicle, encoder, send: Callable[[object], None], position_hz: float = 20.0,
                 phase_s: float = 0.0, rates_hz: dict[int, float] | None = None):
        self.vehicle = vehicle
        self.m = encoder  # a pymavlink MAVLink object (its *_encode methods)
        self.send = send
        self.phase_s = phase_s
        self.streams: dict[int, Stream] = {}
        for msg_id, hz, build in (
            (mav.MAVLINK_MSG_ID_HEARTBEAT, 1.0, self.heartbeat),
            (mav.MAVLINK_MSG_ID_SYS_STATUS, 1.0, self.sys_status),
            (mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1.0, self.extended_sys_state),
            (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, position_hz, self.global_position_int),
            (mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, position_hz, self.local_position_ned),
            (mav.MAVLINK_MSG_ID_ATTITUDE, position_hz, self.attitude),
            (mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 0.0, self.attitude_quaternion),
            (mav.MAVLINK_MSG_ID_BATTERY_STATUS, 1.0, self.battery_status),
            (mav.MAVLINK_MSG_ID_HOME_POSITION, 0.5, self.home_position),
            (mav.MAVLINK_MSG_ID_GPS_RAW_INT, 1.0, self.gps_raw_int),
            (mav.MAVLINK_MSG_ID_ALTITUDE, 1.0, self.altitude),
            (mav.MAVLINK_MSG_ID_VFR_HUD, 4.0, self.vfr_hud),
            (mav.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0, self.system_time),
            (mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0.0, self.gps_global_origin),
        ):
            self.streams[msg_id] = Stream(msg_id, hz, build)
        for msg_id, hz in (rates_hz or {}).items():  # like PX4's ``mavlink stream -s NAME -r HZ``
            self.streams[msg_id].default_hz = min(hz, MAX_RATE_HZ)

    # -- scheduling --------------------------------------------------------
    def start(self) -> None:
        for s in self.streams.values():
            s.timer = Periodic(lambda s=s: self.send_once(s.msg_id), phase_s=self.phase_s)
            if s.default_hz > 0:
                s.timer.start(1.0 / s.default_hz)

    def stop(self) -> None:
        for s in self.streams.values():
            if s.timer is not None:
                s.timer.cancel()

    def send_once(self, msg_id: int) -> bool:
        stream = self.streams.get(msg_id)
        msg = stream.build() if stream is not None else None
        if msg is None:
            return False
        self.send(msg)
        return True

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 stops the stream, 0 restores its default, > 0 sets it."""
        stream = self.streams.get(msg_id)
        if stream is None or stream.timer is None or not math.isfinite(interval_us):
            return False
        if interval_us < 0:
            stream.timer.cancel()
        elif interval_us == 0:
            if stream.default_hz > 0:
                stream.timer.start(1.0 / stream.default_hz)
            else:
                stream.timer.cancel()
        else:
            stream.timer.start(max(interval_us * 1e-6, 1.0 / MAX_RATE_HZ))
        return True

    def interval_us(self, msg_id: int) -> int:
        """For MESSAGE_INTERVAL: the interval, -1 when stopped, 0 when the message is not available."""
        stream = self.streams.get(msg_id)
        if stream is None:
            return 0
        interval = stream.timer.interval_s if stream.timer is not None else None
        return -1 if interval is None else int(round(interval * 1e6))

    # -- builders ----------------------------------------------------------
    def _ms(self) -> int:
        return int(self.vehicle.clock() * 1000) & 0xFFFFFFFF

    def _us(self) -> int:
        return int(self.vehicle.clock() * 1e6)

    def heartbeat(self):
        v = self.vehicle
        status = mav.MAV_STATE_ACTIVE if v.armed else mav.MAV_STATE_STANDBY
        return self.m.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, v.mode.base_mode(v.armed),
                                       v.mode.custom_mode, status, 3)

    def sys_status(self):
        s = self.vehicle.snapshot()
        health = _SENSORS
        if not s.has_fix:
            health &= ~mav.MAV_SYS_STATUS_SENSOR_GPS
        if s.armed or not self._armable():
            health &= ~mav.MAV_SYS_STATUS_PREARM_CHECK
        current_ca = self._current_a(s) * 100
        return self.m.sys_status_encode(_SENSORS, _SENSORS, health, 250, _cell_mv(s.battery) * BATTERY_CELLS,
                                        int(current_ca), int(round(100 * s.battery)), 0, 0, 0, 0, 0, 0)

    def _armable(self) -> bool:
        v = self.vehicle
        return v.has_fix and v.battery >= 0.1 and v.cannot_run(v.mode) is None and not v.arming_blocked()

    @staticmethod
    def _current_a(s) -> float:
        return 15.0 if s.in_air else (1.0 if s.armed else 0.4)

    def extended_sys_state(self):
        return self.m.extended_sys_state_encode(mav.MAV_VTOL_STATE_UNDEFINED, self.vehicle.snapshot().landed_state)

    def global_position_int(self):
        s = self.vehicle.snapshot()
        if not s.has_fix:
            return None
        g, p, v = s.geodetic, s.position, s.velocity
        home_z = s.home.z if s.home is not None else 0.0
        hdg = int(round(math.degrees(s.yaw_ned_rad) * 100)) % 36000
        return self.m.global_position_int_encode(
            self._ms(), int(round(g.lat_deg * 1e7)), int(round(g.lon_deg * 1e7)), int(round(g.alt_m * 1000)),
            int(round((p.z - home_z) * 1000)), int(round(v.y * 100)), int(round(v.x * 100)),
            int(round(-v.z * 100)), hdg)

    def local_position_ned(self):
        s = self.vehicle.snapshot()
        if not s.has_fix:
            return None
        p, v = s.position, s.velocity
        return self.m.local_position_ned_encode(self._ms(), p.y, p.x, -p.z, v.y, v.x, -v.z)

    def _yaw(self) -> float:
        return (self.vehicle.yaw + math.pi) % (2 * math.pi) - math.pi

    def attitude(self):
        roll, pitch = self.vehicle.tilt()
        return self.m.attitude_encode(self._ms(), roll, pitch, self._yaw(), 0.0, 0.0, 0.0)

    def attitude_quaternion(self):
        y = self._yaw()
        roll, pitch = self.vehicle.tilt()
        if roll == 0.0 and pitch == 0.0:
            return self.m.attitude_quaternion_encode(self._ms(), math.cos(y / 2), 0.0, 0.0, math.sin(y / 2), 0.0, 0.0,
                                                     0.0)
        cr, sr, cp, sp, cy, sy = (math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2),
                                  math.cos(y / 2), math.sin(y / 2))
        return self.m.attitude_quaternion_encode(self._ms(), cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                                                 cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy, 0.0, 0.0,
                                                 0.0)

    def battery_status(self):
        s = self.vehicle.snapshot()
        cells = [_cell_mv(s.battery)] * BATTERY_CELLS + [UINT16_MAX] * (10 - BATTERY_CELLS)
        drain = self.vehicle.battery_drain_per_s
        remaining_s = int(s.battery / drain) if drain > 0 else 0
        return self.m.battery_status_encode(
            0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, INT16_MAX, cells,
            int(self._current_a(s) * 100), int(BATTERY_CAPACITY_MAH * (1.0 - s.battery)), -1,
            int(round(100 * s.battery)), remaining_s, mav.MAV_BATTERY_CHARGE_STATE_OK)

    def home_position(self):
        v = self.vehicle
        if v.home is None:
            return None
        h, g = v.home, v.home_geodetic
        return self.m.home_position_encode(int(round(g.lat_deg * 1e7)), int(round(g.lon_deg * 1e7)),
                                           int(round(g.alt_m * 1000)), h.y, h.x, -h.z, [1.0, 0.0, 0.0, 0.0],
                                           0.0, 0.0, 0.0, self._us())

    def gps_raw_int(self):
        s = self.vehicle.snapshot()
        if not s.has_fix:
            return self.m.gps_raw_int_encode(self._us(), mav.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, UINT16_MAX, UINT16_MAX,
                                             0, UINT16_MAX, 3)
        g, v = s.geodetic, s.velocity
        speed = v.norm_xy()
        cog = int(round(math.degrees(math.atan2(v.x, v.y)) * 100)) % 36000 if speed > 0.3 else UINT16_MAX
        alt_mm = int(round(g.alt_m * 1000))
        return self.m.gps_raw_int_encode(self._us(), mav.GPS_FIX_TYPE_3D_FIX, int(round(g.lat_deg * 1e7)),
                                         int(round(g.lon_deg * 1e7)), alt_mm, 70, 110, int(round(speed * 100)),
                                         cog, 12, alt_mm, 500, 800, 250, 0, 0)

    def altitude(self):
        s = self.vehicle.snapshot()
        if not s.has_fix:
            return None
        home_z = s.home.z if s.home is not None else 0.0
        ground_amsl = self.vehicle.frame.origin.alt_m + self.vehicle.ground_z
        return self.m.altitude_encode(self._us(), s.geodetic.alt_m, s.geodetic.alt_m, s.position.z,
                                      s.position.z - home_z, ground_amsl, s.position.z - self.vehicle.ground_z)

    def vfr_hud(self):
        s = self.vehicle.snapshot()
        speed = s.velocity.norm_xy()
        heading = int(round(math.degrees(s.yaw_ned_rad))) % 360
        return self.m.vfr_hud_encode(speed, speed, heading, 50 if s.in_air else 0, s.geodetic.alt_m, s.velocity.z)

    def system_time(self):
        return self.m.system_time_encode(time.time_ns() // 1000, self._ms())

    def gps_global_origin(self):
        """Where LOCAL_POSITION_NED is zero (the vehicle's EKF origin), once it has a position."""
        if not self.vehicle.has_fix:
            return None
        o = self.vehicle.frame.origin
        return self.m.gps_global_origin_encode(int(round(o.lat_deg * 1e7)), int(round(o.lon_deg * 1e7)),
                                               int(round(o.alt_m * 1000)), self._us())
