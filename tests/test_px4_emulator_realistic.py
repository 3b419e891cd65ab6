"""``hail emulate px4 --profile realistic``: each calibration figure measured on the emulated vehicle.

The fast tests drive the emulator's ``Vehicle`` on a hand-driven clock (no sockets) and
measure one figure each against the band documented in docs/px4-emulator.md (the
figures measured on PX4 SITL, with room for the sample). Each also measures the ideal
profile and checks that it falls outside the band, so a test fails if its feature were
missing. The slow tests run the emulator process and the real MAVSDK over loopback.
"""

from __future__ import annotations

import asyncio
import csv
import dataclasses
import math
import os
import tempfile
import time

import pytest

pytest.importorskip("pymavlink")

from hail.model.estimate import EstimateError, EstimateSpec, Wander  # noqa: E402
from hail.model.response import CascadeGains, PointMass  # noqa: E402
from hail.types import Geodetic, Vec3  # noqa: E402
from hail_drivers.mavsdk.emulator import cli as emu_cli  # noqa: E402
from hail_drivers.mavsdk.emulator.modes import Mode  # noqa: E402
from hail_drivers.mavsdk.emulator.params import ParamTable  # noqa: E402
from hail_drivers.mavsdk.emulator.profile import ideal, realistic  # noqa: E402
from hail_drivers.mavsdk.emulator.setpoints import Setpoint  # noqa: E402
from hail_drivers.mavsdk.emulator.truthlog import HEADER, TruthLog  # noqa: E402
from hail_drivers.mavsdk.emulator.vehicle import (  # noqa: E402
    ACCEPTED, HEADING_NOT_STABLE, TEMPORARILY_REJECTED, Gust, Vehicle)
from px4_harness import FAST, ORIGIN, Emulator, free_port, profile  # noqa: E402

NAN = math.nan
FREE = (NAN, NAN, NAN)


# -- the vehicle on a hand-driven clock ------------------------------------------------------------


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _vehicle(prof, seed: int = 1, gusts=(), **params) -> tuple[Vehicle, Clock, list[str]]:
    clock, texts = Clock(), []
    v = Vehicle(Geodetic(*ORIGIN), ParamTable(params), clock, text=lambda sev, msg: texts.append(msg),
                fix_delay_s=0.0, profile=prof, seed=seed, gusts=gusts)
    v.tick()
    return v, clock, texts


def _run(v: Vehicle, clock: Clock, seconds: float, every=None, each=None) -> None:
    """``seconds`` of control steps at the vehicle's rate; ``every()`` before, ``each()`` after each step."""
    dt = 1.0 / v.control_hz
    for _ in range(int(round(seconds * v.control_hz))):
        clock.t = round(clock.t + dt, 9)
        if every is not None:
            every()
        v.tick()
        if each is not None:
            each()


def _airborne(prof, seed: int = 1, **params):
    """Armed (after the arming delay), taken off to MIS_TAKEOFF_ALT and holding."""
    v, clock, texts = _vehicle(prof, seed, **params)
    _run(v, clock, v.arming_ready_s + 0.1)
    assert v.arm() == ACCEPTED and v.takeoff() == ACCEPTED
    _run(v, clock, 10.0)
    assert v.mode is Mode.AUTO_LOITER and v.in_air
    return v, clock, texts


def _p95(values) -> float:
    s = sorted(values)
    return s[int(0.95 * (len(s) - 1))]


# -- 1. the position estimate ------------------------------------------------------------------------


def _estimate_error_p95(prof, seeds=(1, 2, 3, 4), seconds=180.0) -> tuple[float, float]:
    """Estimate minus truth while holding, pooled over vehicles: (horizontal p95, vertical p95)."""
    horizontal, vertical = [], []
    for seed in seeds:
        v, clock, _ = _airborne(prof, seed)

        def sample():
            e = v.state()[0] - v.true_state()[0]
            horizontal.append(math.hypot(e.x, e.y))
            vertical.append(abs(e.z))
        _run(v, clock, seconds, each=sample)
    return _p95(horizontal), _p95(vertical)


