"""The MAVSDK driver: the real ``mavsdk`` 4.x library against ``hail emulate px4`` over loopback UDP.

Every end-to-end test starts the emulator as a process (stopped with a signal, it must exit 0),
lets MAVSDK listen with ``udpin://127.0.0.1:PORT`` as it would for PX4 SITL, and checks on
leaving that the port is free again (MAVSDK destroyed). Pure pieces (address checking, result
mapping, the local frame) are tested without a network.
"""

from __future__ import annotations

import asyncio
import subprocess
import sys
import textwrap
import time
from contextlib import asynccontextmanager
from pathlib import Path

import pytest
import yaml

pytest.importorskip("mavsdk")
pytest.importorskip("pymavlink")

pytestmark = pytest.mark.slow  # real MAVSDK against emulator processes, in real time

from mavsdk.plugins.action import ActionError, ActionResult  # noqa: E402
from mavsdk.plugins.offboard import OffboardError, OffboardResult  # noqa: E402

from hail_drivers.mavsdk import MavsdkDriver  # noqa: E402
from hail_drivers.mavsdk.connection import parse_url  # noqa: E402
from hail_drivers.mavsdk.local_frame import LocalFrame  # noqa: E402
from hail_drivers.mavsdk.results import translate  # noqa: E402
from hail import (CommandCancelled, CommandRejected, ConfigError, build_run, Frame, Geodetic, LinkError, Reason, RunContext, Vec3,  # noqa: E402
                  Vehicle, VehicleSpec, clock, parse_config, run_async)
from hail.errors import DriverError  # noqa: E402
from hail.testing import check_driver  # noqa: E402
from px4_harness import FAST, ORIGIN, Emulator, free_port_range, profile, udp_port_free  # noqa: E402

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@asynccontextmanager
async def px4(*args: str, count: int = 1, origin=ORIGIN, fix_delay_s: float = 0.2, shared_port: bool = False,
              profile_name: str = "ideal", **options):
    """``count`` emulated PX4s and, per vehicle, an unconnected MavsdkDriver on its port (or all on one)."""
    base = free_port_range(count)
    emu = Emulator(["--base-port", str(base), "--count", str(count), "--fix-delay", str(fix_delay_s),
                    "--origin=" + ",".join(map(str, origin)), *FAST, *profile(profile_name), *args,
                    *(["--shared-port"] * shared_port)], count)
    context = RunContext(frame=Frame(Geodetic(*origin)))
    ports = [base if shared_port else base + i for i in range(count)]
    drivers = [MavsdkDriver(VehicleSpec(f"px4-{i + 1}", "mavsdk", f"udpin://127.0.0.1:{port}",
                                        options={"system_id": i + 1, **options}), context)
               for i, port in enumerate(ports)]
    try:
        yield drivers, emu
    finally:
        for d in drivers:
            await d.close()
        await context.close_shared()
        code = emu.stop()
        assert code == 0, f"emulator exited {code}: {emu.stderr}"
        assert all(udp_port_free(base + i) for i in range(count)), "MAVSDK still holds its port"


# How closely each emulator profile's estimate shows the vehicle where it was sent: exactly, or within what
# a GPS estimate's jitter and the realistic profile's lag allow.
AT_M = {"ideal": 0.05, "realistic": 0.5}
PROFILES = ["ideal", "realistic"]


async def _arm(vehicle: Vehicle, within_s: float = 20.0) -> None:
    """Arm, retrying while PX4 refuses for its boot-time checks (the realistic profile, as real PX4 does)."""
    deadline_s = clock.now() + within_s
    while True:
        try:
            return await vehicle.arm()
        except CommandRejected as exc:
            if "Preflight Fail" not in exc.detail or clock.now() > deadline_s:
                raise
        await clock.sleep(0.5)


