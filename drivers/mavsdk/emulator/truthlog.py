"""``--truth-log``: the TRUE state of every vehicle at each control step, as CSV, for scripts that measure it.

One file for all vehicles. Positions are local ENU metres about ``--origin`` (each
vehicle's boot offset added: vehicles are metres to kilometres apart, where the flat
offset is exact to millimetres), velocities ENU m/s. The position estimate (what
telemetry reports), offset the same way, is written beside the truth: ``est - truth``
is the estimate's error. The file is flushed at least once a second of emulator time
and on close.
"""

from __future__ import annotations

from typing import TextIO

from hail.types import Vec3

HEADER = ("time_s,system_id,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s,est_x_m,est_y_m,est_z_m,mode,armed,in_air,"
          "wind_e_m_s,wind_n_m_s,wind_u_m_s")
FLUSH_EVERY_S = 1.0


class TruthLog:
    def __init__(self, path: str):
        self.path = path
        self._file: TextIO | None = open(path, "w", encoding="utf-8", newline="")
        self._file.write(HEADER + "\n")
        self._file.flush()
        self._flushed_at_s = 0.0
        self.rows = 0

    def write(self, time_s: float, system_id: int, position: Vec3, velocity: Vec3, estimate: Vec3, mode: str,
              armed: bool, in_air: bool, wind: Vec3) -> None:
        f = self._file
        if f is None:
            return
        (x, y, z), (vx, vy, vz), (ex, ey, ez), (we, wn, wu) = position, velocity, estimate, wind
        f.write(f"{time_s:.3f},{system_id},{x:.4f},{y:.4f},{z:.4f},{vx:.4f},{vy:.4f},{vz:.4f},"
                f"{ex:.4f},{ey:.4f},{ez:.4f},{mode},{int(armed)},{int(in_air)},{we:g},{wn:g},{wu:g}\n")
        self.rows += 1
        if time_s - self._flushed_at_s >= FLUSH_EVERY_S:
            f.flush()
            self._flushed_at_s = time_s

    def close(self) -> None:
        if self._file is not None:
            self._file.flush()
            self._file.close()
            self._file = None
