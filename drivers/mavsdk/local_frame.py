"""The vehicle's own local NED frame, tied to the run's ENU frame.

PX4 reports WGS84 (GLOBAL_POSITION_INT) and local NED about its EKF origin (usually
where it booted); offboard setpoints are local NED. Each pair of global and local
positions says where that origin is; targets in the run's frame are carried to it
through WGS84, so every vehicle flies in one frame whatever its boot point.
"""

from __future__ import annotations

from hail.frames import Frame, enu_to_ned, ned_to_enu
from hail.types import Geodetic, Vec3


class LocalFrame:
    def __init__(self, run_frame: Frame):
        self.run_frame = run_frame
        self._local: Frame | None = None  # ENU about the vehicle's local origin

    @property
    def known(self) -> bool:
        return self._local is not None

    def fix(self, global_position: Geodetic, local_ned: tuple[float, float, float]) -> None:
        """Both positions of the same instant: the local origin lies ``-local`` away."""
        offset = ned_to_enu(local_ned)
        n_m = self.run_frame.geoid_separation_m  # the same datum as the run frame: altitudes are AMSL
        origin = Frame(global_position, n_m).to_geodetic(Vec3(-offset.x, -offset.y, -offset.z))
        self._local = Frame(origin, n_m)

    def to_ned(self, position: Vec3) -> tuple[float, float, float]:
        """A point of the run's ENU frame as local NED metres."""
        if self._local is None:
            raise RuntimeError("local frame not known yet")
        return enu_to_ned(self._local.to_enu(self.run_frame.to_geodetic(position)))

    def from_ned(self, local_ned) -> Vec3:
        """A local NED point in the run's ENU frame."""
        if self._local is None:
            raise RuntimeError("local frame not known yet")
        return self.run_frame.to_enu(self._local.to_geodetic(ned_to_enu(local_ned)))
