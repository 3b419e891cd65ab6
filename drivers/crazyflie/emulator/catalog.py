"""What an emulated Crazyflie exposes: its log variables and its parameters.

Log variables are read from a ``Sample`` (the vehicle at one instant, taken once per
log packet). Names and types are current firmware's (stateEstimate.* float with yaw in
degrees, pm.vbat float volts, supervisor.info uint16, ...). Parameters include what
cflib clients commonly read or write at connect (firmware revision, commander.enHighLevel,
stabilizer.estimator/controller, kalman.resetEstimation, ...); writes with an effect call
into the vehicle (``stabilizer.stop`` stops the motors, ``kalman.resetEstimation`` resets the
estimate, ``hlCommander.groupmask`` sets the high-level group).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import NamedTuple

from hail.types import Vec3

from . import toc as T
from .params import Param, ParamTable
from .vehicle import LOW_VOLTS, Vehicle

# pm.state (pm.h)
PM_BATTERY, PM_CHARGING, PM_CHARGED, PM_LOW_POWER, PM_SHUTDOWN = 0, 1, 2, 3, 4
# firmware.revision0/1: a fixed fake revision, the values of a clean tag build
FIRMWARE_REVISION0 = 0x20251100
FIRMWARE_REVISION1 = 0x0001
FIRMWARE_VERSION = "2025.11"


class Sample(NamedTuple):
    t_s: float
    position: Vec3  # the estimate
    velocity: Vec3
    yaw_deg: float
    vbat: float
    battery_fraction: float
    info: int
    variance_m2: float
    target: Vec3
    in_air: bool
    truth: Vec3
    external: Vec3


def sample(vehicle: Vehicle, t_s: float) -> Sample:
    vehicle.advance(t_s)
    truth, vel = vehicle.truth(t_s)
    est = vehicle.estimate
    position = est.to_estimate(truth)
    return Sample(t_s, position, vel, vehicle.estimated_yaw(t_s), vehicle.vbat(), vehicle.battery_fraction(),
                  vehicle.info_bits(t_s), est.variance_m2(t_s), vehicle.target, vehicle.flight.in_air, truth,
                  est.last_external or Vec3())


def _pm_state(s: Sample) -> int:
    return PM_LOW_POWER if s.vbat < LOW_VOLTS else PM_BATTERY


def _range_mm(s: Sample) -> float:
    return max(0.0, s.truth.z) * 1000.0  # a flow deck's downward ranger over flat ground


LogVar = tuple[str, str, int, Callable[[Sample], float]]

LOG_VARIABLES: tuple[LogVar, ...] = (
    ("stateEstimate", "x", T.LOG_FLOAT, lambda s: s.position.x),
    ("stateEstimate", "y", T.LOG_FLOAT, lambda s: s.position.y),
    ("stateEstimate", "z", T.LOG_FLOAT, lambda s: s.position.z),
    ("stateEstimate", "vx", T.LOG_FLOAT, lambda s: s.velocity.x),
    ("stateEstimate", "vy", T.LOG_FLOAT, lambda s: s.velocity.y),
    ("stateEstimate", "vz", T.LOG_FLOAT, lambda s: s.velocity.z),
    ("stateEstimate", "roll", T.LOG_FLOAT, lambda s: 0.0),
    ("stateEstimate", "pitch", T.LOG_FLOAT, lambda s: 0.0),
    ("stateEstimate", "yaw", T.LOG_FLOAT, lambda s: s.yaw_deg),
    ("stateEstimate", "qx", T.LOG_FLOAT, lambda s: 0.0),
    ("stateEstimate", "qy", T.LOG_FLOAT, lambda s: 0.0),
    ("stateEstimate", "qz", T.LOG_FLOAT, lambda s: math.sin(math.radians(s.yaw_deg) / 2)),
    ("stateEstimate", "qw", T.LOG_FLOAT, lambda s: math.cos(math.radians(s.yaw_deg) / 2)),
    ("stabilizer", "roll", T.LOG_FLOAT, lambda s: 0.0),
    ("stabilizer", "pitch", T.LOG_FLOAT, lambda s: 0.0),
    ("stabilizer", "yaw", T.LOG_FLOAT, lambda s: s.yaw_deg),
    ("stabilizer", "thrust", T.LOG_FLOAT, lambda s: 36000.0 if s.in_air else 0.0),
    ("pm", "vbat", T.LOG_FLOAT, lambda s: s.vbat),
    ("pm", "vbatMV", T.LOG_UINT16, lambda s: s.vbat * 1000.0),
    ("pm", "state", T.LOG_INT8, _pm_state),
    ("pm", "batteryLevel", T.LOG_UINT8, lambda s: round(100.0 * s.battery_fraction)),
    ("supervisor", "info", T.LOG_UINT16, lambda s: s.info),
    ("sys", "canfly", T.LOG_UINT8, lambda s: 1 if s.info & 0x08 else 0),
    ("sys", "isFlying", T.LOG_UINT8, lambda s: 1 if s.info & 0x10 else 0),
    ("sys", "isTumbled", T.LOG_UINT8, lambda s: 1 if s.info & 0x20 else 0),
    ("kalman", "varPX", T.LOG_FLOAT, lambda s: s.variance_m2),
    ("kalman", "varPY", T.LOG_FLOAT, lambda s: s.variance_m2),
    ("kalman", "varPZ", T.LOG_FLOAT, lambda s: s.variance_m2),
    ("kalman", "stateX", T.LOG_FLOAT, lambda s: s.position.x),
    ("kalman", "stateY", T.LOG_FLOAT, lambda s: s.position.y),
    ("kalman", "stateZ", T.LOG_FLOAT, lambda s: s.position.z),
    ("ctrltarget", "x", T.LOG_FLOAT, lambda s: s.target.x),
    ("ctrltarget", "y", T.LOG_FLOAT, lambda s: s.target.y),
    ("ctrltarget", "z", T.LOG_FLOAT, lambda s: s.target.z),
    ("locSrv", "x", T.LOG_FLOAT, lambda s: s.external.x),
    ("locSrv", "y", T.LOG_FLOAT, lambda s: s.external.y),
    ("locSrv", "z", T.LOG_FLOAT, lambda s: s.external.z),
    ("range", "zrange", T.LOG_UINT16, _range_mm),
)

LOG_TOC = T.Toc("log", [T.Entry(g, n, t) for g, n, t, _ in LOG_VARIABLES])
_GETTERS = tuple(fn for _, _, _, fn in LOG_VARIABLES)


class Values:
    """TOC-indexed log values of one sample, computed only for the variables a block reads."""

    __slots__ = ("_s",)

    def __init__(self, s: Sample):
        self._s = s

    def __getitem__(self, index: int) -> float:
        return _GETTERS[index](self._s)


def param_table(vehicle: Vehicle, serial: int, on_group_mask: Callable[[int], None],
                on_stop: Callable[[], None], on_reset_estimate: Callable[[], None]) -> ParamTable:
    """The parameters of vehicle number ``serial`` (its cpu.id words differ per vehicle)."""

    def stop(value):
        if value:
            on_stop()

    def reset(value):
        if value:
            on_reset_estimate()

    def limit(field_name: str):
        def write(value):
            if value > 0 and math.isfinite(value):
                vehicle.limits = replace(vehicle.limits, **{field_name: float(value)})
        return write

    lim = vehicle.limits
    return ParamTable([
        Param("firmware", "revision0", T.PARAM_UINT32, FIRMWARE_REVISION0, read_only=True),
        Param("firmware", "revision1", T.PARAM_UINT16, FIRMWARE_REVISION1, read_only=True),
        Param("firmware", "modified", T.PARAM_UINT8, 0, read_only=True),
        Param("cpu", "flash", T.PARAM_UINT16, 1024, read_only=True),
        Param("cpu", "id0", T.PARAM_UINT32, 0x48414C00, read_only=True),
        Param("cpu", "id1", T.PARAM_UINT32, 0x43460000, read_only=True),
        Param("cpu", "id2", T.PARAM_UINT32, serial, read_only=True),
        Param("commander", "enHighLevel", T.PARAM_UINT8, 0),
        Param("stabilizer", "estimator", T.PARAM_UINT8, 2),  # 2: Kalman
        Param("stabilizer", "controller", T.PARAM_UINT8, 1),  # 1: PID
        Param("stabilizer", "stop", T.PARAM_UINT8, 0, on_write=stop),
        Param("supervisor", "tmblChckEn", T.PARAM_UINT8, 1),
        Param("supervisor", "prefltTimeout", T.PARAM_UINT16, 30000),
        Param("supervisor", "landedTimeout", T.PARAM_UINT16, 3000),
        Param("hlCommander", "vtoff", T.PARAM_FLOAT, 0.5),
        Param("hlCommander", "vland", T.PARAM_FLOAT, 0.5),
        Param("hlCommander", "groupmask", T.PARAM_UINT8, 0, on_write=lambda v: on_group_mask(int(v))),
        Param("posCtlPid", "xVelMax", T.PARAM_FLOAT, lim.xy_vel_max_m_s, on_write=limit("xy_vel_max_m_s")),
        Param("posCtlPid", "zVelMax", T.PARAM_FLOAT, lim.z_vel_max_m_s, on_write=limit("z_vel_max_m_s")),
        Param("kalman", "resetEstimation", T.PARAM_UINT8, 0, on_write=reset),
        Param("locSrv", "extPosStdDev", T.PARAM_FLOAT, 0.01),
        Param("locSrv", "extQuatStdDev", T.PARAM_FLOAT, 4.5e-3),
        Param("deck", "bcFlow2", T.PARAM_UINT8, 0, read_only=True),
        Param("deck", "bcLighthouse4", T.PARAM_UINT8, 0, read_only=True),
        Param("pm", "lowVoltage", T.PARAM_FLOAT, LOW_VOLTS),
        Param("ring", "effect", T.PARAM_UINT8, 0),
    ])
