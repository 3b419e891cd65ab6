"""The Crazyflie driver: pure pieces without a network (URIs, results, the mocap transform, the feed),
the resending link against a UDP peer on 127.0.0.1 that drops replies, and (slow) the real cflib
against ``hail emulate crazyflie`` processes over loopback.

Every cflib connection points its TOC cache at the test's tmp_path.
"""

from __future__ import annotations

import asyncio
import json
import math
import socket
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("cflib")

from cflib.crtp.crtpstack import CRTPPacket  # noqa: E402

from hail import ConfigError, Frame, Geodetic, LinkError, Reason, RunContext, Vec3, VehicleSpec, clock  # noqa: E402
from hail.errors import CommandRejected  # noqa: E402
from hail_drivers.crazyflie import CrazyflieDriver  # noqa: E402
from hail_drivers.crazyflie import link as cflink  # noqa: E402
from hail_drivers.crazyflie.feed import POSE_BLOCK, STATUS_BLOCK, Feed, battery_fraction, period_ms  # noqa: E402
from hail_drivers.crazyflie.mocap import EmulatedMocap, ExtposSender, MocapOptions, Transform  # noqa: E402
from hail_drivers.crazyflie.results import (IS_ARMED, IS_FLYING, IS_LOCKED, IS_TUMBLED, CAN_BE_ARMED,  # noqa: E402
                                            Supervisor, connect_failure, translate, wrong_protocol)
from hail_drivers.crazyflie.uri import parse_address  # noqa: E402
from crazyflie_harness import free_port_range, udp_port_free  # noqa: E402

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
ORIGIN = Geodetic(47.397742, 8.545594, 488.0)


def bits(*ns: int) -> int:
    return sum(1 << n for n in ns)


# -- URIs ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("address, uri", [
    ("radio://0/80/2M/E7E7E7E701", "radio://0/80/2M/E7E7E7E701"),
    ("radio://1/125/250K/e7e7e7e702", "radio://1/125/250K/E7E7E7E702"),
    ("radio://0/80", "radio://0/80/2M/E7E7E7E7E7"),
    ("radio://0/80/1M", "radio://0/80/1M/E7E7E7E7E7"),
    ("udp://127.0.0.1:19850", "udp://127.0.0.1:19850"),
    ("udp://localhost:1", "udp://localhost:1"),
])
def test_good_uris_parse(address, uri):
    parsed = parse_address(address)
    assert parsed.uri == uri
    if parsed.is_udp:
        assert (parsed.host, parsed.port) == tuple(address[6:].rsplit(":", 1)[:1]) + (int(address.rsplit(":", 1)[1]),)
    else:
        assert parsed.channel == int(address.split("/")[3])


@pytest.mark.parametrize("address, words", [
    (None, "needs an address"), ("", "needs an address"),
    ("radio://0/126/2M/E7E7E7E701", "channel 126 out of range"),
    ("radio://0/80/3M/E7E7E7E701", "malformed"),
    ("radio://0/80/2M/E7E7E7", "malformed"),
    ("udp://127.0.0.1", "malformed"), ("udp://127.0.0.1:0", "out of range"),
    ("udp://127.0.0.1:70000", "out of range"),
    ("usb://0", "not supported"), ("udpin://127.0.0.1:14540", "malformed"),
])
def test_bad_uris_name_the_address_and_the_forms(address, words):
    with pytest.raises(ConfigError) as err:
        CrazyflieDriver.parse_address(address)
    assert err.value.path == "address"
    assert words in str(err.value) and "radio://" in str(err.value) and "udp://" in str(err.value)


def test_a_bad_uri_fails_at_config_time():
    import yaml
    from hail import parse_config
    cfg = yaml.safe_load((EXAMPLES / "stigmergy.yaml").read_text())
    cfg["defaults"] = {"driver": "crazyflie"}
    cfg["vehicles"] = [{"id": "ferry1", "address": "udp://127.0.0.1:19850"},
                       {"id": "ferry2", "address": "radio://0/200/2M"}]
    with pytest.raises(ConfigError) as err:
        parse_config(cfg)
    assert "vehicles[1].address" in str(err.value) and "channel 200" in str(err.value)


def test_options_are_checked_and_named():
    with pytest.raises(ConfigError, match="options.telemetry_rate_hz"):
        CrazyflieDriver.parse_options({"telemetry_rate_hz": 500})
    with pytest.raises(ConfigError, match="options.mocap.system"):
        CrazyflieDriver.parse_options({"mocap": {"system": "nosuch"}})
    with pytest.raises(ConfigError, match="options.bogus"):
        CrazyflieDriver.parse_options({"bogus": 1})
    opts = CrazyflieDriver.parse_options({"mocap": {"system": "emulated", "port": 20000,
                                                    "transform": {"yaw_deg": 90, "offset_m": [1, 2, 0]}}})
    assert opts.telemetry_rate_hz == 20.0 and opts.mocap.transform.yaw_deg == 90