async def _airborne(driver, altitude_m: float = 2.0, profile_name: str = "ideal") -> Vehicle:
    records: list[dict] = []
    vehicle = Vehicle(driver, on_event=lambda kind, rec: records.append(rec) if kind == "command" else None)
    vehicle.command_records = records
    await vehicle.connect(10)
    await _arm(vehicle)
    await vehicle.takeoff(altitude_m)
    # takeoff is over when PX4 holds there
    at_m = AT_M[profile_name]
    await vehicle.wait_until(lambda s: s.mode == "HOLD" and abs(s.position.z - altitude_m) < at_m and s.ready, 20)
    return vehicle


def _commands(vehicle: Vehicle) -> list[dict]:
    """The command records the vehicle emitted (``_airborne`` collects them)."""
    return vehicle.command_records


# -- without a network -------------------------------------------------------------------------


@pytest.mark.parametrize("url", ["udpin://127.0.0.1:14540", "udpout://[::1]:14550", "tcpout://localhost:5760",
                                 "serial:///dev/ttyUSB0:57600", "serial:///dev/ttyACM0"])
def test_connection_urls_mavsdk_takes_are_accepted(url):
    assert parse_url(url) == url


@pytest.mark.parametrize("url", [None, "", "127.0.0.1:14540", "udp://:14540", "udpin://127.0.0.1", "udpin://:x",
                                 "udpin://127.0.0.1:70000", "serial://ttyUSB0", "http://127.0.0.1:80"])
def test_bad_connection_urls_are_refused_naming_the_forms(url):
    with pytest.raises(ConfigError) as err:
        parse_url(url)
    assert err.value.path == "address" and "udpin://HOST:PORT" in str(err.value)


def test_config_names_the_vehicle_whose_address_is_wrong():
    data = yaml.safe_load((EXAMPLES / "stigmergy_px4.yaml").read_text())
    data["vehicles"][1]["address"] = "udp:14541"
    with pytest.raises(ConfigError) as err:
        parse_config(data)
    assert err.value.path == "vehicles[1].address" and "udp:14541" in str(err.value)


def test_mavsdk_results_become_reasons_with_the_vehicles_words():
    denied = translate(ActionError(ActionResult.COMMAND_DENIED, "arm"), "arm", "Arming denied: no GPS")
    assert isinstance(denied, CommandRejected) and denied.reason is Reason.VEHICLE_REJECTED
    assert denied.detail == "command denied: Arming denied: no GPS" and denied.command == "arm"
    no_setpoint = translate(OffboardError(OffboardResult.NO_SETPOINT_SET, "start"), "goto")
    assert no_setpoint.reason is Reason.VEHICLE_REJECTED and "setpoint" in no_setpoint.detail
    assert translate(ActionError(ActionResult.UNSUPPORTED, "x"), "land").reason is Reason.UNSUPPORTED
    assert translate(ActionError(ActionResult.INVALID_ARGUMENT, "x"), "takeoff").reason is Reason.INVALID
    for result in (ActionResult.TIMEOUT, ActionResult.NO_SYSTEM, ActionResult.CONNECTION_ERROR):
        assert isinstance(translate(ActionError(result, "x"), "arm"), LinkError)
    other = translate(RuntimeError("boom"), "hold")
    assert isinstance(other, DriverError) and "boom" in str(other)


def test_an_unanswered_parameter_set_is_a_lost_link_not_an_invalid_argument():
    # set_takeoff_altitude answers PARAMETER_ERROR when the parameter exchange times out (50 % loss)
    error = translate(ActionError(ActionResult.PARAMETER_ERROR, "set_takeoff_altitude"), "takeoff", param_set=True)
    assert isinstance(error, LinkError) and "takeoff" in str(error)
    # a call that sets no parameter keeps MAVSDK's meaning
    assert translate(ActionError(ActionResult.PARAMETER_ERROR, "x"), "goto").reason is Reason.INVALID


def test_local_frame_maps_the_run_frame_to_the_vehicles_own_ned_and_back():
    run = Frame(Geodetic(*ORIGIN))
    boot = Vec3(40.0, -25.0, 3.0)  # the vehicle's EKF origin, in the run frame
    local = LocalFrame(run)
    here = Vec3(43.0, -21.0, 13.0)  # it is 3 m east, 4 m north and 10 m above its origin
    local.fix(run.to_geodetic(here), (4.0, 3.0, -10.0))
    assert local.to_ned(boot) == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)
    assert local.to_ned(Vec3(0.0, 0.0, 0.0)) == pytest.approx((25.0, -40.0, 3.0), abs=1e-3)
    back = local.from_ned((1.0, 2.0, -3.0))
    assert (back.x, back.y, back.z) == pytest.approx((42.0, -24.0, 6.0), abs=1e-3)