def test_estimate_error_p95_is_half_a_metre_horizontally_and_a_quarter_vertically():
    h, z = _estimate_error_p95(realistic())
    assert 0.35 <= h <= 0.65 and 0.18 <= z <= 0.38, (h, z)
    assert _estimate_error_p95(ideal(), seeds=(1,), seconds=20.0) == (0.0, 0.0)  # the ideal reports the truth


def test_estimate_error_is_reproducible_per_seed_and_different_per_vehicle():
    def errors(seed):
        v, clock, _ = _vehicle(realistic(), seed)
        out = []
        _run(v, clock, 5.0, each=lambda: out.append(v.state()[0] - v.true_state()[0]))
        return out
    assert errors(7) == errors(7)
    assert errors(7) != errors(8)
    cfg = emu_cli.configs(emu_cli.build_parser().parse_args(["--count", "2", "--profile", "realistic",
                                                             "--seed", "5"]))
    assert cfg[0].vehicle_seed != cfg[1].vehicle_seed  # each vehicle its own stream


def test_estimate_error_model_has_the_sigma_it_is_given():
    import random
    spec = EstimateSpec(Wander(0.3, 10.0, 2.0), Wander(0.1, 10.0, 2.0))
    est, xs, zs = EstimateError(spec, random.Random(3)), [], []
    for _ in range(200_000):  # 4000 s at 50 Hz: hundreds of correlation times
        est.step(0.02)
        xs.append(est.position_error.x)
        zs.append(est.position_error.z)
    sd = lambda a: math.sqrt(sum(x * x for x in a) / len(a))  # noqa: E731
    assert sd(xs) == pytest.approx(0.3, rel=0.2) and sd(zs) == pytest.approx(0.1, rel=0.2)


# -- 2. the second-order response ----------------------------------------------------------------------


def _stop_from(prof, seed: int = 1, speed: float = 2.0):
    """Fly north at ``speed`` (offboard velocity), then Hold: (overshoot past the true point where Hold was
    entered, how far the truth came back from its peak, the estimate's distance from the hold point 12 s on)."""
    v, clock, _ = _airborne(prof, seed)
    go = lambda: v.on_setpoint(Setpoint(clock(), FREE, (0.0, speed, 0.0), NAN))  # noqa: E731
    go()
    assert v.set_mode(Mode.OFFBOARD) == ACCEPTED
    _run(v, clock, 6.0, every=go)
    assert v.true_state()[1].y == pytest.approx(speed, abs=0.1)
    assert v.set_mode(Mode.AUTO_LOITER) == ACCEPTED
    start, hold = v.true_state()[0], v.motion.segments[-1].p0
    track = []
    _run(v, clock, 12.0, each=lambda: track.append(v.true_state()[0].y - start.y))
    peak = max(track)
    return peak, peak - track[-1], (v.state()[0] - hold).norm_xy()


def test_stop_from_2_m_s_overshoots_about_a_metre_then_drifts_back():
    for seed in (1, 2, 3):
        overshoot, came_back, off_hold = _stop_from(realistic(), seed)
        assert 0.7 <= overshoot <= 1.3, (seed, overshoot)
        assert came_back >= 0.5 and off_hold <= 0.3, (seed, came_back, off_hold)
    overshoot, came_back, _ = _stop_from(ideal())
    assert not 0.7 <= overshoot <= 1.3 and came_back == pytest.approx(0.0, abs=1e-9)  # the ideal stops dead


def _tracking(prof, seed: int, speed: float, with_position: bool, seconds: float = 120.0) -> list[float]:
    """True horizontal speeds while following offboard setpoints moving north at ``speed`` (sent at 25 Hz),
    from 5 s after the start."""
    v, clock, _ = _airborne(prof, seed)
    p0, t0 = v.state()[0], clock()

    def send():
        if with_position:
            v.on_setpoint(Setpoint(clock(), (p0.x, p0.y + speed * (clock() - t0), p0.z), (0.0, speed, 0.0), NAN))
        else:
            v.on_setpoint(Setpoint(clock(), FREE, (0.0, speed, 0.0), NAN))
    send()
    assert v.set_mode(Mode.OFFBOARD) == ACCEPTED
    speeds, k = [], [0]

    def every():
        k[0] += 1
        if k[0] % max(1, round(v.control_hz / 25)) == 0:
            send()

    def each():
        if clock() - t0 > 5.0:
            speeds.append(v.true_state()[1].norm_xy())
    _run(v, clock, seconds, every=every, each=each)
    return speeds