# -- results ---------------------------------------------------------------------------------------------
def test_supervisor_refusals_in_the_firmwares_words():
    ready = Supervisor(bits(CAN_BE_ARMED))
    assert ready.refusal("arm") is None
    assert "not armed" in ready.refusal("takeoff") and "Can be armed" in ready.refusal("takeoff")
    armed = Supervisor(bits(CAN_BE_ARMED, IS_ARMED))
    assert armed.refusal("takeoff") is None and armed.mode() == "ARMED"
    assert Supervisor(bits(IS_ARMED, IS_FLYING)).mode() == "FLYING"
    assert "Is locked" in Supervisor(bits(IS_LOCKED)).refusal("arm")
    assert "Is tumbled" in Supervisor(bits(IS_ARMED, IS_TUMBLED)).refusal("goto")
    assert "cannot arm" in Supervisor(0).refusal("arm")
    assert Supervisor(bits(CAN_BE_ARMED, IS_ARMED)).words() == "Can be armed, Is armed"


def test_connect_failures_say_which_uri_and_what_was_missing():
    e = connect_failure("udp://127.0.0.1:1", 2.0, "requested")
    assert isinstance(e, LinkError) and "udp://127.0.0.1:1" in str(e) and "no answer" in str(e) and "2 s" in str(e)
    assert "no log TOC" in str(connect_failure("u", 1, "version", 12))
    assert "no parameter TOC" in str(connect_failure("u", 1, "memories", 12))
    assert "wrong protocol version" in str(wrong_protocol("u", 3)) and "3" in str(wrong_protocol("u", 3))
    assert "not as a Crazyflie" in str(wrong_protocol("u", -1))


def test_high_level_answers_become_refusals_in_the_firmwares_words():
    import errno
    from hail_drivers.crazyflie.results import HL_GO_TO_2, HL_LAND_2, HL_TAKEOFF_2, hl_refusal
    e = hl_refusal("takeoff", HL_TAKEOFF_2, 1)
    assert e.reason is Reason.VEHICLE_REJECTED and "unless it is stopped" in str(e)
    assert "landing already" in str(hl_refusal("land", HL_LAND_2, 1))
    assert "EBUSY" in str(hl_refusal("goto", HL_GO_TO_2, errno.EBUSY))
    assert hl_refusal("goto", HL_GO_TO_2, errno.ENOEXEC).reason is Reason.UNSUPPORTED
    assert hl_refusal("goto", HL_GO_TO_2, errno.EINVAL).reason is Reason.INVALID
    odd = hl_refusal("goto", HL_GO_TO_2, errno.ENOMEM)
    assert odd.reason is Reason.VEHICLE_REJECTED and "ENOMEM" in str(odd) and str(errno.ENOMEM) in str(odd)


def test_cflib_exceptions_become_hail_errors():
    assert isinstance(translate(OSError("boom"), "goto"), LinkError)
    rejected = translate(KeyError("pm.vbat"), "log")
    assert isinstance(rejected, CommandRejected) and rejected.reason is Reason.UNSUPPORTED


# -- feed ------------------------------------------------------------------------------------------------
def test_battery_and_log_periods():
    assert battery_fraction(4.2) == 1.0 and battery_fraction(3.0) == 0.0
    assert battery_fraction(3.6) == pytest.approx(0.5)
    assert battery_fraction(5.0) == 1.0 and battery_fraction(float("nan")) is None
    assert period_ms(20) == 50 and period_ms(100) == 10 and period_ms(1) == 250