def test_without_the_mavsdk_package_the_driver_says_what_to_install(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "mavsdk" else real(name, *a))
    context = RunContext(frame=Frame(Geodetic(*ORIGIN)))
    with pytest.raises(DriverError, match=r"pip install 'hail-sdk\[px4\]'"):
        MavsdkDriver(VehicleSpec("px4-1", "mavsdk", "udpin://127.0.0.1:14540"), context)


# -- through the real MAVSDK --------------------------------------------------------------------


@pytest.mark.realtime
@pytest.mark.parametrize("profile_name", PROFILES)
async def test_check_driver_passes_against_the_emulator(profile_name):
    silent_port = free_port_range(1)  # nothing sends there: no autopilot ever answers

    def unresponsive() -> MavsdkDriver:
        return MavsdkDriver(VehicleSpec("silent", "mavsdk", f"udpin://127.0.0.1:{silent_port}"),
                            RunContext(frame=Frame(Geodetic(*ORIGIN))))

    async with px4(profile_name=profile_name) as ((driver,), _):
        report = await check_driver(driver, unresponsive=unresponsive, raise_on_failure=False, step_timeout_s=20)
    assert report.ok, report.failed
    assert report.not_applicable == []
    assert "goto honours the commanded speed" in report.passed
    assert udp_port_free(silent_port)


@pytest.mark.realtime
@pytest.mark.parametrize("profile_name", PROFILES)
async def test_goto_flies_offboard_at_the_commanded_speed_and_hold_exits_to_px4_hold(profile_name, tmp_path):
    truth = tmp_path / "truth.csv"
    async with px4("--param", "MPC_XY_CRUISE=5", "--param", "MPC_XY_VEL_MAX=12", "--truth-log", str(truth),
                   profile_name=profile_name) as ((driver,), _):
        vehicle = await _airborne(driver, 3.0, profile_name)
        start = vehicle.state.position
        target = Vec3(start.x + 12.0, start.y + 6.0, 3.0)
        t0 = clock.now()
        await vehicle.goto(target, 1.5)
        s = await vehicle.wait_until(lambda s: s.mode == "OFFBOARD", 3)
        assert s.target == target
        await vehicle.arrived(target, timeout_s=30, horizontal_m=0.3, vertical_m=AT_M[profile_name] + 0.1)
        took_s = clock.now() - t0
        # not PX4's 5 m/s cruise nor its 12 m/s limit: the commanded 1.5 m/s (plus the ramp and settling)
        assert start.dist(target) / 1.5 < took_s < start.dist(target) / 1.5 + 4.0
        await vehicle.hold()
        held = await vehicle.wait_until(lambda s: s.mode == "HOLD", 3)
        await clock.sleep(3.0)  # braking, and on real dynamics the drift back
        settled = vehicle.state.position
        assert settled.dist(held.position) < 5 * AT_M[profile_name] + 0.05
        await clock.sleep(1.0)
        assert vehicle.state.position.dist(settled) < 2 * AT_M[profile_name] and vehicle.state.mode == "HOLD"
    # The true speed (the emulator's truth log), while the goto flew: never much above the commanded 1.5 m/s.
    true_speeds = _true_speeds(truth, "OFFBOARD")
    assert len(true_speeds) > 100, "no truth log"
    assert max(true_speeds) < 1.5 * 1.1


def _true_speeds(path, mode: str) -> list[float]:
    """The true 3-D speeds the emulator's truth log records while the vehicle was in ``mode``."""
    import csv
    import math

    with open(path) as f:
        return [math.sqrt(float(r["vx_m_s"]) ** 2 + float(r["vy_m_s"]) ** 2 + float(r["vz_m_s"]) ** 2)
                for r in csv.DictReader(f) if r["mode"] == mode]