def _excess(speeds, speed) -> tuple[float, float, float]:
    """(fraction of samples faster than ``speed`` by more than 1 %, p95, max)."""
    return sum(s > 1.01 * speed for s in speeds) / len(speeds), _p95(speeds), max(speeds)


def test_position_and_velocity_setpoints_at_half_a_metre_per_second_are_chased():
    speeds = [s for seed in (1, 2) for s in _tracking(realistic(), seed, 0.5, with_position=True)]
    fraction, p95, peak = _excess(speeds, 0.5)
    assert 0.22 <= fraction <= 0.40 and 0.65 <= p95 <= 0.85 and 0.75 <= peak <= 1.2, (fraction, p95, peak)
    fraction, p95, peak = _excess(_tracking(ideal(), 1, 0.5, with_position=True, seconds=30.0), 0.5)
    assert fraction < 0.05 and p95 == pytest.approx(0.5, abs=0.01)  # the ideal flies the setpoint exactly


def test_velocity_setpoints_are_tracked_by_the_velocity_loop():
    for speed in (0.5, 1.0, 2.0):
        speeds = _tracking(realistic(), 3, speed, with_position=False, seconds=60.0)
        fraction, p95, _ = _excess(speeds, speed)
        assert speed * 0.97 <= p95 <= speed * 1.05, (speed, p95)
        assert fraction < 0.1  # no chasing: nothing to chase
        assert max(speeds) - min(speeds) > 0.005  # and yet not the ideal's exact speed (the loop works on noise)


def test_point_mass_brakes_past_a_step_with_the_lag_and_not_without():
    def overshoot(lag_s):
        m = PointMass(Vec3(0.0, 0.0, 10.0))
        m.vy = 2.0
        gains = CascadeGains(lag_s=lag_s)
        peak = 0.0
        for _ in range(500):
            m.step(0.02, gains, (0.0, 0.0, 10.0), (0.0, 0.0, 0.0), m.position, m.velocity)
            peak = max(peak, m.py)
        return peak, m.py
    with_lag, without = overshoot(0.2), overshoot(0.0)
    assert 0.7 <= with_lag[0] <= 1.3 and abs(with_lag[1]) < 0.05
    assert with_lag[0] > without[0] + 0.2  # the lag is what carries it about a metre past


def test_the_vehicle_tilts_to_accelerate_and_the_ideal_one_stays_level():
    v, clock, _ = _airborne(realistic())
    go = lambda: v.on_setpoint(Setpoint(clock(), FREE, (0.0, 3.0, 0.0), 0.0))  # noqa: E731 - north, facing north
    go()
    assert v.set_mode(Mode.OFFBOARD) == ACCEPTED
    _run(v, clock, 0.3, every=go)
    roll, pitch = v.tilt()
    assert math.degrees(pitch) < -5.0 and abs(math.degrees(roll)) < 3.0  # nose down to speed up north
    _run(v, clock, 5.0, every=go)
    assert abs(math.degrees(v.tilt()[1])) < 2.0  # level at a steady speed
    v, clock, _ = _airborne(ideal())
    assert v.tilt() == (0.0, 0.0)


# -- 3. takeoff ------------------------------------------------------------------------------------------


def _takeoff(prof, seed: int = 1) -> tuple[float, float, float, list[str]]:
    """Arm, take off at once: (seconds until Hold, altitude above home then, seconds to 90 % of it)."""
    v, clock, texts = _vehicle(prof, seed)
    _run(v, clock, v.arming_ready_s + 0.1)
    assert v.arm() == ACCEPTED and v.takeoff() == ACCEPTED
    t0, ninety = clock(), [None]

    def each():
        if ninety[0] is None and v.state()[0].z - v.home.z >= 0.9 * 2.5:
            ninety[0] = clock() - t0
    while v.mode is Mode.AUTO_TAKEOFF and clock() - t0 < 20:
        _run(v, clock, 1.0 / v.control_hz, each=each)
    return clock() - t0, v.state()[0].z - v.home.z, ninety[0], texts