async def test_feed_makes_samples_and_reports_silence_as_link_lost():
    samples, links = [], []
    feed = Feed(1.0, samples.append, lambda up, why: links.append((up, why)))
    feed.start()
    pose = {"stateEstimate.x": 1.0, "stateEstimate.y": 2.0, "stateEstimate.z": 0.5,
            "stateEstimate.vx": 0.1, "stateEstimate.vy": 0.0, "stateEstimate.vz": 0.0}
    feed.on_block(POSE_BLOCK, 10, pose)
    assert samples == []  # no supervisor state yet: no whole sample
    feed.on_block(STATUS_BLOCK, 10, {"stateEstimate.yaw": 90.0, "pm.vbat": 3.9,
                                     "supervisor.info": bits(CAN_BE_ARMED, IS_ARMED, IS_FLYING)})
    s = samples[-1]
    assert s.position == Vec3(1.0, 2.0, 0.5) and s.armed and s.in_air and s.connected and s.yaw_deg == 90.0
    assert s.battery_fraction == pytest.approx(0.75) and s.mode == "FLYING"
    for _ in range(10):
        await clock.sleep(0.05)
        feed.on_block(POSE_BLOCK, 10, pose)
    assert samples[-1].connected and links == []
    await clock.sleep(1.5)
    feed.stop()
    assert not samples[-1].connected
    assert links and links[-1][0] is False and "no telemetry" in links[-1][1]


# -- motion capture ----------------------------------------------------------------------------------------
def test_transform_rotates_then_offsets():
    t = Transform(yaw_deg=90, offset_m=(1.0, 2.0, 0.5))
    p = t.position((1.0, 0.0, 1.0))
    assert p.x == pytest.approx(1.0) and p.y == pytest.approx(3.0) and p.z == pytest.approx(1.5)
    q = t.orientation((0.0, 0.0, 0.0, 1.0))  # identity -> a quarter turn about z
    assert q == pytest.approx((0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)))
    q2 = t.orientation(q)  # two quarter turns: a half turn
    assert q2 == pytest.approx((0.0, 0.0, 1.0, 0.0), abs=1e-9)
    assert Transform().position((3, 4, 5)) == Vec3(3, 4, 5)


@pytest.mark.realtime
async def test_emulated_mocap_feeds_each_vehicle_its_body_in_the_run_frame():
    port = free_port_range(1)
    options = MocapOptions(system="emulated", port=port, transform={"yaw_deg": 0, "offset_m": [0, 0, 1]})
    source = EmulatedMocap(options)
    await source.start()
    sent = {"cf1": [], "cf2": []}
    senders = [ExtposSender(source, options, body, lambda p, q, b=body: sent[b].append((p, q))) for body in sent]
    for s in senders:
        s.start()
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
            frame = {"t": 1.0, "bodies": {"cf1": [1, 2, 3, 0, 0, 0, 1], "cf2": [4, 5, 6, 0, 0, 0, 1],
                                          "other": [0, 0, 0, 0, 0, 0, 1]}}
            out.sendto(json.dumps(frame).encode(), ("127.0.0.1", port))
            out.sendto(b"not json", ("127.0.0.1", port))
            for _ in range(100):
                if sent["cf1"] and sent["cf2"] and source.bad:
                    break
                await asyncio.sleep(0.01)
        assert sent["cf1"][0][0] == Vec3(1, 2, 4) and sent["cf2"][0][0] == Vec3(4, 5, 7)
        assert sent["cf1"][0][1] == (0, 0, 0, 1) and source.bad == 1
        assert senders[0].fresh()
    finally:
        for s in senders:
            s.stop()
        await source.aclose()
    assert udp_port_free(port)


@pytest.mark.realtime
async def test_a_real_mocap_system_is_read_through_the_motioncapture_package(monkeypatch):
    """The package's interface (connect, waitForNextFrame, rigidBodies with position and rotation) stood
    in for by a module of our own: frames on the package's thread reach the vehicle on the loop."""
    import sys
    import types
    from hail_drivers.crazyflie.mocap import MotionCaptureSource

    class Body:
        def __init__(self, x):
            self.position = (x, 0.0, 1.0)
            self.rotation = types.SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.0)

    class System:
        def __init__(self):
            self.rigidBodies = {"cf1": Body(1.0), "cf2": Body(2.0)}

        def waitForNextFrame(self):
            time.sleep(0.01)

    opened = []
    fake = types.ModuleType("motioncapture")
    fake.connect = lambda system, options: opened.append((system, options)) or System()
    monkeypatch.setitem(sys.modules, "motioncapture", fake)
    options = MocapOptions(system="vicon", host="10.0.0.5", transform={"yaw_deg": 90})
    source = MotionCaptureSource(options)
    got = []
    sender = ExtposSender(source, options, "cf2", lambda p, q: got.append((threading.current_thread(), p, q)))
    sender.start()
    await source.start()
    try:
        for _ in range(200):
            if len(got) >= 3:
                break
            await asyncio.sleep(0.01)
    finally:
        sender.stop()
        await source.aclose()
    assert opened == [("vicon", {"hostname": "10.0.0.5"})]
    thread, p, q = got[0]
    assert thread is threading.main_thread()  # delivered on the loop's thread
    assert p.x == pytest.approx(0.0, abs=1e-9) and p.y == pytest.approx(2.0) and p.z == 1.0  # rotated 90 degrees
    assert q == pytest.approx((0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)))