@pytest.mark.realtime
@pytest.mark.parametrize("shared_port", [False, True], ids=["own-ports", "one-port"])
async def test_two_vehicles_keep_their_own_system_ids_and_positions(shared_port):
    async with px4("--start", "0,0", "--start", "30,-10", count=2, shared_port=shared_port) as (drivers, _):
        vehicles = [Vehicle(d) for d in drivers]
        await asyncio.gather(*(v.connect(10) for v in vehicles))
        assert [d.system_id for d in drivers] == [1, 2]
        a, b = (v.state.position for v in vehicles)
        assert a.dist(Vec3(0, 0, 0)) < 0.05 and b.dist(Vec3(30, -10, 0)) < 0.05
        # only vehicle 2 flies: vehicle 1's telemetry must not move
        await vehicles[1].arm()
        await vehicles[1].takeoff(4.0)
        await vehicles[1].wait_until(lambda s: s.position.z > 3.8, 15)
        assert vehicles[0].state.position.z < 0.05 and not vehicles[0].state.armed
        await vehicles[1].land()


@pytest.mark.realtime
async def test_a_system_id_not_on_the_port_is_refused_naming_what_was_heard():
    async with px4(count=1) as ((driver,), _):
        wrong = MavsdkDriver(VehicleSpec("px4-x", "mavsdk", driver.url, options={"system_id": 7}), driver.context)
        with pytest.raises(LinkError) as err:
            await wrong.connect(2.0)
        await wrong.close()
    assert "system id 7" in str(err.value) and "heard system ids: 1" in str(err.value)


@pytest.mark.realtime
async def test_no_vehicle_on_the_port_is_a_clear_link_error():
    base = free_port_range(1)
    context = RunContext(frame=Frame(Geodetic(*ORIGIN)))
    driver = MavsdkDriver(VehicleSpec("px4-1", "mavsdk", f"udpin://127.0.0.1:{base}"), context)
    try:
        with pytest.raises(LinkError) as err:
            await driver.connect(1.0)
    finally:
        await driver.close()
        await context.close_shared()
    assert "no autopilot heartbeat" in str(err.value) and str(base) in str(err.value)
    assert udp_port_free(base)


@pytest.mark.realtime
async def test_denied_commands_arrive_as_vehicle_rejected_with_the_vehicles_words():
    async with px4("--deny", "NAV_TAKEOFF") as ((driver,), _):
        vehicle = Vehicle(driver)
        await vehicle.connect(10)
        await vehicle.arm()
        with pytest.raises(CommandRejected) as err:
            await vehicle.takeoff(2.0)
    assert err.value.reason is Reason.VEHICLE_REJECTED
    assert err.value.detail == "command denied: NAV_TAKEOFF denied"


@pytest.mark.realtime
async def test_a_command_whose_acknowledgement_is_lost_counts_when_the_vehicle_carries_it_out():
    async with px4("--no-ack", "COMPONENT_ARM_DISARM", "--no-ack", "NAV_TAKEOFF", command_timeout_s=3.0) \
            as ((driver,), _):
        vehicle = Vehicle(driver)
        await vehicle.connect(10)
        await vehicle.arm()  # MAVSDK times out waiting for the ack; the heartbeat says armed
        assert vehicle.state.armed or (await vehicle.wait_until(lambda s: s.armed, 1)).armed
        await vehicle.takeoff(2.0)
        await vehicle.wait_until(lambda s: s.in_air and abs(s.position.z - 2.0) < 0.05, 15)
        assert vehicle.counts == {"accepted": 2, "rejected": 0, "cancelled": 0}


