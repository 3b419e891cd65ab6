"""The parameter table: a small realistic PX4 set, stored as PX4 stores it.

Values are kept as float32 / int32. On the wire (PARAM_VALUE, PARAM_SET) PX4 uses
the *bytewise* encoding (it advertises MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE):
an INT32 travels as the four bytes of the integer reinterpreted as a float, not
converted to one. ``to_wire`` / ``from_wire`` do that.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

REAL32 = 9  # MAV_PARAM_TYPE_REAL32
INT32 = 6  # MAV_PARAM_TYPE_INT32


@dataclass
class Param:
    name: str
    type: int
    value: float | int
    doc: str


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def to_wire(param: Param) -> float:
    if param.type == INT32:
        return struct.unpack("<f", struct.pack("<i", int(param.value)))[0]
    return _f32(float(param.value))


def from_wire(param_type: int, wire_value: float) -> float | int:
    if param_type == INT32:
        return struct.unpack("<i", struct.pack("<f", wire_value))[0]
    return _f32(wire_value)


# name, type, default, what it does in the emulator
_DEFAULTS = (
    ("MIS_TAKEOFF_ALT", REAL32, 2.5, "takeoff altitude above home (m), also the minimum takeoff clearance"),
    ("MPC_XY_CRUISE", REAL32, 5.0, "horizontal speed of repositions and RTL (m/s) until DO_CHANGE_SPEED"),
    ("MPC_XY_VEL_MAX", REAL32, 12.0, "horizontal speed limit (m/s), offboard and repositions"),
    ("MPC_Z_VEL_MAX_UP", REAL32, 3.0, "climb speed limit (m/s)"),
    ("MPC_Z_VEL_MAX_DN", REAL32, 1.5, "descent speed limit (m/s)"),
    ("MPC_TKO_SPEED", REAL32, 1.5, "takeoff climb rate (m/s)"),
    ("MPC_LAND_SPEED", REAL32, 0.7, "landing descent rate (m/s)"),
    ("MPC_ACC_HOR", REAL32, 3.0, "acceleration limit (m/s^2); 0 changes speed instantly"),
    ("MPC_VEL_MANUAL", REAL32, 10.0, "full-stick horizontal speed in manual modes (m/s)"),
    ("MPC_XY_P", REAL32, 0.95, "horizontal position gain (1/s): offboard, and the realistic profile's cascade"),
    ("MPC_Z_P", REAL32, 1.0, "vertical position gain (1/s) of the realistic profile's cascade and takeoff"),
    ("MPC_TKO_RAMP_T", REAL32, 3.0, "realistic profile: the takeoff climb speed ramps up over this time (s)"),
    ("COM_SPOOLUP_TIME", REAL32, 1.0, "realistic profile: after arming, a takeoff climbs only after this spool-up (s)"),
    ("COM_OF_LOSS_T", REAL32, 1.0, "offboard setpoint loss timeout (s)"),
    ("COM_OBL_RC_ACT", INT32, 0, "offboard loss action. ideal profile: 3 Return, 4 Land, otherwise Hold; realistic: "
                                 "PX4's 0 Position, 1 Altitude, 2 Stabilized (each needs manual control, else "
                                 "Return), 3 Return, 4 Land, 5 Hold, 6 Terminate (Land here), 7 Disarm"),
    ("COM_RC_IN_MODE", INT32, 3, "manual control source; 4: stick input disabled (MANUAL_CONTROL is ignored)"),
    ("COM_RC_LOSS_T", REAL32, 0.5, "manual control loss timeout (s)"),
    ("NAV_RCL_ACT", INT32, 2, "manual control loss action in manual modes: 2 Return, 3 Land, otherwise Hold"),
    ("NAV_DLL_ACT", INT32, 0, "data link loss action (not emulated: the vehicle carries on)"),
    ("COM_DISARM_LAND", REAL32, 2.0, "disarm this long after touchdown (s); <= 0 never"),
    ("COM_DISARM_PRFLT", REAL32, 10.0, "disarm this long after arming without takeoff (s); <= 0 never"),
    ("COM_HOME_EN", INT32, 1, "set home at first fix and at every arming"),
    ("RTL_RETURN_ALT", REAL32, 60.0, "RTL climbs to at least this height above home (m)"),
    ("MAV_SYS_ID", INT32, 1, "MAVLink system id (set from the command line)"),
    ("MAV_COMP_ID", INT32, 1, "MAVLink component id"),
    ("MAV_TYPE", INT32, 2, "MAV_TYPE_QUADROTOR"),
    ("SYS_AUTOSTART", INT32, 4001, "airframe (x500 quadrotor)"),
    ("BAT1_N_CELLS", INT32, 4, "battery cells"),
)


class ParamTable:
    """Name-ordered parameters with stable indices (PARAM_VALUE needs index and count)."""

    def __init__(self, overrides: dict[str, float | int] | None = None):
        self._params = [Param(n, t, v, d) for n, t, v, d in sorted(_DEFAULTS)]
        self._by_name = {p.name: p for p in self._params}
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __len__(self) -> int:
        return len(self._params)

    def __iter__(self):
        return iter(self._params)

    def index_of(self, name: str) -> int:
        return self._params.index(self._by_name[name])

    def by_index(self, index: int) -> Param | None:
        return self._params[index] if 0 <= index < len(self._params) else None

    def lookup(self, name: str) -> Param | None:
        return self._by_name.get(name)

    def get(self, name: str) -> float | int:
        return self._by_name[name].value

    def set(self, name: str, value: float | int) -> Param:
        p = self._by_name[name]
        p.value = int(value) if p.type == INT32 else _f32(float(value))
        return p