def test_takeoff_ramps_its_climb_and_takes_five_to_seven_seconds():
    for seed in (1, 2, 3):
        done_s, height, ninety_s, texts = _takeoff(realistic(), seed)
        assert 5.0 <= done_s <= 7.0 and height == pytest.approx(2.5, abs=0.15), (done_s, height)
        assert ninety_s >= 3.5  # ramped: no straight climb at MPC_TKO_SPEED
        assert "Using default takeoff altitude: 2.5 m" in texts
    done_s, _, _, _ = _takeoff(ideal())
    assert done_s < 5.0


def test_takeoff_below_home_climbs_to_the_default_altitude_with_px4_words():
    v, clock, texts = _vehicle(realistic())
    _run(v, clock, v.arming_ready_s + 0.1)
    assert v.arm() == ACCEPTED
    assert v.takeoff(v.home_amsl_m() - 5.0) == ACCEPTED
    assert texts[-2:] == ["Using default takeoff altitude: 2.5 m", "Takeoff detected"]
    _run(v, clock, 10.0)
    assert v.mode is Mode.AUTO_LOITER and v.state()[0].z - v.home.z == pytest.approx(2.5, abs=0.15)
    v, clock, texts = _vehicle(ideal())  # the ideal profile keeps its words
    assert v.arm() == ACCEPTED and v.takeoff(v.home_amsl_m() - 5.0) == ACCEPTED
    assert "Using minimum takeoff altitude: 2.50 m" in texts[-2:]


# -- 4. arming after boot ----------------------------------------------------------------------------------


def test_arming_is_refused_with_px4_words_until_the_heading_settles():
    delays = []
    for seed in range(1, 9):
        v, clock, texts = _vehicle(realistic(), seed)
        delays.append(v.arming_ready_s)
        assert 5.0 <= v.arming_ready_s <= 10.0
        _run(v, clock, 4.0)
        assert v.has_fix and v.arming_blocked()
        assert v.arm() == TEMPORARILY_REJECTED and texts[-1] == HEADING_NOT_STABLE and not v.armed
        _run(v, clock, v.arming_ready_s - clock() - 0.1)
        assert v.arm() == TEMPORARILY_REJECTED
        _run(v, clock, 0.2)
        assert v.arm() == ACCEPTED and v.armed
    assert len({round(d, 3) for d in delays}) == len(delays)  # different at every boot
    v, clock, _ = _vehicle(ideal())
    assert not v.arming_blocked() and v.arm() == ACCEPTED  # at once


# -- 5. home altitude ----------------------------------------------------------------------------------------


def test_home_is_one_to_one_and_a_half_metres_above_the_origin_and_the_altitude_wanders():
    offsets = []
    for seed in range(1, 11):
        v, clock, _ = _vehicle(realistic(), seed)
        offset = v.frame.origin.alt_m - ORIGIN[2]  # the EKF origin (GPS_GLOBAL_ORIGIN)
        offsets.append(offset)
        assert 1.0 <= offset <= 1.6
        _run(v, clock, v.arming_ready_s + 0.1)
        assert v.arm() == ACCEPTED  # home from the estimate, at arming
        assert v.home == v.state()[0]
        assert v.home_amsl_m() - ORIGIN[2] == pytest.approx(offset, abs=0.45)
    assert len({round(o, 3) for o in offsets}) == len(offsets)
    # in flight the altitude AMSL the vehicle reports, less the true one, wanders about 0.7 m peak to peak
    spans = []
    for seed in (1, 2, 3):
        v, clock, _ = _airborne(realistic(), seed)
        error, k = [], [0]

        def each():  # what GLOBAL_POSITION_INT reports, at 5 Hz (a geodetic conversion each)
            k[0] += 1
            if k[0] % 10 == 0:
                error.append(v.snapshot().geodetic.alt_m - ORIGIN[2] - v.true_state()[0].z)
        _run(v, clock, 180.0, each=each)
        spans.append(max(error) - min(error))
    assert 0.45 <= sum(spans) / len(spans) <= 1.0, spans
    v, clock, _ = _vehicle(ideal())
    assert v.frame.origin.alt_m == ORIGIN[2]