@pytest.mark.realtime
@pytest.mark.parametrize("profile_name", PROFILES)
async def test_a_dropped_link_is_link_lost_and_the_agent_refuses_algorithm_commands(profile_name):
    drop_after_s = {"ideal": 6, "realistic": 22}[profile_name]  # the realistic vehicle arms 5-10 s after boot
    async with px4("--drop-link-after", str(drop_after_s), profile_name=profile_name) as ((driver,), _):
        vehicle = await _airborne(driver, 3.0, profile_name)
        vehicle.set_autonomy(True)
        here = vehicle.state.position
        await vehicle.agent.goto(Vec3(here.x + 0.5, here.y, here.z), 0.5)
        lost = await vehicle.wait_until(lambda s: not s.link_ok, 25)
        assert not lost.connected and not vehicle.autonomy
        with pytest.raises(CommandRejected) as err:
            await vehicle.agent.goto(Vec3(here.x + 1, here.y, here.z), 0.5)
        # the gate closed when the link went: the refusal says so
        assert err.value.reason is Reason.NOT_AUTONOMOUS and "LINK_LOST" in err.value.detail
        assert vehicle.readiness()[0] is Reason.LINK_LOST
        with pytest.raises(CommandRejected) as err:
            await vehicle.goto(Vec3(here.x + 1, here.y, here.z), 0.5)  # the operator path too
        assert err.value.reason is Reason.LINK_LOST


@pytest.mark.realtime
async def test_closing_the_gate_while_offboard_start_is_in_flight_leaves_the_vehicle_holding():
    """150 ms each way: the gate closes while MAVSDK waits for the offboard start's answer. The start
    takes effect on the vehicle; the driver waits for its answer before unwinding, so the gate's hold
    is the last command, the vehicle never flies the goto and is never left in offboard without
    setpoints (no offboard-loss failsafe)."""
    async with px4("--latency-ms", "150") as ((driver,), _):
        vehicle = await _airborne(driver)
        vehicle.set_autonomy(True)
        here = vehicle.state.position
        t0_s = clock.now()
        goto = asyncio.ensure_future(vehicle.agent.goto(Vec3(here.x + 20, here.y, here.z), 1.0))
        while not (driver._inflight and clock.now() - t0_s > driver.opts.offboard_lead_s):
            await clock.sleep(0.005)  # the setpoint lead is over: offboard.start is on its way
        vehicle.set_autonomy(False)
        with pytest.raises(CommandCancelled) as err:
            await goto
        assert err.value.cause is Reason.NOT_AUTONOMOUS
        await clock.sleep(4.0)  # longer than PX4's offboard-loss timeout (COM_OF_LOSS_T)
        s = vehicle.state
        assert s.mode == "HOLD", s.mode
        assert s.position.dist(here) < 0.5  # it never flew the cancelled goto
        words = driver._feed.words_since(t0_s)
        assert "Failsafe" not in words, words  # it was never left in offboard without setpoints
        commands = [c for c in _commands(vehicle) if c["accepted"]]
        assert commands[-1]["command"] == "hold"


def _stigmergy_on_px4(base_port: int, duration_s: float) -> dict:
    """examples/stigmergy.yaml with nothing changed but the driver, the addresses and the run length,
    and the driver's minimum layer height lowered: the ideal emulator's positions are exact, so the
    flights' 1 m layers are safe on it (on GPS they are not: examples/stigmergy_px4.yaml)."""
    data = yaml.safe_load((EXAMPLES / "stigmergy.yaml").read_text())
    data["defaults"]["driver"] = "mavsdk"
    data["defaults"]["options"] = {"min_height_m": 0.0}
    for i, v in enumerate(data["vehicles"]):
        v["address"] = f"udpin://127.0.0.1:{base_port + i}"
        v["options"] = {"system_id": i + 1}
        v.pop("start")  # the emulator boots each vehicle there instead
    data["run"]["duration_s"] = duration_s
    data["run"]["progress"] = False
    return data


