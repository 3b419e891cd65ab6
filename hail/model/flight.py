"""The flight state machine every virtual vehicle shares: armed, in the air, the ground, the motion.

The simulator, the mock driver and the vehicle emulators keep their vehicle in a ``Flight``,
so they agree on what arming, taking off, landing and meeting the ground mean:

- arming an armed vehicle (on the ground or in the air) is accepted and changes nothing,
  as PX4 acknowledges it; disarming in the air is refused unless forced;
- a takeoff needs the vehicle armed and a target above the ground;
- goto and velocity need the vehicle in the air; hold and land on the ground do nothing;
- the ground stops every motion: a plan that reaches ``ground_z`` ends there, still and
  exactly on the ground, and the vehicle touches down (``in_air`` False) at that instant,
  whether it landed, flew a downward velocity, or flew a goto to a target below the ground
  (flown to the ground beneath it);
- touchdown does not disarm: the backend disarms at once (simulator, mock) or after its
  autopilot's delay (PX4's COM_DISARM_LAND).

A ``Flight`` is state and arithmetic without an event loop. The backend reads the state at
an instant and schedules its own event (a loop timer, a control tick) at ``touchdown_s``.
A refusal raises ``Refused``, a ``ValueError`` like the planners' for degenerate requests.
"""

from __future__ import annotations

from hail.types import Vec3

from .kinematics import (INF, Motion, Segment, plan_goto, plan_hold, plan_steady, plan_velocity, plan_vertical,
                         until_ground)

_STILL = Vec3()


class Refused(ValueError):
    """The vehicle refuses the command; the message is its reason (``not armed``)."""


