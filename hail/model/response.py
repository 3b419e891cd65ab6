"""A second-order point mass flown by a PX4-like position/velocity cascade, integrated at the control rate.

The analytic planners (``kinematics``) give the *reference* a multicopter's trajectory
generator would give (position and velocity feed-forward). Real autopilots do not fly
the reference exactly: they control on their *estimate* and the airframe answers with
a lag. ``PointMass.step`` does what PX4's multicopter position controller does:

- position loop: ``v_sp = v_ff + K_pos * (p_ref - p_est)`` on the axes that have a
  position reference (velocity-only axes take the feed-forward alone), limited to the
  horizontal and vertical speed limits;
- velocity loop: ``a_cmd = K_vel * (v_sp - v_est)``, limited to the acceleration limits;
- actuation: the true acceleration follows ``a_cmd`` with a first-order lag (tilting
  and thrust take time), so a stop from speed brakes past the stopping point.

The vehicle moves through air that may itself move (``wind``, ENU m/s): the ground
velocity is the air-relative velocity plus the wind, so a gust pushes the vehicle and
the loops, which see the (estimated) ground velocity, fight back. The ground stops it.

Pure arithmetic on floats without an event loop, so any emulator (PX4, Crazyflie, with
other gains) can integrate it on its own tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hail.types import Vec3

from .kinematics import INF, Motion, Segment

_STILL = Vec3()


@dataclass(frozen=True)
class CascadeGains:
    """Gains and limits of the cascade (PX4 names in the comments)."""

    pos_xy_1_s: float = 0.95  # MPC_XY_P
    pos_z_1_s: float = 1.0  # MPC_Z_P
    vel_xy_1_s: float = 1.8  # MPC_XY_VEL_P_ACC
    vel_z_1_s: float = 4.0  # MPC_Z_VEL_P_ACC
    accel_xy_m_s2: float = 3.0  # MPC_ACC_HOR
    accel_up_m_s2: float = 4.0  # MPC_ACC_UP_MAX
    accel_down_m_s2: float = 3.0  # MPC_ACC_DOWN_MAX
    lag_s: float = 0.2  # first-order lag of the achieved acceleration behind its command
    speed_xy_m_s: float = 12.0  # MPC_XY_VEL_MAX
    speed_up_m_s: float = 3.0  # MPC_Z_VEL_MAX_UP
    speed_down_m_s: float = 1.5  # MPC_Z_VEL_MAX_DN


def _clip_xy(x: float, y: float, limit: float) -> tuple[float, float]:
    n = math.hypot(x, y)
    if n > limit > 0:
        k = limit / n
        return x * k, y * k
    return x, y


class PointMass:
    """The true vehicle: ``position`` (m) and ground ``velocity`` (m/s), local ENU, above ``ground_z``."""

    __slots__ = ("px", "py", "pz", "vx", "vy", "vz", "ax", "ay", "az", "wx", "wy", "wz", "ground_z")

    def __init__(self, position: Vec3 = _STILL, ground_z: float = 0.0):
        self.px, self.py, self.pz = (float(c) for c in position)
        self.vx = self.vy = self.vz = 0.0  # air-relative velocity
        self.ax = self.ay = self.az = 0.0  # achieved acceleration
        self.wx = self.wy = self.wz = 0.0  # the wind of the last step
        self.ground_z = float(ground_z)

    @property
    def position(self) -> Vec3:
        return Vec3(self.px, self.py, self.pz)

    @property
    def velocity(self) -> Vec3:
        """Ground velocity: air-relative plus the wind (zero on the ground)."""
        return Vec3(self.vx + self.wx, self.vy + self.wy, self.vz + self.wz)

    @property
    def on_ground(self) -> bool:
        return self.pz <= self.ground_z

    def step(self, dt_s: float, gains: CascadeGains, ref_position: tuple[float, float, float],
             ref_velocity: tuple[float, float, float], est_position: Vec3, est_velocity: Vec3,
             wind: Vec3 = _STILL, climb_limit_m_s: float = INF) -> None:
        """Advance ``dt_s``: the cascade on the estimate, then the lagged airframe, then the ground.

        ``ref_position`` axes that are NaN are velocity-only; NaN feed-forward counts as zero.
        """
        if dt_s <= 0:
            return
        g = gains
        # position loop -> velocity setpoint
        sp = []
        for ref_p, ref_v, est_p, k in zip(ref_position, ref_velocity, est_position,
                                          (g.pos_xy_1_s, g.pos_xy_1_s, g.pos_z_1_s)):
            ff = ref_v if math.isfinite(ref_v) else 0.0
            sp.append(ff + k * (ref_p - est_p) if math.isfinite(ref_p) else ff)
        vsx, vsy = _clip_xy(sp[0], sp[1], g.speed_xy_m_s)
        vsz = min(sp[2], g.speed_up_m_s, climb_limit_m_s) if sp[2] > 0 else max(sp[2], -g.speed_down_m_s)
        # velocity loop -> acceleration command
        ex, ey, ez = est_velocity
        acx, acy = _clip_xy(g.vel_xy_1_s * (vsx - ex), g.vel_xy_1_s * (vsy - ey), g.accel_xy_m_s2)
        acz = g.vel_z_1_s * (vsz - ez)
        acz = min(acz, g.accel_up_m_s2) if acz > 0 else max(acz, -g.accel_down_m_s2)
        self._integrate(dt_s, g.lag_s, acx, acy, acz, wind)

    def settle(self, dt_s: float, rate_m_s: float, wind: Vec3 = _STILL) -> None:
        """Motors at idle or landing: sink straight down at ``rate_m_s`` to the ground and rest there."""
        if dt_s <= 0:
            return
        self.vx = self.vy = 0.0
        self.ax = self.ay = self.az = 0.0
        self.vz = -abs(rate_m_s) if self.pz > self.ground_z else 0.0
        self.wx = self.wy = self.wz = 0.0
        self.pz = max(self.ground_z, self.pz + self.vz * dt_s)
        if self.pz <= self.ground_z:
            self.vz = 0.0

    def _integrate(self, dt: float, lag_s: float, acx: float, acy: float, acz: float, wind: Vec3) -> None:
        k = 1.0 - math.exp(-dt / lag_s) if lag_s > 0 else 1.0
        self.ax += (acx - self.ax) * k
        self.ay += (acy - self.ay) * k
        self.az += (acz - self.az) * k
        self.vx += self.ax * dt
        self.vy += self.ay * dt
        self.vz += self.az * dt
        self.wx, self.wy, self.wz = wind
        self.px += (self.vx + self.wx) * dt
        self.py += (self.vy + self.wy) * dt
        self.pz += (self.vz + self.wz) * dt
        if self.pz <= self.ground_z:  # the ground stops it
            self.pz = self.ground_z
            if self.vz + self.wz < 0:
                self.vz, self.wz = -self.wz if self.wz > 0 else 0.0, 0.0
                self.az = max(self.az, 0.0)


def ramped_climb(t0_s: float, p0: Vec3, target_z: float, speed_m_s: float, ramp_s: float, gain_1_s: float,
                 done_within_m: float = 0.05, step_s: float = 0.05) -> Motion:
    """A takeoff reference as PX4 builds one: the climb-speed limit ramps from 0 to ``speed_m_s`` over
    ``ramp_s`` (MPC_TKO_RAMP_T) and the position gain (MPC_Z_P) slows the climb near ``target_z``.

    Piecewise constant-acceleration segments ``step_s`` long until within ``done_within_m`` of the
    target, then still exactly at the target (``end_time_s`` is when the takeoff is done).
    """
    p0 = Vec3(*p0)
    z, v, t = p0.z, 0.0, t0_s
    segs = []
    while target_z - z > done_within_m and len(segs) < 100_000:
        ramp = speed_m_s * min(1.0, (t - t0_s + step_s) / ramp_s) if ramp_s > 0 else speed_m_s
        v_next = max(0.0, min(speed_m_s, ramp, gain_1_s * (target_z - z)))
        a = (v_next - v) / step_s
        segs.append(Segment(t, Vec3(p0.x, p0.y, z), Vec3(0.0, 0.0, v), Vec3(0.0, 0.0, a), t + step_s))
        z += v * step_s + 0.5 * a * step_s * step_s
        v, t = v_next, t + step_s
    segs.append(Segment(t, Vec3(p0.x, p0.y, max(target_z, p0.z)), _STILL, _STILL))
    return Motion(tuple(segs))