@pytest.mark.realtime
@pytest.mark.parametrize("loss", [0.0, 0.2])
async def test_the_stigmergy_example_runs_unchanged_on_two_emulated_px4s(loss):
    data = yaml.safe_load((EXAMPLES / "stigmergy.yaml").read_text())
    o = data["world"]["origin"]
    starts = [f"{v['start'][0]},{v['start'][1]}" for v in data["vehicles"]]
    base = free_port_range(2)
    emu = Emulator(["--base-port", str(base), "--count", "2", "--fix-delay", "0.2", *FAST, "--loss", str(loss),
                    f"--origin={o['lat_deg']},{o['lon_deg']},{o['alt_m']}",  # '=': a latitude may start with '-'
                    "--start", starts[0], "--start", starts[1]], 2)
    try:
        cfg = parse_config(_stigmergy_on_px4(base, 24.0))
        result = await run_async(cfg, stop_on_signals=False)
    finally:
        assert emu.stop() == 0, emu.stderr
    assert result.stopped_by == "duration" and result.clock == "real", result.error
    assert all(udp_port_free(base + i) for i in range(2))
    _assert_the_speed_rule_was_flown(result, ("ferry1", "ferry2"))
    for ferry in ("ferry1", "ferry2"):  # both flew legs the algorithm commanded
        assert result.vehicles[ferry]["accepted"] >= 2 and result.vehicles[ferry]["rejected"] == 0


def _assert_the_speed_rule_was_flown(result, ferries) -> None:
    """Every contact read a pheromone level and set the next leg's speed by eq. (1); the summary's
    contacts and final speeds are those readings' count and the last speeds set."""
    from hail_algorithms.stigmergy.rules import speed_for

    p = result.algorithm
    total = 0
    for ferry in ferries:
        readings = result.recorder.series("pheromone", ferry)
        speeds = result.recorder.series("requested_speed_m_s", ferry)
        assert len(speeds) == len(readings) + 1  # the first leg's speed, then one per contact
        for (t_read, level), (t_set, speed) in zip(readings, speeds[1:]):
            assert t_set == pytest.approx(t_read, abs=1e-3) and speed == pytest.approx(speed_for(level, 0.1, 0.5))
        total += len(readings)
    assert p["contacts"] == total >= 2
    assert p["final_speeds"] == [result.recorder.series("requested_speed_m_s", f)[-1][1] for f in ferries]


@pytest.mark.realtime
async def test_one_ferry_losing_its_link_pauses_it_and_the_other_carries_on():
    """Two emulator processes, one vehicle each; the second goes silent 10 s in. Its ferry waits for
    Autonomy Mode, the other keeps visiting users, and the run ends at its duration without an error."""
    data = yaml.safe_load((EXAMPLES / "stigmergy.yaml").read_text())
    o = data["world"]["origin"]
    starts = [f"{v['start'][0]},{v['start'][1]}" for v in data["vehicles"]]
    base = free_port_range(2)
    common = ["--count", "1", "--fix-delay", "0.2", *FAST, f"--origin={o['lat_deg']},{o['lon_deg']},{o['alt_m']}"]
    healthy = Emulator(["--base-port", str(base), *common, "--start", starts[0]], 1)
    failing = Emulator(["--base-port", str(base + 1), *common, "--start", starts[1], "--drop-link-after", "10"], 1)
    try:
        cfg = _stigmergy_on_px4(base, 30.0)
        for v in cfg["vehicles"]:
            v["options"] = {"system_id": 1}  # one vehicle per emulator process: each is system 1
        run = build_run(parse_config(cfg))
        contacts: list[dict] = []
        gate_off: list[tuple[float, str]] = []
        run.events.listen(lambda kind, rec: contacts.append(rec) if kind == "contact" else
                          gate_off.append((clock.now(), rec["vehicle"])) if kind == "event" and
                          rec["event"] == "autonomy_off" else None)
        result = await run_async(run, stop_on_signals=False)
    finally:
        assert healthy.stop() == 0, healthy.stderr
        assert failing.stop() == 0, failing.stderr
    assert result.stopped_by == "duration" and result.error is None, result.error
    assert result.algorithm.get("stopped") is None  # no ferry's program ended
    assert result.algorithm["pauses"] == {"ferry2": 1}  # it waited for Autonomy Mode, once
    paused_at_s, who = gate_off[0]  # the first closing: ferry2's link, before the run's end closes all
    assert who == "ferry2" and 10.0 < paused_at_s < 15.0
    late = [c for c in contacts if c["t"] > paused_at_s and "ferry1" in (c["sender"], c["receiver"])]
    assert late, "the healthy ferry stopped visiting users when the other lost its link"
    assert not [c for c in contacts if c["t"] > paused_at_s + 1.0 and "ferry2" in (c["sender"], c["receiver"])]
    assert result.vehicles["ferry1"]["rejected"] == 0


