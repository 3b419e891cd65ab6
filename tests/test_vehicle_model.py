"""The virtual-vehicle model (``hail.model``), and the backends built on it agreeing: the simulator,
the mock driver and the PX4 emulator's vehicle arm in the air as a no-op and stop at the ground."""

from __future__ import annotations

import math

import pytest

from hail import CommandRejected, clock
from hail.driver import RunContext, VehicleSpec
from hail.model import Flight, Refused, plan_goto, plan_hold, plan_velocity, plan_vertical, until_ground
from hail.model.kinematics import ground_contact_s
from hail.testing import MockDriver
from hail.types import Geodetic, Vec3
from hail_drivers.mavsdk.emulator.modes import Mode
from hail_drivers.mavsdk.emulator.params import ParamTable
from hail_drivers.mavsdk.emulator.setpoints import Setpoint
from hail_drivers.mavsdk.emulator.vehicle import ACCEPTED, Vehicle as Px4Vehicle
from hail_drivers.sim import SimDriver

ZERO = Vec3()
NAN3 = (math.nan, math.nan, math.nan)


# -- ground contact in the kinematics ---------------------------------------------------------------

def test_a_descent_is_cut_exactly_where_it_meets_the_ground():
    m, t_s = until_ground(plan_velocity(1.0, Vec3(0, 0, 5), ZERO, Vec3(2, 0, -1)), 0.0)
    assert t_s == pytest.approx(6.0)
    assert m.end_time_s == t_s
    p, v = m.state_at(100.0)
    assert p == pytest.approx((10.0, 0.0, 0.0)) and p.z == 0.0 and v == ZERO
    assert m.position_at(3.0) == pytest.approx((4, 0, 3))  # unchanged before the contact


def test_an_accelerating_descent_meets_the_ground_at_the_root_of_its_parabola():
    m, t_s = until_ground(plan_velocity(0.0, Vec3(0, 0, 2), ZERO, Vec3(0, 0, -10), max_accel_m_s2=1.0), 0.0)
    assert t_s == pytest.approx(2.0)  # 2 m at a = 1 m/s^2 from rest: t = sqrt(2 h / a)
    assert m.position_at(5.0).z == 0.0 and m.velocity_at(5.0) == ZERO


def test_plans_above_the_ground_are_left_as_they_are():
    level = plan_goto(0.0, Vec3(0, 0, 3), ZERO, Vec3(50, 0, 3), 5.0)
    assert until_ground(level, 0.0) == (level, None)
    climb = plan_vertical(0.0, Vec3(0, 0, 0), 5.0, 1.0)  # a takeoff starts on the ground
    assert until_ground(climb, 0.0) == (climb, None)
    braking = plan_hold(0.0, Vec3(0, 0, 3), Vec3(0, 0, -1), max_accel_m_s2=1.0)  # stops 0.5 m lower
    assert ground_contact_s(braking, 0.0) is None
    assert braking.position_at(10.0).z == pytest.approx(2.5)


def test_a_braking_descent_that_reaches_the_ground_is_cut_there():
    braking = plan_hold(0.0, Vec3(0, 0, 0.3), Vec3(0, 0, -1), max_accel_m_s2=1.0)  # would stop 0.5 m lower
    m, t_s = until_ground(braking, 0.0)
    assert t_s == pytest.approx(1 - math.sqrt(1 - 0.6))  # 0.3 = t - t^2 / 2
    assert m.position_at(5.0).z == 0.0


def test_a_plan_ending_on_the_ground_meets_it_at_its_end_and_is_kept():
    land = plan_vertical(0.0, Vec3(1, 2, 4), 0.0, 2.0)
    m, t_s = until_ground(land, 0.0)
    assert t_s == pytest.approx(2.0) and m.position_at(9.0) == Vec3(1, 2, 0)
    to_ground = plan_goto(0.0, Vec3(0, 0, 3), ZERO, Vec3(4, 0, 0), 5.0)
    m, t_s = until_ground(to_ground, 0.0)
    assert t_s == pytest.approx(1.0) and m.position_at(9.0) == pytest.approx((4, 0, 0))


# -- the flight state machine ------------------------------------------------------------------

def test_arming_an_armed_vehicle_is_accepted_and_changes_nothing():
    f = Flight(Vec3(0, 0, 5), in_air=True, armed=True)
    motion = f.motion
    assert f.arm() is False
    assert f.armed and f.in_air and f.motion is motion
    grounded = Flight(Vec3())
    assert grounded.arm() is True and grounded.armed and not grounded.in_air
    assert grounded.arm() is False


