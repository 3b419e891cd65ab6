"""The comms API: link models (disk, log-normal shadowing), the medium interface and its in-process
implementation (delivery, request and reply, association delay, ground-to-ground isolation, errors,
observations that never draw), and the medium a configuration builds."""

from __future__ import annotations

import asyncio
import math
from types import SimpleNamespace

import numpy as np
import pytest

import hail
from hail import ConfigError, LinkError, clock
from hail.comms import DiskLink, InProcessMedium, LogNormalShadowing, Medium, Message, link_model
from hail.world import medium_of

RNG = np.random.default_rng(0)  # the disk model ignores it


# -- DiskLink -------------------------------------------------------------------------------


def test_disk_link_measures_horizontal_distance_by_default():
    ground, above = (0.0, 0.0, 0.0), (3.0, 4.0, 10.0)  # 5 m apart horizontally, sqrt(125) m in 3-D
    assert DiskLink(5.0).hears(ground, above, RNG)
    assert DiskLink(5.0).hears(above, ground, RNG)
    assert not DiskLink(4.99).hears(ground, above, RNG)
    # Altitude never matters horizontally: straight above at any height is in range.
    assert DiskLink(0.2).hears(ground, (0.0, 0.0, 100.0), RNG)


def test_disk_link_in_three_dimensions_counts_altitude():
    ground, above = (0.0, 0.0, 0.0), (3.0, 4.0, 10.0)
    d3 = math.sqrt(125.0)
    assert not DiskLink(5.0, horizontal=False).hears(ground, above, RNG)
    assert not DiskLink(d3 - 1e-3, horizontal=False).hears(ground, above, RNG)
    assert DiskLink(d3 + 1e-3, horizontal=False).hears(ground, above, RNG)
    assert not DiskLink(0.2, horizontal=False).hears(ground, (0.0, 0.0, 1.0), RNG)


def test_disk_link_boundary_is_inclusive_and_sharp():
    link = DiskLink(0.2)
    a = (1.0, 1.0, 0.0)
    assert link.hears(a, (1.2, 1.0, 2.0), RNG)  # exactly at range (to rounding): heard
    assert link.hears(a, (1.0 + 0.2 * math.cos(0.7), 1.0 + 0.2 * math.sin(0.7), 0.0), RNG)
    assert not link.hears(a, (1.0 + 0.2 * (1 + 1e-6), 1.0, 0.0), RNG)  # a micrometre beyond: not heard
    assert not link.hears(a, (1.3, 1.0, 0.0), RNG)


# -- LogNormalShadowing ---------------------------------------------------------------------