@pytest.mark.realtime
async def test_forward_relays_the_vehicle_to_a_ground_station_and_its_requests_back():
    import os

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as mav

    gcs_port = free_port_range(1)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", dialect="common", source_system=255,
                                     source_component=190)
    try:
        async with px4(forward=f"udpout://127.0.0.1:{gcs_port}") as ((driver,), _):
            await Vehicle(driver).connect(10)

            def receive(kind: str, timeout_s: float = 3.0, **fields):
                deadline_s = time.monotonic() + timeout_s  # runs in a thread: pymavlink blocks
                while time.monotonic() < deadline_s:
                    m = gcs.recv_match(type=kind, blocking=True, timeout=0.1)
                    if m is not None and m.get_srcSystem() == 1 and all(getattr(m, k) == v for k, v in fields.items()):
                        return m
                return None

            loop = asyncio.get_running_loop()
            assert await loop.run_in_executor(None, receive, "HEARTBEAT") is not None
            assert await loop.run_in_executor(None, receive, "GLOBAL_POSITION_INT") is not None
            # the ground station's own request reaches the vehicle through HAIL's MAVSDK, and the answer comes back
            gcs.mav.param_request_read_send(1, 1, b"MPC_XY_VEL_MAX", -1)
            value = await loop.run_in_executor(None, lambda: receive("PARAM_VALUE", param_id="MPC_XY_VEL_MAX"))
            assert value is not None and value.param_type == mav.MAV_PARAM_TYPE_REAL32
    finally:
        gcs.close()