def test_disarming_in_the_air_needs_force():
    f = Flight(Vec3(0, 0, 5), in_air=True, armed=True)
    with pytest.raises(Refused, match="not landed"):
        f.disarm()
    assert f.armed
    assert f.disarm(force=True) is True and not f.armed and f.in_air  # it falls: the backend plans that
    assert f.disarm() is False


def test_takeoff_rules():
    f = Flight(Vec3(0, 0, 0))
    with pytest.raises(Refused, match="not armed"):
        f.take_off(0.0, 5.0, 1.0)
    f.arm()
    with pytest.raises(Refused, match="not above the ground"):
        f.take_off(0.0, 0.0, 1.0)
    assert not f.in_air
    f.take_off(0.0, 5.0, 1.0)
    assert f.in_air and f.touchdown_s is None and f.position_at(5.0) == Vec3(0, 0, 5)


def test_goto_and_velocity_need_the_air_hold_and_land_on_the_ground_do_nothing():
    f = Flight(Vec3(1, 1, 0), armed=True)
    for command in (lambda: f.goto(0.0, Vec3(5, 0, 2), 1.0), lambda: f.velocity(0.0, Vec3(1, 0, 0))):
        with pytest.raises(Refused, match="not in air"):
            command()
    motion = f.motion
    assert f.hold(0.0) is None and f.land(0.0, 1.0) is None and f.motion is motion


def test_placed_above_the_ground_it_flies():
    f = Flight.placed(Vec3(1, 2, 10))
    assert f.in_air and f.armed and f.ground_z == 0.0 and f.position_at(3.0) == Vec3(1, 2, 10)
    g = Flight.placed(Vec3(1, 2, -3))  # a lower ground
    assert not g.in_air and not g.armed and g.ground_z == -3.0
    with pytest.raises(ValueError):
        Flight(Vec3(0, 0, 2))  # on the ground, but above it


def test_a_goto_below_the_ground_flies_to_the_ground_beneath_the_target():
    f = Flight(Vec3(0, 0, 4), in_air=True, armed=True)
    f.goto(0.0, Vec3(3, 0, -10), 5.0)
    assert f.position_at(100.0) == pytest.approx((3, 0, 0)) and f.position_at(100.0).z == 0.0
    assert f.touchdown_s == pytest.approx(1.0)  # 5 m at 5 m/s
    f.touch_down(f.touchdown_s)
    assert not f.in_air and f.touchdown_s is None and f.armed  # touchdown does not disarm


def test_an_accelerated_goto_that_overshoots_towards_the_ground_stops_on_it():
    f = Flight(Vec3(0, 0, 1), in_air=True, armed=True)
    f.velocity(0.0, Vec3(0, 0, -4))  # diving at 4 m/s: 0.25 s from the ground
    f.goto(0.0, Vec3(0, 0, 0.5), 4.0, max_accel_m_s2=1.0)  # cannot brake within 0.5 m: it would dip 8 m below
    assert f.touchdown_s is not None and f.touchdown_s < 0.3
    assert min(f.position_at(0.01 * i).z for i in range(2000)) == 0.0


def test_touch_down_stops_a_vehicle_still_moving():
    f = Flight(Vec3(0, 0, 0.5), in_air=True, armed=True)
    f.velocity(0.0, Vec3(1, 0, 0))  # level flight: no contact
    assert f.touchdown_s is None
    f.touch_down(2.0)  # a forced touchdown (a backend's own landing detector)
    assert not f.in_air and f.position_at(9.0) == Vec3(2, 0, 0) and f.state_at(9.0)[1] == ZERO


# -- the backends agree ---------------------------------------------------------------------------

class DriverBackend:
    """The simulator or the mock, through the driver contract, on virtual time."""

    def __init__(self, driver):
        self.driver = driver
        self.disarms_at_touchdown = True

    async def airborne(self, altitude_m: float) -> None:
        await self.driver.connect()
        await self.driver.arm()
        await self.driver.takeoff(altitude_m)
        await clock.sleep(20)

    async def arm(self) -> None:
        await self.driver.arm()

    async def set_velocity(self, v: Vec3) -> None:
        await self.driver.set_velocity(v)

    async def goto(self, target: Vec3, speed_m_s: float) -> None:
        await self.driver.goto(target, speed_m_s)

    async def wait(self, seconds: float) -> None:
        await clock.sleep(seconds)

    def state(self):
        tel = self.driver.sample() if self.driver.sample() is not None else self.driver._snapshot()
        return tel.position, tel.velocity, tel.armed, tel.in_air

    async def close(self) -> None:
        await self.driver.close()