# -- 6. offboard loss ------------------------------------------------------------------------------------------


def _lose_offboard(prof, **params):
    v, clock, texts = _airborne(prof, RTL_RETURN_ALT=5.0, **params)
    go = lambda: v.on_setpoint(Setpoint(clock(), FREE, (2.0, 0.0, 0.0), NAN))  # noqa: E731
    go()
    assert v.set_mode(Mode.OFFBOARD) == ACCEPTED
    _run(v, clock, 5.0, every=go)
    _run(v, clock, 1.2)  # COM_OF_LOSS_T is 1 s
    return v, clock, texts


def test_offboard_loss_without_rc_returns_then_lands():
    v, clock, texts = _lose_offboard(realistic())
    assert v.mode is Mode.AUTO_RTL and any("no offboard signal, switching to AUTO.RTL" in t for t in texts)
    _run(v, clock, 40.0)
    assert not v.in_air and not v.armed and "Landing detected" in texts
    assert v.true_state()[0].norm_xy() < 1.5  # back at home (as the estimate knows it)
    v, clock, texts = _lose_offboard(ideal())
    assert v.mode is Mode.AUTO_LOITER  # the ideal profile holds


@pytest.mark.parametrize("act, sticks, rc_mode, expected", [
    (0, False, 3, Mode.AUTO_RTL),  # Position needs manual control: Altitude, Stabilized neither: Return
    (0, True, 3, Mode.POSCTL),  # with manual control, Position
    (1, True, 3, Mode.ALTCTL),
    (0, True, 4, Mode.AUTO_RTL),  # stick input disabled: as without RC
    (3, False, 3, Mode.AUTO_RTL),
    (4, False, 3, Mode.AUTO_LAND),
    (5, False, 3, Mode.AUTO_LOITER),
])
def test_offboard_loss_follows_com_obl_rc_act_and_the_manual_control_fallbacks(act, sticks, rc_mode, expected):
    v, clock, texts = _airborne(realistic(), COM_OBL_RC_ACT=act, COM_RC_IN_MODE=rc_mode)
    go = lambda: v.on_setpoint(Setpoint(clock(), FREE, (0.0, 0.0, 0.0), NAN))  # noqa: E731
    sticks_on = lambda: v.on_manual_control(0.0, 0.0, 0.5, 0.0) if sticks else None  # noqa: E731
    go()
    assert v.set_mode(Mode.OFFBOARD) == ACCEPTED
    _run(v, clock, 2.0, every=lambda: (go(), sticks_on()))
    _run(v, clock, 1.2, every=sticks_on)
    assert v.mode is expected


def test_offboard_loss_disarm_action_disarms():
    v, clock, texts = _lose_offboard(realistic(), COM_OBL_RC_ACT=7)
    assert not v.armed and any("Disarmed by failsafe" in t for t in texts)


# -- gusts ------------------------------------------------------------------------------------------------------


def _gusted(prof, velocity=Vec3(3.0, 0.0, 0.0), at_s=30.0, duration_s=4.0):
    """East offsets of the truth (from where it held when the gust began) every second from the gust on."""
    v, clock, _ = _vehicle(prof, 3, gusts=[Gust(at_s, velocity, duration_s)])
    _run(v, clock, v.arming_ready_s + 0.1)
    assert v.arm() == ACCEPTED and v.takeoff() == ACCEPTED
    _run(v, clock, at_s - clock())
    x0, out = v.true_state()[0].x, []
    for _ in range(20):
        _run(v, clock, 1.0)
        out.append(v.true_state()[0].x - x0)
    return v, out


def test_a_gust_pushes_the_true_vehicle_and_the_controller_fights_back():
    v, east = _gusted(ideal())
    assert east[3] == pytest.approx(12.0, abs=0.3)  # 3 m/s for 4 s, whatever the plan
    assert abs(east[-1]) < 0.3 and v.mode is Mode.AUTO_LOITER  # then back to its hold point
    v, east = _gusted(realistic())
    assert max(east[:4]) > 1.0  # pushed, while the cascade fights it during the gust
    assert abs(east[-1]) < 0.8  # and back (as far as the wandering estimate lets it know)
    v, east = _gusted(realistic(), Vec3(8.0, 0.0, 0.0), duration_s=10.0)
    assert max(east) > 3.0  # stronger than the acceleration limit can hold: out it goes