def hear_fraction(link, d: float, draws: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    a, b = (0.0, 0.0, 0.0), (d, 0.0, 5.0)
    return sum(link.hears(a, b, rng) for _ in range(draws)) / draws


def expected_fraction(link: LogNormalShadowing, d: float) -> float:
    """P(X >= 10 n log10(d / range)), X ~ N(0, sigma): heard when the shadowing beats the path loss."""
    loss_db = 10 * link.path_loss_exponent * math.log10(d / link.range_m)
    return 0.5 * math.erfc(loss_db / (link.sigma_db * math.sqrt(2)))


def test_lognormal_hears_half_the_time_at_its_range():
    link = LogNormalShadowing(50.0)
    f = hear_fraction(link, 50.0, 20000, seed=1)
    assert f == pytest.approx(0.5, abs=0.015)


def test_lognormal_probability_falls_with_distance_as_the_model_says():
    link = LogNormalShadowing(50.0, path_loss_exponent=3.0, sigma_db=4.0)
    distances = [10.0, 35.0, 50.0, 65.0, 80.0, 120.0]
    fractions = [hear_fraction(link, d, 8000, seed=i) for i, d in enumerate(distances)]
    for d, f in zip(distances, fractions):
        assert f == pytest.approx(expected_fraction(link, d), abs=0.02), d
    assert all(a > b for a, b in zip(fractions, fractions[1:])), fractions
    assert fractions[0] > 0.95 and fractions[-1] < 0.05


def test_lognormal_is_reproducible_from_its_seed():
    link = LogNormalShadowing(50.0)
    a, b, c = ([link.hears((0, 0, 0), (55.0, 0, 0), rng) for _ in range(200)]
               for rng in (np.random.default_rng(42), np.random.default_rng(42), np.random.default_rng(43)))
    assert a == b
    assert a != c and 0 < sum(a) < 200  # a real coin, not a constant


def test_lognormal_without_shadowing_is_a_disk():
    link = LogNormalShadowing(50.0, sigma_db=0.0)
    rng = np.random.default_rng(0)
    assert link.hears((0, 0, 0), (49.9, 0, 30.0), rng)  # horizontal by default
    assert not link.hears((0, 0, 0), (50.1, 0, 0), rng)
    assert not LogNormalShadowing(50.0, sigma_db=0.0, horizontal=False).hears((0, 0, 0), (40.0, 0, 40.0), rng)


def test_link_model_factory():
    disk = link_model("disk", 0.2, horizontal=False)
    assert disk == DiskLink(0.2, False)
    ln = link_model("lognormal", 50.0, path_loss_exponent=2.5, sigma_db=6.0)
    assert ln == LogNormalShadowing(50.0, 2.5, 6.0, True)
    with pytest.raises(ConfigError) as err:
        link_model("ether", 1.0)
    assert err.value.path == "world.comms.model"


# -- Medium ---------------------------------------------------------------------------------


def two_nodes(link=None, **kw):
    """A ground node at the origin and a ferry whose position the test moves."""
    medium = InProcessMedium(link or DiskLink(1.0), **kw)
    ferry_at = [(0.5, 0.0, 2.0)]
    ground = medium.attach("user1", lambda: (0.0, 0.0, 0.0), ground=True)
    ferry = medium.attach("ferry1", lambda: ferry_at[0])
    return medium, ground, ferry, ferry_at


async def echo(radio, log: list):
    """A node program that answers every message with a 'pong' carrying the payload."""
    async for msg in radio:
        log.append((clock.now(), msg))
        radio.reply(msg, "pong", {"echo": msg.payload})


async def test_send_in_range_delivers_a_message():
    medium, ground, ferry, _ = two_nodes()
    await clock.sleep(3.0)
    msg = ferry.send("user1", "hello", {"k": 1})
    assert isinstance(msg, Message)
    assert (msg.sender, msg.receiver, msg.kind, msg.payload, msg.sent_at_s, msg.reply_to) == \
        ("ferry1", "user1", "hello", {"k": 1}, 3.0, None)
    got = await clock.wait_for(ground.receive(), 1.0)
    assert got is msg and clock.now() == 3.0  # no delay configured: delivered at once
    assert (medium.sent, medium.delivered) == (1, 1)


async def test_send_out_of_range_returns_none_and_delivers_nothing():
    medium, ground, ferry, ferry_at = two_nodes()
    ferry_at[0] = (1.5, 0.0, 0.0)
    assert not ferry.can_reach("user1") and not ground.can_reach("ferry1")
    assert ferry.send("user1", "hello") is None
    assert ground.send("ferry1", "hello") is None
    assert ferry.send("nobody", "hello") is None  # an unknown node is out of range too
    await clock.sleep(5.0)
    assert ground._inbox.empty() and ferry._inbox.empty()
    assert (medium.sent, medium.delivered) == (3, 0)
    ferry_at[0] = (0.0, 0.9, 10.0)  # back in range (horizontally)
    sent = ferry.send("user1", "hello", [7])
    got = await clock.wait_for(ground.receive(), 1.0)
    assert got is sent and (got.sender, got.receiver, got.kind, got.payload) == ("ferry1", "user1", "hello", [7])
    assert (medium.sent, medium.delivered) == (4, 1)


async def test_request_reply_round_trip():
    medium, ground, ferry, _ = two_nodes()
    log = []
    task = asyncio.ensure_future(echo(ground, log))
    await clock.sleep(2.0)
    reply = await ferry.request("user1", "ping", [1, 2, 3], timeout_s=5.0)
    assert reply.kind == "pong" and reply.payload == {"echo": [1, 2, 3]}
    assert (reply.sender, reply.receiver) == ("user1", "ferry1")
    (t, req), = log
    assert reply.reply_to == req.msg_id and req.kind == "ping" and t == 2.0
    assert clock.now() == 2.0
    assert ferry._waiting == {} and ferry._inbox.empty()  # the reply went to the waiter, not the inbox
    # A second request gets its own reply.
    reply2 = await ferry.request("user1", "ping", "again")
    assert reply2.payload == {"echo": "again"} and reply2.reply_to != reply.reply_to
    task.cancel()


async def test_association_delay_delays_delivery_exactly_and_not_replies():
    medium, ground, ferry, _ = two_nodes(association_delay_s=1.5)
    log = []
    task = asyncio.ensure_future(echo(ground, log))
    await clock.sleep(10.0)
    reply = await ferry.request("user1", "ping", "x", timeout_s=5.0)
    (t_received, req), = log
    assert req.sent_at_s == 10.0
    assert t_received == 11.5  # the request waited the association delay, exactly
    assert clock.now() == 11.5  # the reply did not: the round trip costs one delay, not two
    assert reply.sent_at_s == 11.5
    # A plain message is delayed too, and nothing arrives early.
    ferry.send("user1", "note")
    await clock.sleep(1.499)
    assert len(log) == 1
    await clock.sleep(0.01)
    assert len(log) == 2 and log[1][0] == pytest.approx(13.0, abs=1e-9) and log[1][1].kind == "note"
    task.cancel()


async def test_a_request_times_out_when_the_delay_exceeds_its_timeout():
    _, ground, ferry, _ = two_nodes(association_delay_s=3.0)
    task = asyncio.ensure_future(echo(ground, []))
    with pytest.raises(LinkError, match="no reply"):
        await ferry.request("user1", "ping", timeout_s=2.0)
    assert clock.now() == 2.0
    task.cancel()


async def test_ground_nodes_do_not_hear_each_other():
    medium = InProcessMedium(DiskLink(10.0))
    a = medium.attach("user1", lambda: (0.0, 0.0, 0.0), ground=True)
    b = medium.attach("user2", lambda: (0.0, 0.0, 0.0), ground=True)  # even co-located
    f = medium.attach("ferry1", lambda: (1.0, 0.0, 2.0))
    assert not medium.can_reach("user1", "user2")
    assert a.send("user2", "hi") is None
    assert sorted(a.neighbours()) == ["ferry1"] and sorted(f.neighbours()) == ["user1", "user2"]
    with pytest.raises(LinkError):
        await a.request("user2", "hi")
    await clock.sleep(1.0)
    assert b._inbox.empty()
    # Vehicles hear each other: only ground-to-ground is cut.
    g = medium.attach("ferry2", lambda: (2.0, 0.0, 3.0))
    assert medium.can_reach("ferry1", "ferry2")
    sent = g.send("ferry1", "hi")
    assert await clock.wait_for(f.receive(), 1.0) is sent and (sent.sender, sent.kind) == ("ferry2", "hi")


async def test_ground_to_ground_when_configured():
    medium = InProcessMedium(DiskLink(10.0), ground_to_ground=True)
    a = medium.attach("user1", lambda: (0.0, 0.0, 0.0), ground=True)
    b = medium.attach("user2", lambda: (5.0, 0.0, 0.0), ground=True)
    medium.attach("user3", lambda: (50.0, 0.0, 0.0), ground=True)
    sent = a.send("user2", "hi", 3)
    got = await clock.wait_for(b.receive(), 1.0)
    assert got is sent and (got.sender, got.receiver, got.payload) == ("user1", "user2", 3)
    assert a.send("user3", "hi") is None  # range still applies
    assert a.neighbours() == ["user2"]


async def test_request_to_an_unreachable_node_raises_at_once():
    medium, ground, ferry, ferry_at = two_nodes()
    ferry_at[0] = (3.0, 0.0, 2.0)
    await clock.sleep(1.0)
    with pytest.raises(LinkError, match="out of radio range"):
        await ferry.request("user1", "ping", timeout_s=5.0)
    assert clock.now() == 1.0  # no waiting for a timeout
    with pytest.raises(LinkError):
        await ferry.request("user9", "ping")
    assert ferry._waiting == {}


async def test_request_timeout_raises_link_error_after_exactly_the_timeout():
    medium, ground, ferry, _ = two_nodes()
    await clock.sleep(4.0)
    with pytest.raises(LinkError, match="no reply from user1 within 2.5 s"):
        await ferry.request("user1", "ping", timeout_s=2.5)  # nobody answers
    assert clock.now() == 6.5
    assert ferry._waiting == {}
    assert (await clock.wait_for(ground.receive(), 0.1)).kind == "ping"  # it was delivered, just not answered
    # A reply arriving after the timeout is not lost: it lands in the inbox.
    ground.send("ferry1", "late", reply_to=1)
    late = await clock.wait_for(ferry.receive(), 0.1)
    assert late.kind == "late"


async def test_duplicate_radio_is_refused():
    medium = InProcessMedium(DiskLink(1.0))
    medium.attach("a", lambda: (0, 0, 0))
    with pytest.raises(ValueError):
        medium.attach("a", lambda: (0, 0, 0))


async def test_lognormal_medium_is_seeded():
    def pattern(seed):
        medium = InProcessMedium(LogNormalShadowing(1.0), np.random.default_rng(seed))
        medium.attach("g", lambda: (0.0, 0.0, 0.0), ground=True)
        f = medium.attach("f", lambda: (1.0, 0.0, 0.0))
        return [f.send("g", "x") is not None for _ in range(300)]

    assert pattern(5) == pattern(5)
    assert pattern(5) != pattern(6)
    assert 0.4 < sum(pattern(5)) / 300 < 0.6


# -- the interface, and observations that never draw ---------------------------------------------


def test_medium_is_an_interface():
    with pytest.raises(TypeError):
        Medium()
    assert issubclass(InProcessMedium, Medium)
    abstract = Medium.__abstractmethods__
    assert {"attach", "radio", "nodes", "can_reach", "range_m", "association_delay_s", "transmit"} <= abstract


def test_radio_and_medium_expose_the_link_read_only():
    medium = InProcessMedium(LogNormalShadowing(40.0), association_delay_s=2.5)
    radio = medium.attach("ferry1", lambda: (0.0, 0.0, 0.0))
    assert (medium.range_m, medium.association_delay_s) == (40.0, 2.5)
    assert (radio.range_m, radio.association_delay_s) == (40.0, 2.5)
    with pytest.raises(AttributeError):
        radio.association_delay_s = 0.0
    with pytest.raises(AttributeError):
        medium.range_m = 1.0
    assert medium.radio("ferry1") is radio and medium.nodes() == ["ferry1"]
    with pytest.raises(ConfigError, match="no radio is attached for 'ghost'"):
        medium.radio("ghost")
    assert not hasattr(radio, "medium")  # a node program holds its radio, not the medium


@pytest.mark.parametrize("d, heard", [(39.0, True), (40.0, True), (40.01, False), (80.0, False)])
def test_lognormal_observation_is_the_median_link(d, heard):
    """``can_reach`` answers for the median link: up while the path-loss margin is >= 0 dB, i.e. while
    a transmission gets through at least half the time (exactly half at the range)."""
    link = LogNormalShadowing(40.0, sigma_db=6.0)
    medium = InProcessMedium(link, np.random.default_rng(0))
    medium.attach("g", lambda: (0.0, 0.0, 0.0), ground=True)
    f = medium.attach("f", lambda: (d, 0.0, 3.0))
    assert [medium.can_reach("f", "g") for _ in range(50)] == [heard] * 50  # the same answer every time
    assert f.neighbours() == (["g"] if heard else [])
    assert (expected_fraction(link, d) >= 0.5) == heard


async def test_observations_never_draw_from_the_delivery_stream():
    rng = np.random.default_rng(11)
    medium = InProcessMedium(LogNormalShadowing(1.0), rng)
    medium.attach("g", lambda: (0.0, 0.0, 0.0), ground=True)
    f = medium.attach("f", lambda: (1.0, 0.0, 0.0))
    before = rng.bit_generator.state
    for _ in range(100):
        medium.can_reach("f", "g"), f.can_reach("g"), f.neighbours(), medium.neighbours("g")
    assert rng.bit_generator.state == before
    f.send("g", "x")  # a transmission draws: the stream is the one deliveries use
    assert rng.bit_generator.state != before


# -- the medium a configuration builds ----------------------------------------------------------


def test_medium_of_a_configuration():
    cfg = hail.parse_config({
        "world": {"comms": {"model": "disk", "range_m": 0.2, "association_delay_s": 1.5}},
        "defaults": {"driver": "mock"},
        "vehicles": [{"id": "ferry1", "start": [0, 0, 0]}],
        "ground_nodes": [{"id": "user1", "position": [0, 0, 0]}, {"id": "user2", "position": [0, 6, 0]},
                         {"id": "user3", "position": [6, 6, 0]}],
        "algorithm": {"name": "stigmergy", "params": {"s_min": 0.1, "s_max": 0.5, "decay_s": 45}},
        "run": {"duration_s": 10},
    })
    class FakeVehicle:  # what medium_of reads of a vehicle: its id and its live position
        id = "ferry1"
        state = SimpleNamespace(position=hail.Vec3(0.0, 5.9, 1.0))

        @property
        def position(self):
            return self.state.position

    vehicle = FakeVehicle()
    medium = medium_of(cfg, [vehicle], np.random.default_rng(0))
    assert isinstance(medium, Medium)
    assert medium.link == DiskLink(0.2, True)
    assert medium.range_m == 0.2 and medium.association_delay_s == 1.5 and not medium.ground_to_ground
    assert medium.nodes() == ["user1", "user2", "user3", "ferry1"]
    assert medium.radio("user1").ground and medium.radio("user2").ground and not medium.radio("ferry1").ground
    assert medium.radio("user2").position() == (0.0, 6.0, 0.0)
    assert medium.can_reach("ferry1", "user2") and not medium.can_reach("ferry1", "user1")
    vehicle.state = SimpleNamespace(position=hail.Vec3(0.1, 0.1, 1.0))  # the radio follows the live state
    assert medium.can_reach("ferry1", "user1") and not medium.can_reach("ferry1", "user2")
    assert not medium.can_reach("user1", "user2")


# -- the fast paths pinned against the general ones -----------------------------------------------


@pytest.mark.parametrize("horizontal", [True, False])
def test_disk_link_hears_exactly_what_in_range_says(horizontal):
    """``hears`` inlines ``in_range`` with the limit computed once: the same answer everywhere,
    the boundary (to the last bit) included."""
    link = DiskLink(0.2, horizontal)
    rng = np.random.default_rng(3)
    a = (1.0, 1.0, 0.5)
    limit_m = 0.2 * (1 + 1e-9)
    for _ in range(2000):
        angle, up = rng.uniform(0, 2 * math.pi), rng.uniform(-0.1, 0.1)
        r = limit_m * (1 + rng.choice([-1, 1]) * rng.uniform(0, 1e-12)) if rng.random() < 0.5 else rng.uniform(0, 0.4)
        b = (a[0] + r * math.cos(angle), a[1] + r * math.sin(angle), a[2] + (0.0 if horizontal else up))
        d_m = math.hypot(a[0] - b[0], a[1] - b[1]) if horizontal else math.dist(a, b)
        assert link.hears(a, b, RNG) == link.in_range(a, b) == (d_m <= limit_m)
    assert link == DiskLink(0.2, horizontal) and hash(link) == hash(DiskLink(0.2, horizontal))


def _hash_of(obj):
    """The hash, or the error hashing raised (a message carrying a dict is not hashable)."""
    try:
        return hash(obj)
    except TypeError as exc:
        return str(exc)


def test_the_mediums_message_is_the_dataclasss_message():
    """The medium builds its messages with ``fast_constructor``: the object ``Message(...)`` builds, its
    default, keywords, freezing, equality, hash and repr included."""
    import dataclasses

    from hail.comms import _new_message

    assert _new_message is not Message  # the fast constructor, not the fallback
    for args, kw in [((7, "ferry1", "user1", "visit", {"k": 1}, 2.5), {}),
                     ((7, "ferry1", "user1", "visit", {"k": 1}, 2.5, None), {}),
                     ((1, "a", "b", "k", ("t", 1), 0.0), {"reply_to": 3}),
                     ((), {"msg_id": 2, "sender": "s", "receiver": "r", "kind": "k", "payload": [1],
                           "sent_at_s": -0.0})]:
        built, constructed = _new_message(*args, **kw), Message(*args, **kw)
        assert type(built) is Message and built == constructed and _hash_of(built) == _hash_of(constructed)
        assert repr(built) == repr(constructed)
        for f in dataclasses.fields(Message):
            assert getattr(built, f.name) is getattr(constructed, f.name), f.name
        with pytest.raises(dataclasses.FrozenInstanceError):
            built.kind = "other"
    msg = _new_message(7, "ferry1", "user1", "visit", {"k": 1}, 2.5)
    assert msg != Message(8, "f", "u", "v", None, 0.0)
    assert [f.name for f in dataclasses.fields(Message)] == ["msg_id", "sender", "receiver", "kind", "payload",
                                                              "sent_at_s", "reply_to"]
    assert repr(msg) == ("Message(msg_id=7, sender='ferry1', receiver='user1', kind='visit', payload={'k': 1}, "
                         "sent_at_s=2.5, reply_to=None)")
    for bad_args, bad_kw in [((1, "a", "b"), {}), ((1, "a", "b", "k", None, 0.0, 3, 4), {}),
                             ((1, "a", "b", "k", None, 0.0), {"reply_to": 3, "extra": 1}),
                             ((1, "a", "b", "k", None, 0.0), {"msg_id": 1})]:
        for make in (_new_message, Message):
            with pytest.raises(TypeError):
                make(*bad_args, **bad_kw)


async def test_a_radio_the_medium_does_not_hold_cannot_transmit():
    """``transmit`` looks the sender up by id, as the observations do: a radio of another medium is unheard."""
    medium, ground, ferry, _ = two_nodes()
    other, *_ = two_nodes()
    stranger = other.attach("ghost", lambda: (0.0, 0.0, 0.0))
    assert medium.transmit(stranger, "user1", "hello", None, None) is None
    assert (medium.sent, medium.delivered) == (1, 0) and ground._inbox.empty()


async def test_receive_and_async_for_wait_on_the_inbox():
    medium, ground, ferry, _ = two_nodes()
    waiting = asyncio.ensure_future(ground.receive())
    await asyncio.sleep(0)
    assert not waiting.done()
    sent = ferry.send("user1", "one")
    assert await waiting is sent
    ferry.send("user1", "two")
    ferry.send("user1", "three")
    got = []
    async for msg in ground:
        got.append(msg.kind)
        if len(got) == 2:
            break
    assert got == ["two", "three"] and ground._inbox.empty()


async def test_a_delivered_message_wakes_readers_as_the_inbox_does():
    """``Radio._deliver`` puts a request in the inbox as ``_Mailbox.put_nowait`` does: the same first
    live reader woken, a cancelled one skipped, the rest left waiting, the same order."""
    from hail.comms import _Mailbox

    async def scenario(put) -> list:
        inbox = _Mailbox()
        got: list = []

        async def reader(name):
            got.append((name, await inbox.get()))

        tasks = [asyncio.ensure_future(reader(n)) for n in ("a", "b", "c")]
        await asyncio.sleep(0)
        tasks[0].cancel()
        await asyncio.sleep(0)
        put(inbox, "m1")
        put(inbox, "m2")
        await asyncio.sleep(0)
        await asyncio.sleep(0)
        put(inbox, "m3")
        await asyncio.sleep(0)
        await asyncio.sleep(0)
        put(inbox, "m4")  # nobody waits now: it stays queued
        return got + [inbox.qsize(), [t.cancelled() for t in tasks]]

    def through_a_radio(inbox, kind):
        medium, ground, ferry, _ = two_nodes()
        ground._inbox = inbox
        ground._deliver(Message(1, "ferry1", "user1", kind, None, 0.0))

    by_radio = await scenario(through_a_radio)
    by_inbox = await scenario(lambda inbox, kind: inbox.put_nowait(Message(1, "ferry1", "user1", kind, None, 0.0)))
    assert by_radio == by_inbox
    assert [(name, msg.kind) for name, msg in by_radio[:2]] == [("b", "m1"), ("c", "m2")]
    assert by_radio[2:] == [2, [True, False, False]]  # m3 and m4 wait for a reader