class Px4Backend:
    """The PX4 emulator's vehicle on a hand-driven clock, flown offboard as the MAVSDK driver flies it."""

    def __init__(self):
        self.t = 0.0
        self.texts: list[str] = []
        self.v = Px4Vehicle(Geodetic(47.4, 8.5, 488.0), ParamTable({"MPC_TKO_SPEED": 5.0}), lambda: self.t,
                            text=lambda severity, message: self.texts.append(message), fix_delay_s=0.0)
        self.setpoint = None
        self.disarms_at_touchdown = False  # after COM_DISARM_LAND

    def _step(self) -> None:
        self.t = round(self.t + 0.05, 10)
        if self.setpoint is not None:  # a stream, as PX4 requires in offboard
            self.setpoint = Setpoint(self.t, self.setpoint.position, self.setpoint.velocity, math.nan)
            self.v.on_setpoint(self.setpoint)
        self.v.tick()

    async def wait(self, seconds: float) -> None:
        for _ in range(int(round(seconds * 20))):
            self._step()

    async def airborne(self, altitude_m: float) -> None:
        self.v.tick()
        assert self.v.arm() == ACCEPTED and self.v.takeoff(488.0 + altitude_m) == ACCEPTED
        await self.wait(5)

    async def arm(self) -> None:
        result = self.v.arm()
        if result != ACCEPTED:
            raise CommandRejected("VEHICLE_REJECTED", f"MAV_RESULT {result}", "arm")

    def _offboard(self, position=NAN3, velocity=NAN3) -> None:
        self.setpoint = Setpoint(self.t, position, velocity, math.nan)
        self.v.on_setpoint(self.setpoint)
        if self.v.mode is not Mode.OFFBOARD:
            assert self.v.set_mode(Mode.OFFBOARD) == ACCEPTED

    async def set_velocity(self, v: Vec3) -> None:
        self._offboard(velocity=tuple(v))

    async def goto(self, target: Vec3, speed_m_s: float) -> None:
        self._offboard(position=tuple(target))

    def state(self):
        p, v = self.v.state()
        return p, v, self.v.armed, self.v.in_air

    async def close(self) -> None:
        pass


def _sim():
    return DriverBackend(SimDriver(VehicleSpec("s1", "sim"), RunContext(frame=None)))


def _mock():
    return DriverBackend(MockDriver.create("m1"))


BACKENDS = {"sim": _sim, "mock": _mock, "px4-emulator": Px4Backend}


@pytest.fixture(params=list(BACKENDS))
def backend(request):
    return BACKENDS[request.param]()


async def test_arming_in_the_air_is_accepted_and_changes_nothing(backend):
    await backend.airborne(5.0)
    p0, _, armed, in_air = backend.state()
    assert armed and in_air and p0.z == pytest.approx(5.0)
    await backend.arm()  # no refusal
    await backend.wait(1.0)
    p, v, armed, in_air = backend.state()
    assert armed and in_air and p == pytest.approx(p0) and v == pytest.approx(ZERO)
    await backend.close()


async def test_a_downward_velocity_command_stops_at_the_ground_and_lands(backend):
    await backend.airborne(5.0)
    await backend.set_velocity(Vec3(1.0, 0.0, -1.0))
    lowest, armed_at_touchdown = math.inf, None
    for _ in range(100):  # 10 s: it reaches the ground after about 5
        await backend.wait(0.1)
        p, _, armed, in_air = backend.state()
        lowest = min(lowest, p.z)
        if not in_air and armed_at_touchdown is None:
            armed_at_touchdown = armed
    p, v, armed, in_air = backend.state()
    assert lowest == 0.0 and p.z == 0.0  # on the ground, never below it
    assert not in_air and v == ZERO
    assert p.x == pytest.approx(5.0, abs=0.3)  # stopped where it touched down, not sliding on
    # the simulator and the mock disarm at touchdown; PX4 after COM_DISARM_LAND (2 s)
    assert armed_at_touchdown is not backend.disarms_at_touchdown
    assert not armed
    await backend.close()


async def test_a_goto_below_the_ground_ends_on_the_ground_beneath_the_target(backend):
    await backend.airborne(5.0)
    await backend.goto(Vec3(6.0, 0.0, -10.0), 2.0)
    lowest = math.inf
    for _ in range(200):
        await backend.wait(0.1)
        lowest = min(lowest, backend.state()[0].z)
    p, v, _, in_air = backend.state()
    assert lowest == 0.0 and p == pytest.approx((6.0, 0.0, 0.0), abs=1e-6) and p.z == 0.0
    assert not in_air and v == ZERO
    await backend.close()