class Flight:
    """One virtual vehicle: ``armed``, ``in_air``, ``ground_z`` (local up, m) and its ``motion``.

    ``touchdown_s`` is when the current motion meets the ground (None: it does not, or the
    vehicle is on the ground already); the backend calls ``touch_down`` then.
    """

    __slots__ = ("ground_z", "motion", "armed", "in_air", "touchdown_s")

    def __init__(self, position: Vec3, t_s: float = 0.0, *, ground_z: float = 0.0, in_air: bool = False,
                 armed: bool = False):
        p = Vec3(*position)
        if not in_air and p.z != ground_z:
            raise ValueError(f"a vehicle on the ground stands at z = {ground_z:g} m, not {p.z:g} m")
        self.ground_z = float(ground_z)
        self.motion = Motion((Segment(t_s, p, _STILL, _STILL),))
        self.armed, self.in_air = armed, in_air
        self.touchdown_s: float | None = None

    @classmethod
    def placed(cls, start: Vec3 | None, t_s: float = 0.0) -> "Flight":
        """A vehicle put at ``start``: above z = 0 it is flying (armed, holding); at or below,
        it stands on the ground there."""
        p = Vec3() if start is None else Vec3(*start)
        airborne = p.z > 0
        return cls(p, t_s, ground_z=0.0 if airborne else p.z, in_air=airborne, armed=airborne)

    # -- state ---------------------------------------------------------------
    def state_at(self, t_s: float) -> tuple[Vec3, Vec3]:
        """(position, velocity) at ``t_s``."""
        return self.motion.state_at(t_s)

    def position_at(self, t_s: float) -> Vec3:
        return self.motion.position_at(t_s)

    def _start(self, t_s: float, velocity: bool = True) -> tuple[Vec3, Vec3]:
        # The left limit of the velocity: a command issued at the instant of a planned stop keeps
        # the momentum it had (a non-stopping waypoint chain flies through).
        m = self.motion
        return m.position_at(t_s), (m.velocity_at(t_s, left=True) if velocity else _STILL)

    # -- arming ----------------------------------------------------------------
    def arm(self) -> bool:
        """Arm. False when it was armed already: accepted, and nothing changes (in the air too)."""
        if self.armed:
            return False
        self.armed = True
        return True

    def disarm(self, force: bool = False) -> bool:
        """Disarm; False when it was disarmed already. In the air only when forced (``Refused``
        otherwise); the vehicle then falls, which the backend plans."""
        if not self.armed:
            return False
        if self.in_air and not force:
            raise Refused("not landed")
        self.armed = False
        return True

    # -- ground ----------------------------------------------------------------
    def fly(self, motion: Motion) -> Motion:
        """Adopt ``motion``; in the air it stops where it meets the ground (see ``touchdown_s``)."""
        if self.in_air:
            motion, self.touchdown_s = until_ground(motion, self.ground_z)
        else:
            self.touchdown_s = None
        self.motion = motion
        return motion

    def lift_off(self) -> bool:
        """The vehicle leaves the ground: True, or False when it was in the air already."""
        if self.in_air:
            return False
        self.in_air = True
        return True

    def touch_down(self, t_s: float) -> None:
        """On the ground from ``t_s``: still, exactly at ground level beneath where it was."""
        self.in_air, self.touchdown_s = False, None
        m = self.motion
        last = m.segments[-1]
        if t_s >= m.end_time_s and last.p0.z == self.ground_z and last.v0 == _STILL and last.a == _STILL \
                and last.t1_s == INF:
            return  # the plan already ends resting on the ground (it was stopped there)
        p = m.position_at(t_s)
        self.motion = Motion((Segment(t_s, Vec3(p.x, p.y, self.ground_z), _STILL, _STILL),))

    # -- manoeuvres --------------------------------------------------------------
    def take_off(self, t_s: float, altitude_z: float, rate_m_s: float) -> Motion:
        """Climb (or descend, in the air) straight to ``altitude_z`` at ``rate_m_s``."""
        if not self.armed:
            raise Refused("not armed")
        if not altitude_z > self.ground_z:
            raise Refused("takeoff altitude not above the ground")
        motion = plan_vertical(t_s, self.motion.position_at(t_s), altitude_z, rate_m_s)
        self.in_air = True
        return self.fly(motion)

    def land(self, t_s: float, rate_m_s: float) -> Motion | None:
        """Descend straight to the ground at ``rate_m_s`` (touchdown at ``touchdown_s``);
        None on the ground, where there is nothing to do."""
        if not self.in_air:
            return None
        return self.fly(plan_vertical(t_s, self.motion.position_at(t_s), self.ground_z, rate_m_s))

    def goto(self, t_s: float, target: Vec3, speed_m_s: float, max_accel_m_s2: float | None = None,
             stop_at_target: bool = True) -> Motion:
        """Fly straight to ``target`` (to the ground beneath it when it is below the ground)."""
        if not self.in_air:
            raise Refused("not in air")
        ground_z = self.ground_z
        if target.z < ground_z:
            target = Vec3(target.x, target.y, ground_z)
        if max_accel_m_s2 is None:  # the speed jumps to cruise: the current velocity is not needed
            p = self.motion.position_at(t_s)
            motion = plan_goto(t_s, p, _STILL, target, speed_m_s, None, stop_at_target)
            if p.z > ground_z and target.z > ground_z:
                # A straight line between two points above the ground stays above it (only a braking
                # overshoot can dip below the line's ends): the simulator's usual goto skips the search.
                self.motion, self.touchdown_s = motion, None
                return motion
            return self.fly(motion)
        p, v = self._start(t_s)
        return self.fly(plan_goto(t_s, p, v, target, speed_m_s, max_accel_m_s2, stop_at_target))

    def velocity(self, t_s: float, velocity: Vec3, max_accel_m_s2: float | None = None) -> Motion:
        """Fly at ``velocity`` until told otherwise (or until the ground stops it)."""
        if not self.in_air:
            raise Refused("not in air")
        if max_accel_m_s2 is None:  # the velocity jumps: the current one is not needed
            velocity = velocity if type(velocity) is Vec3 else Vec3(*velocity)
            p = self.motion.position_at(t_s)
            motion = plan_steady(t_s, p, velocity)  # plan_velocity(t_s, p, _STILL, velocity), its start evaluated
            if velocity.z >= 0.0 and p.z - self.ground_z > 0.0:
                # until_ground's search, done: one level or climbing segment from above the ground
                # never meets it (the usual velocity command, flown in a layer)
                self.motion, self.touchdown_s = motion, None
                return motion
            return self.fly(motion)
        p, v = self._start(t_s)
        return self.fly(plan_velocity(t_s, p, v, velocity, max_accel_m_s2))

    def hold(self, t_s: float, max_accel_m_s2: float | None = None) -> Motion | None:
        """Stop where it is; None on the ground, where there is nothing to stop."""
        if not self.in_air:
            return None
        p, v = self._start(t_s, velocity=max_accel_m_s2 is not None)  # an instant stop needs no velocity
        return self.fly(plan_hold(t_s, p, v, max_accel_m_s2))