# -- the command line ---------------------------------------------------------------------------------------


def _configs(*argv):
    return emu_cli.configs(emu_cli.build_parser().parse_args(list(argv)))


def test_profile_flag_sets_rates_and_the_default_is_ideal():
    (node,) = _configs()
    assert node.profile.name == "ideal" and node.position_hz == 20.0 and node.profile.control_hz == 20.0
    (node,) = _configs("--profile", "realistic")
    assert node.profile.name == "realistic" and node.position_hz == 50.0 and node.profile.control_hz == 50.0
    (node,) = _configs("--profile", "realistic", "--rate-hz", "10")
    assert node.position_hz == 10.0


def test_gust_flag_parses_and_refuses_bad_values():
    (node,) = _configs("--gust", "12:1.5,-2:3", "--gust", "20:0,0,-1:0.5")
    assert node.gusts == (Gust(12.0, Vec3(1.5, -2.0, 0.0), 3.0), Gust(20.0, Vec3(0.0, 0.0, -1.0), 0.5))
    for bad in ("12:1,2", "x:1,2:3", "1:1:3", "1:1,2,3,4:3", "-1:1,2:3", "1:1,2:0", "1:nan,2:3", "1:1,2:inf",
                "1:500,0:1"):
        with pytest.raises(emu_cli.UsageError):
            _configs(f"--gust={bad}")


def test_truth_log_flag_needs_a_writable_place():
    with tempfile.TemporaryDirectory() as d:
        _configs("--truth-log", os.path.join(d, "truth.csv"))
        for bad in (d, os.path.join(d, "no", "such.csv"), ""):
            with pytest.raises(emu_cli.UsageError):
                _configs("--truth-log", bad)


def test_truth_log_writes_the_header_and_flushes_every_second():
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "truth.csv")
        log = TruthLog(path)
        for k in range(60):
            log.write(k * 0.02, 1, Vec3(1.0, 2.0, 3.0), Vec3(0.5, 0.0, 0.0), Vec3(1.1, 2.0, 3.0), "OFFBOARD", True,
                      True, Vec3())
        with open(path) as f:
            rows = list(csv.DictReader(f))
        assert 50 <= len(rows) <= 60  # flushed once a second of emulator time has passed
        assert list(rows[0])[:8] == HEADER.split(",")[:8]
        assert float(rows[0]["y_m"]) == 2.0 and rows[0]["system_id"] == "1"
        log.close()
        with open(path) as f:
            assert len(list(csv.DictReader(f))) == 60


# -- through loopback: the process and the real MAVSDK ---------------------------------------------------------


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