def test_a_real_mocap_system_without_the_package_says_what_to_install():
    from hail.errors import DriverError
    from hail_drivers.crazyflie.mocap import make_source
    try:
        import motioncapture  # noqa: F401
        pytest.skip("motioncapture is installed here")
    except ImportError:
        pass
    with pytest.raises(DriverError, match=r"pip install 'hail-sdk\[mocap\]'"):
        make_source(MocapOptions(system="vicon", host="127.0.0.1"))


# -- the resending link --------------------------------------------------------------------------------------
def test_requests_are_recognised_and_streams_are_not():
    rp = cflink.reply_prefix
    assert rp(cflink.LINKCTRL, 1, b"\x00") == b""
    assert rp(cflink.PLATFORM, 1, b"\x00") == b"\x00"
    assert rp(cflink.LOGGING, 0, b"\x02\x05\x00") == b"\x02\x05\x00"  # TOC item v2, index 5
    assert rp(cflink.PARAM, 0, b"\x03") == b"\x03"  # TOC info v2
    assert rp(cflink.LOGGING, 1, b"\x06\x01\x05\x00") == b"\x06\x01"  # create block v2, id 1
    assert rp(cflink.LOGGING, 1, b"\x05") == b"\x05"  # reset
    assert rp(cflink.PARAM, 1, b"\x07\x00") == b"\x07\x00"
    assert rp(cflink.SUPERVISOR, 1, b"\x01\x01") == b"\x81"
    assert rp(0x07, 0, b"\x01" + bytes(16)) is None  # a velocity setpoint
    assert rp(0x08, 0, b"\x0c\x00") is None  # a high-level go_to
    assert rp(0x06, 1, b"\x08") is None  # an external pose


def test_round_trip_timeout_follows_the_measured_rtt():
    rtt = cflink.RoundTrip()
    assert rtt.timeout_s() == cflink.INITIAL_RTO_S
    for _ in range(20):
        rtt.add(0.001)
    assert rtt.timeout_s() == cflink.MIN_RTO_S
    for _ in range(50):
        rtt.add(0.3)
    assert 0.3 <= rtt.timeout_s() <= cflink.MAX_RTO_S
    assert rtt.timeout_s(5) == cflink.MAX_RTO_S