def test_a_udpin_port_another_process_holds_is_refused_naming_the_port():
    import subprocess
    import sys

    from hail_drivers.mavsdk.connection import Connection

    port = free_port_range(1)
    # another process holding the port the way MAVSDK does (with address reuse)
    holder = subprocess.Popen([sys.executable, "-c", (
        "import socket, sys; s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); "
        "s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1); "
        f"s.bind(('127.0.0.1', {port})); print('bound', flush=True); sys.stdin.read()")],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "bound"
        conn = Connection(f"udpin://127.0.0.1:{port}")

        async def open_it():
            try:
                await conn.open(20.0)
            finally:
                await conn.aclose()

        with pytest.raises(LinkError, match=f"port {port} is already in use"):
            asyncio.run(open_it())
    finally:
        holder.stdin.close()
        holder.wait(10)


def test_mavsdk_log_lines_reach_python_logging_and_never_stderr():
    code = textwrap.dedent("""
        import logging
        from hail_drivers.mavsdk.connection import route_mavsdk_log
        route_mavsdk_log()
        logging.getLogger("mavsdk").warning("Timeout for not-existing command: 176! Ignoring...")
        seen = []
        class Keep(logging.Handler):
            def emit(self, record):
                seen.append(record.getMessage())
        logging.getLogger().addHandler(Keep())  # an application that configures logging sees them
        logging.getLogger("mavsdk").warning("Received ack for not-existing command")
        print(seen)
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert proc.stdout.strip() == "['Received ack for not-existing command']"


@pytest.mark.realtime
async def test_two_autopilots_on_one_port_as_one_system_are_told_not_merged():
    """Two emulators sending to one port, both system 1, 50 m apart: MAVSDK merges them; the
    driver sees the position jump back and forth and refuses to command either."""
    base = free_port_range(1)
    common = ["--base-port", str(base), "--count", "1", "--fix-delay", "0.2", *FAST,
              "--origin=" + ",".join(map(str, ORIGIN))]
    first = Emulator([*common, "--start", "0,0"], 1)
    second = Emulator([*common, "--start", "50,0"], 1)
    context = RunContext(frame=Frame(Geodetic(*ORIGIN)))
    driver = MavsdkDriver(VehicleSpec("px4-1", "mavsdk", f"udpin://127.0.0.1:{base}", options={"system_id": 1}),
                          context)
    try:
        vehicle = Vehicle(driver)
        await vehicle.connect(10)
        s = await vehicle.wait_until(lambda s: driver._feed.duplicate is not None and not s.position_known, 10)
        assert s.not_ready_reason == "position unknown" and not vehicle.ready
        with pytest.raises(CommandRejected) as err:
            await vehicle.arm()
        assert err.value.reason is Reason.LINK_LOST and "two vehicles answer as one system" in err.value.detail
        await vehicle.close()
    finally:
        await driver.close()
        await context.close_shared()
        assert first.stop() == 0 and second.stop() == 0


@pytest.mark.realtime
async def test_on_stop_land_lands_both_emulated_px4s():
    """The gate's closing hold must not override the land that follows it (PX4 answers in ~0.1 s)."""
    data = yaml.safe_load((EXAMPLES / "stigmergy.yaml").read_text())
    o = data["world"]["origin"]
    starts = [f"{v['start'][0]},{v['start'][1]}" for v in data["vehicles"]]
    base = free_port_range(2)
    emu = Emulator(["--base-port", str(base), "--count", "2", "--fix-delay", "0.2", *FAST,
                    f"--origin={o['lat_deg']},{o['lon_deg']},{o['alt_m']}", "--latency-ms", "50",
                    "--start", starts[0], "--start", starts[1]], 2)
    try:
        cfg = _stigmergy_on_px4(base, 8.0)
        cfg["run"]["on_stop"] = "land"
        records: list[dict] = []
        run = build_run(parse_config(cfg))
        run.events.listen(lambda kind, rec: records.append(rec) if kind == "command" else None)
        result = await run_async(run, stop_on_signals=False)
    finally:
        assert emu.stop() == 0, emu.stderr
    assert result.stopped_by == "duration", result.error
    assert all(v["in_air"] is False for v in result.vehicles.values()), result.vehicles
    for ferry in ("ferry1", "ferry2"):
        last = [r for r in records if r["vehicle"] == ferry and r["accepted"]][-1]
        assert last["command"] == "land"


async def test_a_refusals_words_are_the_vehicles_warnings_not_its_chatter():
    from types import SimpleNamespace

    from hail_drivers.mavsdk.feed import Feed
    from mavsdk.asyncio.plugins.telemetry import StatusTextType

    feed = Feed(None, LocalFrame(Frame(Geodetic(*ORIGIN))), 1.0, lambda tel: None, lambda up, why: None,
                lambda mode: None)
    for severity, text in [(StatusTextType.INFO, "[logger] file: /fs/microsd/log/sess001/log001.ulg"),
                           (StatusTextType.CRITICAL, "Preflight Fail: heading estimate not stable"),
                           (StatusTextType.NOTICE, "Mission manager: nothing to do"),
                           (StatusTextType.WARNING, "Arming denied: resolve system health failures first")]:
        feed._status_text(SimpleNamespace(type=severity, text=text))
    assert feed.words_since(float("-inf")) == ("Preflight Fail: heading estimate not stable; "
                                           "Arming denied: resolve system health failures first")


@pytest.mark.realtime
async def test_a_hold_sent_as_the_link_drops_fails_as_link_lost_without_waiting_out_its_timeout():
    """The hold goes out after the vehicle fell silent but before the link counts as lost: the wait for its
    answer ends when the link is declared lost, not when the 20 s command timeout runs out."""
    async with px4("--drop-link-after", "8", command_timeout_s=20.0) as ((driver,), _):
        vehicle = await _airborne(driver, 3.0)
        while clock.now() - driver._feed.heard_s < 0.2:  # silent, but not yet for link_timeout_s (1 s)
            await clock.sleep(0.02)
        assert driver._feed.connected
        t0_s = clock.now()
        with pytest.raises(LinkError) as err:
            await driver.hold()
        waited_s = clock.now() - t0_s
        assert not driver._feed.connected
    assert "link lost" in str(err.value) or "no answer" in str(err.value)
    assert waited_s < driver.opts.link_timeout_s + 1.0  # MAVSDK's own retries, or the link declared lost