@pytest.mark.slow
@pytest.mark.realtime
async def test_mavsdk_arms_after_the_refusal_takes_off_sees_50_hz_and_a_gust_in_the_truth_log():
    sdk_mod = pytest.importorskip("mavsdk.asyncio")
    from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    port = free_port()
    with tempfile.TemporaryDirectory() as d:
        truth_path = os.path.join(d, "truth.csv")
        emu = Emulator(["--base-port", str(port), "--fix-delay", "0.5", *profile("realistic"), "--seed", "4",
                        "--gust", "24:2,0:3", "--truth-log", truth_path, *FAST])
        sdk = None
        try:
            sdk = sdk_mod.Mavsdk(sdk_mod.Configuration.create_with_component_type(
                sdk_mod.ComponentType.GROUND_STATION))
            await asyncio.wait_for(sdk.add_any_connection(f"udpin://127.0.0.1:{port}"), 5)
            system = await asyncio.wait_for(sdk.first_autopilot(timeout_s=5.0), 8)
            assert system is not None
            telemetry, action = TelemetryAsync(system), ActionAsync(system)
            await _until(telemetry.subscribe_health, lambda h: h.is_global_position_ok, 5)
            # the refusal window: PX4's words and TEMPORARILY_REJECTED (MAVSDK: COMMAND_DENIED)
            with pytest.raises(ActionError) as refused:
                await asyncio.wait_for(action.arm(), 5)
            assert refused.value.result.name == "COMMAND_DENIED"
            armable = await _until(telemetry.subscribe_health, lambda h: h.is_armable, 15)
            assert armable.is_armable
            await asyncio.wait_for(action.arm(), 5)
            t_takeoff = time.monotonic()
            await asyncio.wait_for(action.takeoff(), 5)
            await _until(telemetry.subscribe_flight_mode, lambda m: m.name == "TAKEOFF", 3)
            await _until(telemetry.subscribe_flight_mode, lambda m: m.name == "HOLD", 10)
            took_s = time.monotonic() - t_takeoff
            assert 4.5 <= took_s <= 8.0, took_s  # 5 to 7 s, plus the link's latency each way
            # positions at 50 Hz
            n, t0 = 0, time.monotonic()
            agen = telemetry.subscribe_position_velocity_ned()
            try:
                async def count():
                    nonlocal n
                    async for _ in agen:
                        n += 1
                        if time.monotonic() - t0 > 2.0:
                            return
                await asyncio.wait_for(count(), 5)
            finally:
                await agen.aclose()
            assert 80 <= n / (time.monotonic() - t0) * 2.0 <= 120, n
            # the gust (24 s after start, 2 m/s east for 3 s) moves the vehicle: wait until it is over
            await asyncio.sleep(max(0.0, 29.5 - (time.monotonic() - emu.started_s)))
        finally:
            if sdk is not None:
                sdk.destroy()
            assert emu.stop() == 0, emu.stderr
        with open(truth_path) as f:
            rows = [r for r in csv.DictReader(f) if r["system_id"] == "1"]
        times = [float(r["time_s"]) for r in rows]
        assert max(times) >= 28.0 and len(rows) / max(times) > 40  # every control step, 50 Hz
        before = [float(r["x_m"]) for r in rows if 23.0 <= float(r["time_s"]) < 24.0]
        during = [float(r["x_m"]) for r in rows if 24.0 <= float(r["time_s"]) < 27.5]
        assert max(during) - sum(before) / len(before) > 0.5  # pushed east
        assert any(float(r["wind_e_m_s"]) == 2.0 for r in rows)
        assert max(float(r["z_m"]) for r in rows) > 2.0  # flew (true height, about --origin)


@pytest.mark.slow
def test_mavlink_shows_the_refusal_the_raised_origin_and_home_and_50_hz_positions():
    from pymavlink.dialects.v20 import common as mav
    from test_px4_emulator import command, connect, drain, emulator, recv, wait_fix  # its loopback helpers

    with emulator(*profile("realistic"), "--seed", "2", fix_delay=0.3) as (emu, (conn,)):
        connect(conn)
        wait_fix(conn)
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        got = drain(conn, 1.0, ["STATUSTEXT", "COMMAND_ACK"])
        assert [m.text for m in got if m.get_type() == "STATUSTEXT"] == [HEADING_NOT_STABLE]
        assert [m.result for m in got if m.get_type() == "COMMAND_ACK"] == [mav.MAV_RESULT_TEMPORARILY_REJECTED]
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
                                   0, 0, 0, 0, 0, 0)
        origin = recv(conn, "GPS_GLOBAL_ORIGIN", 2)
        offset_m = origin.altitude / 1000.0 - ORIGIN[2]
        assert 1.0 <= offset_m <= 1.6
        positions = drain(conn, 2.0, "LOCAL_POSITION_NED")
        rate_hz = (len(positions) - 1) / ((positions[-1].time_boot_ms - positions[0].time_boot_ms) / 1000.0)
        assert 45.0 <= rate_hz <= 55.0, rate_hz
        assert len({round(p.x, 4) for p in positions}) > 10  # the estimate moves, on the ground too
        deadline = time.monotonic() + 12.0
        result = None
        while result != mav.MAV_RESULT_ACCEPTED and time.monotonic() < deadline:
            time.sleep(0.5)
            result = command(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert result == mav.MAV_RESULT_ACCEPTED  # after the refusal window (5 to 10 s)
        home = recv(conn, "HOME_POSITION", 3)
        assert home.altitude / 1000.0 - ORIGIN[2] == pytest.approx(offset_m, abs=0.45)