class DroppingPeer:
    """A UDP peer on 127.0.0.1 that ignores the first ``drop`` copies of each request and echoes the rest."""

    def __init__(self, drop: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", free_port_range(1)))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.drop = drop
        self.seen: dict[bytes, int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(64)
            except socket.timeout:
                continue
            n = self.seen[data] = self.seen.get(data, 0) + 1
            if n > self.drop:
                self.sock.sendto(data + b"\x2a", addr)  # the request's bytes echoed, then a value

    def close(self):
        self._stop.set()
        self._thread.join(2)
        self.sock.close()


def open_link(port: int) -> cflink.ResendingUdpLink:
    uri = f"udp://127.0.0.1:{port}"
    cflink.use_resending(uri)
    link = cflink.ResendingUdpLink()
    try:
        link.connect(uri, None, None)
    finally:
        cflink.use_resending(uri, False)
    return link


@pytest.mark.parametrize("drop", [1, 3])
def test_an_unanswered_request_is_resent_until_answered(drop):
    peer = DroppingPeer(drop)
    link = open_link(peer.port)
    try:
        request = CRTPPacket()
        request.set_header(cflink.PARAM, 1)  # a parameter read, id 7
        request.data = b"\x07\x00"
        t0 = time.monotonic()
        link.send_packet(request)
        reply = link.receive_packet(5)
        assert reply is not None and reply.port == cflink.PARAM and bytes(reply.data) == b"\x07\x00\x2a"
        assert peer.seen[bytes([request.header]) + b"\x07\x00"] == drop + 1
        assert link.resent == drop and link.pending_count == 0
        assert time.monotonic() - t0 < 5
    finally:
        link.close()
        peer.close()


def test_a_stream_packet_is_sent_once():
    peer = DroppingPeer(drop=100)
    link = open_link(peer.port)
    try:
        setpoint = CRTPPacket()
        setpoint.set_header(0x07, 0)
        setpoint.data = b"\x01" + bytes(16)
        link.send_packet(setpoint)
        deadline = time.monotonic() + 0.6  # three initial resend timeouts
        while time.monotonic() < deadline and not peer.seen:
            time.sleep(0.01)
        time.sleep(3 * cflink.INITIAL_RTO_S)
        assert list(peer.seen.values()) == [1] and link.resent == 0 and link.pending_count == 0
    finally:
        link.close()
        peer.close()


def test_the_link_is_registered_with_cflib_for_the_uris_it_carries():
    import cflib.crtp
    cflink.install()
    cflink.install()  # once only
    assert cflib.crtp.CLASSES.count(cflink.ResendingUdpLink) == 1
    assert cflib.crtp.CLASSES[0] is cflink.ResendingUdpLink
    uri = f"udp://127.0.0.1:{free_port_range(1)}"
    cflink.use_resending(uri, True)
    try:
        driver = cflib.crtp.get_link_driver(uri)
        assert isinstance(driver, cflink.ResendingUdpLink)
        driver.close()
    finally:
        cflink.use_resending(uri, False)
    driver = cflib.crtp.get_link_driver(uri)  # other URIs, and other cflib users: cflib's own driver
    assert type(driver).__name__ == "UdpDriver"
    driver.close()


# == the real cflib against the emulator over 127.0.0.1 (slow: real time, emulator processes) ===============
def _driver(uri: str, cache_dir, vehicle_id: str = "cf1", context: RunContext | None = None, **options):
    context = context or RunContext(frame=Frame(ORIGIN))
    return CrazyflieDriver(VehicleSpec(vehicle_id, "crazyflie", uri, options={"cache_dir": str(cache_dir), **options}),
                           context)


async def _fly_up(vehicle, altitude_m: float = 1.0):
    await vehicle.arm()
    await vehicle.takeoff(altitude_m)
    await vehicle.wait_until(lambda s: s.in_air and abs(s.position.z - altitude_m) < 0.05, 15)


async def _arrive(vehicle, target: Vec3, tolerance_m: float = 0.05, timeout_s: float = 20.0):
    return await vehicle.wait_until(lambda s: s.position.dist(target) <= tolerance_m, timeout_s)


@pytest.mark.slow
@pytest.mark.realtime
async def test_check_driver_passes_on_the_emulator(tmp_path):
    from hail.testing import check_driver
    from crazyflie_harness import Emulator
    with Emulator() as emu:
        silent_port = free_port_range(1)  # nothing listens there
        context = RunContext(frame=Frame(ORIGIN))
        driver = _driver(emu.uri(0), tmp_path, context=context)
        report = await check_driver(driver, altitude_m=1.0, leg_m=2.0, speed_m_s=0.5,
                                    unresponsive=lambda: _driver(f"udp://127.0.0.1:{silent_port}", tmp_path, "cf9",
                                                                 context))
        assert not report.not_applicable and "connect gives up within its timeout" in report.passed


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.parametrize("peer", ["nothing", "not a crazyflie"])
async def test_a_connect_to_a_silent_port_fails_within_its_timeout_naming_the_uri(tmp_path, peer):
    echo = DroppingPeer(drop=0) if peer == "not a crazyflie" else None  # echoes: no "Bitcraze Crazyflie"
    port = echo.port if echo else free_port_range(1)
    uri = f"udp://127.0.0.1:{port}"
    driver = _driver(uri, tmp_path)
    t0 = time.monotonic()
    try:
        with pytest.raises(LinkError) as err:
            await driver.connect(1.0)
        took_s = time.monotonic() - t0
    finally:
        await driver.close()
        if echo:
            echo.close()
    assert uri in str(err.value)
    if peer == "nothing":
        assert "no answer" in str(err.value) and "1 s" in str(err.value) and "nothing listens" in str(err.value)
        assert took_s < 1.0 + 1.0  # the timeout plus closing cflib's threads
    else:
        assert "wrong protocol version" in str(err.value) and "not as a Crazyflie" in str(err.value)
        assert took_s < 1.0  # refused as soon as the link answered wrongly
    assert udp_port_free(port) or echo


@pytest.mark.slow
@pytest.mark.realtime
async def test_connect_uses_the_toc_cache_the_second_time(tmp_path):
    from crazyflie_harness import Emulator
    with Emulator() as emu:
        for attempt in ("cold", "warm"):
            driver = _driver(emu.uri(0), tmp_path)
            try:
                await driver.connect(10)
                sent = driver.bridge.link_stats().sent
            finally:
                await driver.close()
            if attempt == "cold":
                cold_sent = sent
                assert list(tmp_path.glob("*.json")), "cflib wrote no TOC cache"
        # warm: no TOC item is asked for, only the TOCs' CRCs (and the parameter values)
        assert sent < cold_sent - 40, (cold_sent, sent)


@pytest.mark.slow
@pytest.mark.realtime
async def test_goto_flies_at_the_commanded_speed(tmp_path):
    from hail import Vehicle
    from crazyflie_harness import Emulator
    with Emulator() as emu:
        vehicle = Vehicle(_driver(emu.uri(0), tmp_path))
        try:
            await vehicle.connect(10)
            await _fly_up(vehicle)
            samples = []
            target, speed = Vec3(2.0, 1.0, 1.0), 0.4
            start = vehicle.state.position
            t0 = clock.now()
            await vehicle.goto(target, speed)
            while vehicle.state.position.dist(target) > 0.02:
                samples.append(vehicle.state)
                assert clock.now() - t0 < 20
                await clock.sleep(0.05)
            took_s = clock.now() - t0
        finally:
            await vehicle.close()
    leg_m = start.dist(target)
    mid = [s.speed_m_s for s in samples if 0.2 * leg_m < s.position.dist(start) < 0.8 * leg_m]
    assert len(mid) >= 10
    mid.sort()
    assert mid[len(mid) // 2] == pytest.approx(speed, rel=0.05)  # the reported speed, mid-leg
    assert took_s == pytest.approx(leg_m / speed, abs=0.3)  # a straight line at that speed, no faster


@pytest.mark.slow
@pytest.mark.realtime
async def test_velocity_then_goto_hands_back_to_the_high_level_commander(tmp_path):
    from hail import Vehicle
    from crazyflie_harness import Emulator
    with Emulator() as emu:
        driver = _driver(emu.uri(0), tmp_path)
        vehicle = Vehicle(driver)
        try:
            await vehicle.connect(10)
            await _fly_up(vehicle)
            await vehicle.set_velocity(Vec3(0.0, 0.5, 0.0))
            await clock.sleep(1.5)
            moving = vehicle.state
            assert moving.velocity.y == pytest.approx(0.5, abs=0.05) and moving.position.y > 0.4
            target = Vec3(1.0, 0.0, 1.2)
            await vehicle.goto(target, 0.5)
            await _arrive(vehicle, target)
            assert driver.feed.supervisor.bit(8)  # "HL control is active": the high-level commander flies it
            await clock.sleep(0.5)
            assert vehicle.state.position.dist(target) <= 0.05  # and stays there: no setpoint stream left
            await vehicle.land()
            await vehicle.wait_until(lambda s: not s.in_air, 15)
        finally:
            await vehicle.close()


@pytest.mark.slow
@pytest.mark.realtime
async def test_a_dropped_link_is_link_lost_within_the_link_timeout_plus_one_telemetry_period(tmp_path):
    from hail import Vehicle
    from crazyflie_harness import Emulator
    link_timeout_s, rate_hz = 0.5, 20.0
    with Emulator(["--drop-link-after", "3"]) as emu:
        vehicle = Vehicle(_driver(emu.uri(0), tmp_path, link_timeout_s=link_timeout_s, telemetry_rate_hz=rate_hz))
        try:
            await vehicle.connect(5)
            await vehicle.wait_until(lambda s: s.connected, 5)
            heard_s = clock.now()
            async for s in vehicle.states():  # arrival times: the link drops after the last sample heard
                if s.connected:
                    heard_s = clock.now()
                else:
                    lost, told_s = s, clock.now()
                    break
            with pytest.raises(CommandRejected) as err:
                await vehicle.goto(Vec3(1, 0, 1), 0.5)
        finally:
            await vehicle.close()
    assert err.value.reason is Reason.LINK_LOST, err.value
    assert not lost.link_ok
    # told after link_timeout_s of silence, and within it plus one telemetry period of the last sample heard
    # (so within that of the drop, which came after that sample)
    assert link_timeout_s <= told_s - heard_s <= link_timeout_s + 1 / rate_hz, told_s - heard_s


@pytest.mark.slow
@pytest.mark.realtime
async def test_a_flight_completes_under_ten_percent_loss_each_way(tmp_path):
    from hail import Vehicle
    from crazyflie_harness import Emulator
    with Emulator(["--loss", "0.1", "--seed", "3"]) as emu:
        driver = _driver(emu.uri(0), tmp_path)
        vehicle = Vehicle(driver)
        try:
            await vehicle.connect(15)
            resent = driver.bridge.link_stats().resent
            await _fly_up(vehicle)
            for target in (Vec3(1.0, 1.0, 1.0), Vec3(0.0, 1.0, 1.5)):
                await vehicle.goto(target, 0.5)
                await _arrive(vehicle, target)
            await vehicle.set_velocity(Vec3(0.3, 0.0, 0.0))
            await clock.sleep(1.0)
            await vehicle.hold()
            await vehicle.land()
            await vehicle.wait_until(lambda s: not s.in_air and s.position.z < 0.05, 20)
        finally:
            await vehicle.close()
    assert resent > 0  # the connect needed the resending link


@pytest.mark.slow
@pytest.mark.realtime
async def test_the_emulated_mocap_feeds_extpos_and_the_vehicle_flies_on_it(tmp_path):
    from hail import Vehicle
    from crazyflie_harness import Emulator
    mocap_port = free_port_range(1)
    context = RunContext(frame=Frame(ORIGIN))
    with Emulator(["--mocap-port", str(mocap_port), "--start", "0.5,0.5"], count=2) as emu:
        drivers = [_driver(emu.uri(i), tmp_path, f"ferry{i + 1}", context,
                           mocap={"system": "emulated", "port": mocap_port, "body": f"cf{i + 1}"})
                   for i in range(2)]
        vehicles = [Vehicle(d) for d in drivers]
        try:
            await asyncio.gather(*(v.connect(10) for v in vehicles))
            # a mocap-only estimate starts at the origin: known once the external positions arrive
            for v, start in zip(vehicles, (Vec3(0.5, 0.5, 0), Vec3(1.0, 0.0, 0))):
                await v.wait_until(lambda s, start=start: s.position_known and s.position.dist(start) < 0.02, 5)
            await _fly_up(vehicles[0])
            target = Vec3(1.5, 1.5, 1.0)
            await vehicles[0].goto(target, 0.5)
            await _arrive(vehicles[0], target)
            assert drivers[0]._extpos.sent > 100 and drivers[1]._extpos.sent > 100
            source = context.resource(drivers[0].opts.mocap.key())
            assert source.frames > 100
        finally:
            for v in vehicles:
                await v.close()
            await context.close_shared()
    assert udp_port_free(mocap_port)


def _stigmergy_on_crazyflies(base_port: int, duration_s: float, cache_dir) -> dict:
    """examples/stigmergy.yaml with nothing changed but the driver, the addresses and the run length."""
    import yaml
    data = yaml.safe_load((EXAMPLES / "stigmergy.yaml").read_text())
    data["defaults"] = {"driver": "crazyflie", "options": {"cache_dir": str(cache_dir)}}
    for i, v in enumerate(data["vehicles"]):
        v["address"] = f"udp://127.0.0.1:{base_port + i}"
        v.pop("start")  # the emulator starts each vehicle there instead
    data["run"]["duration_s"] = duration_s
    data["run"]["progress"] = False
    return data


@pytest.mark.slow
@pytest.mark.realtime
async def test_the_stigmergy_example_runs_unchanged_on_two_emulated_crazyflies(tmp_path):
    import yaml
    from hail import parse_config, run_async
    from crazyflie_harness import Emulator
    vehicles = yaml.safe_load((EXAMPLES / "stigmergy.yaml").read_text())["vehicles"]
    starts = [",".join(map(str, v["start"])) for v in vehicles]
    with Emulator(["--start", starts[0], "--start", starts[1]], count=2) as emu:
        cfg = parse_config(_stigmergy_on_crazyflies(emu.base_port, 25.0, tmp_path))
        result = await run_async(cfg, stop_on_signals=False)
    assert result.stopped_by == "duration" and result.clock == "real", result.error
    total = 0
    for ferry in ("ferry1", "ferry2"):
        assert result.vehicles[ferry]["accepted"] >= 2 and result.vehicles[ferry]["rejected"] == 0, result.vehicles
        readings = result.recorder.series("pheromone", ferry)  # one per contact with a user: data exchanged
        speeds = result.recorder.series("requested_speed_m_s", ferry)
        assert readings and len(speeds) == len(readings) + 1, (ferry, readings, speeds)
        total += len(readings)
    assert result.algorithm["contacts"] == total


@pytest.mark.slow
def test_a_plain_cflib_script_flies_an_emulated_crazyflie(tmp_path):
    """No project driver: cflib alone, as a user's script, through connect, a log block, takeoff, go_to, land."""
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.log import LogConfig
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
    from crazyflie_harness import Emulator

    if not cflib.crtp.CLASSES:
        cflib.crtp.init_drivers()
    samples: list[tuple[float, dict]] = []

    def wait_for(predicate, timeout_s: float) -> float:
        t0 = time.monotonic()
        while not (samples and predicate(samples[-1][1])):
            assert time.monotonic() - t0 < timeout_s, samples[-1:] or "no log data"
            time.sleep(0.01)
        return time.monotonic() - t0

    with Emulator() as emu:
        with SyncCrazyflie(emu.uri(0), cf=Crazyflie(rw_cache=str(tmp_path))) as scf:
            cf = scf.cf
            block = LogConfig("pose", period_in_ms=50)
            for name in ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "supervisor.info"):
                block.add_variable(name)
            block.data_received_cb.add_callback(lambda ts, data, conf: samples.append((time.monotonic(), data)))
            cf.log.add_config(block)
            block.start()
            wait_for(lambda d: True, 5)
            cf.supervisor.send_arming_request(True)
            wait_for(lambda d: d["supervisor.info"] & (1 << IS_ARMED), 5)
            cf.high_level_commander.takeoff(1.0, 2.0)
            wait_for(lambda d: abs(d["stateEstimate.z"] - 1.0) < 0.02, 5)
            cf.high_level_commander.go_to(1.0, 0.5, 1.0, 0.0, 2.0)
            # the smooth polynomial is within a centimetre at 0.87 d, within 0.1 mm at 0.96 d
            took_s = wait_for(lambda d: abs(d["stateEstimate.x"] - 1.0) < 1e-4
                              and abs(d["stateEstimate.y"] - 0.5) < 1e-4, 5)
            assert took_s == pytest.approx(2.0, abs=0.15)  # a go_to of duration d arrives at d
            cf.high_level_commander.land(0.0, 2.0)
            wait_for(lambda d: d["stateEstimate.z"] < 0.02 and not d["supervisor.info"] & (1 << IS_FLYING), 8)
            block.stop()
    rates = [b[0] - a[0] for a, b in zip(samples, samples[1:])]
    assert sorted(rates)[len(rates) // 2] == pytest.approx(0.05, abs=0.01)  # the block's 20 Hz


@pytest.mark.slow
@pytest.mark.realtime
async def test_what_the_firmware_would_ignore_is_refused_in_its_words(tmp_path):
    from crazyflie_harness import Emulator
    with Emulator() as emu:
        driver = _driver(emu.uri(0), tmp_path)
        try:
            await driver.connect(10)
            with pytest.raises(CommandRejected) as err:
                await driver.takeoff(1.0)  # not armed: the supervisor would keep the motors off
            assert err.value.reason is Reason.VEHICLE_REJECTED and "not armed" in str(err.value)
            assert "Can be armed" in str(err.value)
            await driver.arm()
            with pytest.raises(CommandRejected) as err:
                await driver.set_velocity(Vec3(0.5, 0, 0))  # on the ground: setpoints would take off
            assert err.value.reason is Reason.VEHICLE_REJECTED and "not flying" in str(err.value)
            await driver.takeoff(1.0)
            with pytest.raises(CommandRejected) as err:
                await driver.takeoff(1.5)  # the planner takes off only when stopped: its answer, its words
            assert err.value.reason is Reason.VEHICLE_REJECTED and "unless it is stopped" in str(err.value)
            while not (driver.feed.in_air and driver.feed.position.z > 0.95):
                await asyncio.sleep(0.05)
            await driver.land()
            await driver.land()  # the planner answers 1 while it lands: landing is what was asked, accepted
            await asyncio.sleep(0.2)
            assert driver.feed.in_air and driver.feed.position.z > 0.5  # no emergency stop: it is landing
        finally:
            await driver.close()


@pytest.mark.slow
@pytest.mark.realtime
async def test_closing_in_the_air_hovers_or_with_emergency_stop_on_interrupt_stops_the_motors(tmp_path):
    from crazyflie_harness import Emulator

    async def connected(**options):
        d = _driver(emu.uri(0), tmp_path, **options)
        await d.connect(10)
        await asyncio.sleep(0.2)  # a few samples
        return d

    with Emulator() as emu:
        first = await connected()
        await first.arm()
        await first.takeoff(1.0)
        while not (first.feed.in_air and first.feed.position.z > 0.95):
            await asyncio.sleep(0.05)
        await first.close()  # by default: it keeps hovering where it is
        second = await connected(emergency_stop_on_interrupt=True)
        try:
            assert second.feed.in_air and second.feed.position.z > 0.9
        finally:
            await second.close()  # now: motors off
        third = await connected()
        try:
            for _ in range(100):
                if not third.feed.in_air and third.feed.position.z < 0.05:
                    break
                await asyncio.sleep(0.05)
            assert not third.feed.in_air and third.feed.position.z < 0.05, (third.feed.position, third.feed.supervisor)
        finally:
            await third.close()
