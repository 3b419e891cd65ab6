"""Store-carry-forward bookkeeping: per-origin high-water marks against a brute-force re-simulation with
explicit packet sets over the contacts a real run produced; the dissemination metric against the
brute force; and the geometry helpers (route positions, separations, the first user)."""

from __future__ import annotations

import asyncio
from typing import ClassVar

import numpy as np
import pytest

import hail
from hail_algorithms.experiments.stigmergy.scenarios import point_at, scenario_config, square
from hail_algorithms.stigmergy import Stigmergy
from hail_algorithms.stigmergy.algorithm import first_user
from hail_algorithms.stigmergy.datastore import DeliveryLog, Store, generated_by
from hail_algorithms.stigmergy.metrics import (_dissemination_times_by_search, dissemination_times, route_position,
                                              separations, service_intervals)
from hail import registry


# -- the datastore's pieces -------------------------------------------------------------------


def test_generated_by_counts_packets_at_multiples_of_the_period():
    assert [generated_by(t, 1.0) for t in (0.0, 0.5, 0.999, 1.0, 1.5, 2.0, 150.0)] == [0, 0, 0, 1, 1, 2, 150]
    assert generated_by(0.3, 0.1) == 3  # 0.3 / 0.1 is 2.9999999999999996 in floating point
    assert generated_by(0.7, 0.1) == 7 and generated_by(0.69, 0.1) == 6
    assert generated_by(10.0, 2.5) == 4


def test_store_merge_takes_the_maximum_and_returns_the_old_marks():
    s = Store(3)
    assert s.hwm.tolist() == [0, 0, 0]
    old = s.merge(np.array([2, 0, 5]))
    assert old.tolist() == [0, 0, 0] and s.hwm.tolist() == [2, 0, 5]
    old = s.merge(np.array([1, 4, 5]))
    assert old.tolist() == [2, 0, 5] and s.hwm.tolist() == [2, 4, 5]
    old[0] = 99  # a copy, not a view
    assert s.hwm[0] == 2


def test_delivery_log_notes_only_rises():
    log = DeliveryLog()
    log.note(3.0, 1, np.array([0, 0, 0]), np.array([2, 0, 0]))
    log.note(5.0, 1, np.array([2, 0, 0]), np.array([2, 0, 0]))  # nothing new
    log.note(8.0, 1, np.array([2, 0, 0]), np.array([4, 0, 1]))
    log.note(9.0, 2, np.array([0, 0, 0]), np.array([4, 0, 0]))
    assert log.rows == [(3.0, 1, 0, 2), (8.0, 1, 0, 4), (8.0, 1, 2, 1), (9.0, 2, 0, 4)]
    arrivals = log.arrival_times(3)
    times, marks = arrivals[(1, 0)]
    assert times.tolist() == [3.0, 8.0] and marks.tolist() == [2, 4]
    assert set(arrivals) == {(1, 0), (1, 2), (2, 0)}


def test_delivery_log_merge_is_store_merge_then_note():
    """A visit's one-pass ``DeliveryLog.merge`` leaves the marks and the rows the general path leaves."""
    rng = np.random.default_rng(5)
    fast_store, slow_store = Store(5), Store(5)
    fast, slow = DeliveryLog(), DeliveryLog()
    for step in range(300):
        t_s, user = float(step), int(rng.integers(5))
        other = rng.integers(0, 40, 5) + step // 4  # marks that keep rising, not always
        theirs = other if step % 2 else [int(m) for m in other]  # numpy marks or plain ones
        fast.merge(t_s, user, fast_store, theirs)
        old = slow_store.merge(theirs)
        slow.note(t_s, user, old, slow_store.hwm)
        assert fast_store.hwm == slow_store.hwm and all(type(m) is int for m in fast_store.hwm)
    assert fast.rows == slow.rows and len(fast.rows) > 50
    assert all(type(r[3]) is int for r in fast.rows)


# -- dissemination on a hand-made log -------------------------------------------------------------


def test_dissemination_times_on_a_hand_made_log():
    # Three users, packets every 1 s. Origin 0: user 1 got packets 1..3 at t = 5 and 1..6 at t = 9;
    # user 2 got 1..2 at t = 7 and 1..6 at t = 12. So packets 1, 2 completed at 7; 3 at 12; 4..6 at 12.
    log = DeliveryLog()
    log.rows = [(5.0, 1, 0, 3), (7.0, 2, 0, 2), (9.0, 1, 0, 6), (12.0, 2, 0, 6),
                (20.0, 1, 2, 4)]  # origin 2 never reached user 0: no packet of it counts
    got = dissemination_times(log, 3, 1.0, 0.0, 100.0)
    assert sorted(got.tolist()) == sorted([7 - 1, 7 - 2, 12 - 3, 12 - 4, 12 - 5, 12 - 6])
    # The window selects by completion time, inclusive at both ends.
    assert sorted(dissemination_times(log, 3, 1.0, 7.0, 11.0).tolist()) == [5.0, 6.0]
    assert sorted(dissemination_times(log, 3, 1.0, 12.0, 12.0).tolist()) == [6.0, 7.0, 8.0, 9.0]
    assert len(dissemination_times(log, 3, 1.0, 12.5, 100.0)) == 0
    assert len(dissemination_times(DeliveryLog(), 3, 1.0, 0.0, 100.0)) == 0


def random_log(rng, users: int, visits: int, shuffled: bool = False) -> DeliveryLog:
    """A log as visits write it: marks of every origin spread from user to user, in time order."""
    stores = [Store(users) for _ in range(users)]
    log = DeliveryLog()
    for step in range(visits):
        t_s = float(step // 2) * 0.7  # two visits at some instants
        a, b = rng.choice(users, 2, replace=False)
        stores[a].hwm[a] = step + 1
        log.merge(t_s, int(b), stores[b], stores[a].hwm)
    if shuffled:
        rng.shuffle(log.rows)
    return log


@pytest.mark.parametrize("seed", range(6))
def test_dissemination_times_equal_the_search_bit_for_bit(seed):
    """The one-pass walk over a time-ordered log gives the search's array exactly; any other log
    is searched."""
    rng = np.random.default_rng(seed)
    users = int(rng.integers(2, 6))
    log = random_log(rng, users, 200)
    period = [1.0, 0.3, 2.5][seed % 3]
    end = log.rows[-1][0]
    for start_s, end_s in [(0.0, end), (end * 0.9, end), (10.0, 20.0), (end + 1, end + 2), (5.6, 5.6)]:
        fast = dissemination_times(log, users, period, start_s, end_s)
        slow = _dissemination_times_by_search(log, users, period, start_s, end_s)
        assert fast.dtype == slow.dtype and fast.shape == slow.shape and fast.tobytes() == slow.tobytes()
    assert len(dissemination_times(log, users, period, 0.0, end)) > 20
    fewer = users - 1  # rows of a user or origin beyond the ones asked about are ignored by both
    assert (dissemination_times(log, fewer, period, 0.0, end).tobytes()
            == _dissemination_times_by_search(log, fewer, period, 0.0, end).tobytes())
    shuffled = random_log(np.random.default_rng(seed), users, 200, shuffled=True)
    assert (dissemination_times(shuffled, users, period, 0.0, end).tobytes()
            == _dissemination_times_by_search(shuffled, users, period, 0.0, end).tobytes())


def test_dissemination_times_of_real_runs_equal_the_search(run_and_brute_force):
    _, algo, _ = run_and_brute_force
    n, period = len(algo.users), algo.params.packet_period_s
    for start, end in [(0.0, algo.duration_s), (0.9 * algo.duration_s, algo.duration_s), (90.0, 120.0)]:
        fast = dissemination_times(algo.log, n, period, start, end)
        assert fast.tobytes() == _dissemination_times_by_search(algo.log, n, period, start, end).tobytes()


# -- brute force over a real run's contacts ---------------------------------------------------------


class KeptStigmergy(Stigmergy):
    """Stigmergy that keeps its instances, so the test can read what the node programs recorded."""

    instances: ClassVar[list] = []

    def __init__(self, params):
        super().__init__(params)
        KeptStigmergy.instances.append(self)


@pytest.fixture(autouse=True, scope="module")
def _kept_stigmergy_registered():
    # registered for this module's tests only (conftest restores the registry after the module)
    registry.register(registry.ALGORITHMS, "test-bookkeeping-stigmergy", KeptStigmergy)

RUNS = [(1, 1, "ideal"), (1, 2, "ideal"), (2, 3, "ideal"), (2, 4, "ideal"), (2, 5, "emulation")]


def small_run(ferries: int, seed: int, profile: str, duration_s: float = 150.0, period_s: float = 1.0):
    data = scenario_config(polygon=square(6.0), ferries=ferries, s_min=0.1, s_max=0.5, decay_s=45.0,
                           duration_s=duration_s, seed=seed, profile=profile, contact_range_m=0.2,
                           packet_period_s=period_s)
    data["algorithm"]["name"] = "test-bookkeeping-stigmergy"
    KeptStigmergy.instances.clear()

    async def go():
        return await hail.run_async(hail.parse_config(data))

    result = hail.run_virtual(go())
    assert result.stopped_by == "duration", result.error
    (algo,) = KeptStigmergy.instances
    return result, algo


def brute_force(algo: Stigmergy, period_s: float):
    """Replay the run's contacts with explicit packet sets: user o generates packet (o, k) at k * period;
    at a contact, ferry and user both end with the union of their sets (plus the user's own packets so far).

    Returns the final sets and, per (user, packet), the first time the user held it."""
    n = len(algo.users)
    ferry_index = {f.agent.id: i for i, f in enumerate(algo.ferries)}
    events = [(t, u, j, ferry_index[fid]) for u, user in enumerate(algo.users)
              for j, (t, fid) in enumerate(user.visits)]
    events.sort()  # by time; ties at one user keep that user's own order
    user_sets = [set() for _ in range(n)]
    ferry_sets = [set() for _ in algo.ferries]
    first_held: dict[tuple[int, tuple[int, int]], float] = {}
    rows = []
    for t, u, _, f in events:
        k = 1
        while k * period_s <= t + 1e-9 * period_s:
            user_sets[u].add((u, k))
            k += 1
        before = {o: max((kk for oo, kk in user_sets[u] if oo == o), default=0) for o in range(n)}
        union = user_sets[u] | ferry_sets[f]
        for pkt in union - user_sets[u]:
            first_held[(u, pkt)] = t
        user_sets[u] = set(union)
        ferry_sets[f] = set(union)
        for o in range(n):
            after = max((kk for oo, kk in union if oo == o), default=0)
            if after > before[o]:
                rows.append((t, u, o, after))
    return user_sets, ferry_sets, first_held, rows


def marks_and_contiguity(sets, n: int) -> list[int]:
    marks = []
    for o in range(n):
        ks = sorted(k for oo, k in sets if oo == o)
        assert ks == list(range(1, len(ks) + 1)), f"origin {o}: not contiguous 1..k"
        marks.append(len(ks))
    return marks


@pytest.fixture(scope="module", params=RUNS, ids=[f"{f}ferry-seed{s}-{p}" for f, s, p in RUNS])
def run_and_brute_force(request):
    ferries, seed, profile = request.param
    result, algo = small_run(ferries, seed, profile)
    return result, algo, brute_force(algo, algo.params.packet_period_s)


def test_contacts_agree_between_users_and_ferries(run_and_brute_force):
    result, algo, _ = run_and_brute_force
    from_users = sorted((t, fid, u) for u, user in enumerate(algo.users) for t, fid in user.visits)
    from_ferries = sorted((t, f.agent.id, u) for f in algo.ferries for t, u, _ in f.contacts)
    assert len(from_users) == len(from_ferries)
    for a, b in zip(from_users, from_ferries):
        assert a[0] == pytest.approx(b[0], abs=1e-9) and a[1:] == b[1:]
    assert len(from_users) >= 8 and all(user.visits for user in algo.users)
    assert result.algorithm["contacts"] == len(from_ferries)


def test_high_water_marks_equal_brute_force_set_maxima(run_and_brute_force):
    _, algo, (user_sets, ferry_sets, _, _) = run_and_brute_force
    n = len(algo.users)
    for u, user in enumerate(algo.users):
        marks = marks_and_contiguity(user_sets[u], n)
        # A user's own mark is set at contacts (its count between contacts is computed from the clock).
        assert user.store.hwm.tolist() == marks, f"user {u}"
    for f, ferry in enumerate(algo.ferries):
        assert ferry.store.hwm.tolist() == marks_and_contiguity(ferry_sets[f], n), f"ferry {f}"
    # Not a trivial run: data moved between users.
    assert sum(user.store.hwm[o] > 0 for u, user in enumerate(algo.users) for o in range(n) if o != u) >= 3


def test_delivery_log_equals_brute_force_rises(run_and_brute_force):
    _, algo, (_, _, _, rows) = run_and_brute_force
    assert sorted(algo.log.rows) == sorted(rows)
    assert rows


def test_dissemination_times_equal_brute_force(run_and_brute_force):
    _, algo, (_, _, first_held, _) = run_and_brute_force
    n, period = len(algo.users), algo.params.packet_period_s
    generated = max(generated_by(algo.duration_s, period), 1)
    per_packet = []  # (completion time, dissemination time) of every packet every other user holds
    for o in range(n):
        for k in range(1, generated + 1):
            times = [first_held.get((u, (o, k))) for u in range(n) if u != o]
            if all(t is not None for t in times):
                per_packet.append((max(times), max(times) - k * period))
    assert per_packet, "no packet reached every user in this run"
    for start, end in [(0.0, algo.duration_s), (60.0, algo.duration_s), (90.0, 120.0)]:
        expected = sorted(d for done, d in per_packet if start <= done <= end)
        got = sorted(dissemination_times(algo.log, n, period, start, end).tolist())
        assert got == pytest.approx(expected, abs=1e-9), (start, end)
    assert all(d > 0 for _, d in per_packet)


def test_brute_force_with_a_fractional_packet_period():
    result, algo = small_run(2, 6, "ideal", duration_s=120.0, period_s=0.3)
    user_sets, ferry_sets, first_held, rows = brute_force(algo, 0.3)
    n = len(algo.users)
    for u, user in enumerate(algo.users):
        assert user.store.hwm.tolist() == marks_and_contiguity(user_sets[u], n)
    assert sorted(algo.log.rows) == sorted(rows)
    per_packet = []
    for o in range(n):
        for k in range(1, generated_by(algo.duration_s, 0.3) + 1):
            times = [first_held.get((u, (o, k))) for u in range(n) if u != o]
            if all(t is not None for t in times):
                per_packet.append(max(times) - k * 0.3)
    got = dissemination_times(algo.log, n, 0.3, 0.0, algo.duration_s)
    assert sorted(got.tolist()) == pytest.approx(sorted(per_packet), abs=1e-9) and per_packet


# -- geometry helpers ------------------------------------------------------------------------------

SQ = square(6.0)  # (0,0) -> (6,0) -> (6,6) -> (0,6)


@pytest.mark.parametrize("next_user, xy, arc", [
    (1, (2.0, 0.0), 2.0), (2, (6.0, 3.5), 9.5), (3, (1.0, 6.0), 17.0), (0, (0.0, 3.0), 21.0),
    (1, (0.0, 0.0), 0.0),  # at user 0, heading on to user 1
    (1, (6.0, 0.0), 6.0),  # arrived at user 1, before moving on
    (2, (6.0, 0.0), 6.0),  # at user 1, heading to user 2: the same place
    (0, (0.0, 0.0), 24.0),  # arrived at user 0 at the end of a lap: 24 == 0 around the route
    (1, (7.0, 0.0), 6.0),  # beyond the vertex (within arrival tolerance): clamped to the edge's end
])
def test_route_position(next_user, xy, arc):
    assert route_position(SQ, next_user, xy) == pytest.approx(arc)


def test_route_position_inverts_point_at():
    tri = [(0.0, 0.0), (3.0, 0.0), (0.0, 4.0)]
    for arc in np.linspace(0.01, 11.99, 37):
        xy = point_at(tri, arc)
        heading = first_user(tri, xy)
        assert route_position(tri, heading, xy) == pytest.approx(arc, abs=1e-9)


@pytest.mark.parametrize("positions, gaps", [
    ([0.0, 12.0], [12.0, 12.0]),
    ([23.0, 1.0], [2.0, 22.0]),
    ([24.0, 12.0], [12.0, 12.0]),  # 24 is 0 around the route
    ([3.0, 11.0, 19.0], [8.0, 8.0, 8.0]),
    ([5.0, 5.0], [0.0, 24.0]),  # together: one gap is nothing, the other the whole route
    ([6.0], []),
])
def test_separations(positions, gaps):
    got = separations(SQ, positions)
    assert sorted(got) == pytest.approx(sorted(gaps))
    if len(positions) >= 2:
        assert sum(got) == pytest.approx(24.0)


@pytest.mark.parametrize("xy, user", [
    ((2.0, 0.0), 1), ((6.0, 3.0), 2), ((3.0, 6.0), 3), ((0.0, 2.0), 0),
    ((3.0, -1.0), 1),  # off the route: the nearest edge
    ((3.0, 5.0), 3),  # inside, nearest the top edge
    ((6.0, 0.0), 1),  # exactly at user 1's vertex: that user (the edge ending there)
    ((0.0, 0.0), 0), ((6.0, 6.0), 2), ((0.0, 6.0), 3),
])
def test_first_user(xy, user):
    assert first_user(SQ, xy) == user


def test_first_user_in_the_examples_traversal_order():
    # examples/stigmergy.yaml: users (0,0) -> (0,6) -> (6,6) -> (6,0), i.e. clockwise.
    route = [(0.0, 0.0), (0.0, 6.0), (6.0, 6.0), (6.0, 0.0)]
    assert first_user(route, (0.0, 1.0)) == 1  # ferry1's start: on the edge user1 -> user2
    assert first_user(route, (6.0, 4.0)) == 3  # ferry2's start: on the edge user3 -> user4


def test_service_intervals():
    visits = [(10.0, "a"), (40.0, "b"), (71.5, "a")]
    assert service_intervals(visits) == [(40.0, 30.0), (71.5, 31.5)]
    assert service_intervals(visits[:1]) == [] and service_intervals([]) == []


# -- one visit, once: the exchange over a lossy link ---------------------------------------------------


class ScriptedLink:
    """A link model that hears or not as scripted, transmission by transmission (then always hears)."""

    def __init__(self, script):
        self.script = list(script)
        self.calls = 0

    def hears(self, a, b, rng) -> bool:
        self.calls += 1
        return self.script.pop(0) if self.script else True


def exchange_setup(script, association_delay_s=0.0, **params):
    from hail_algorithms.stigmergy import StigmergyParams
    from hail_algorithms.stigmergy.nodes import Ferry, UserNode
    from hail.comms import InProcessMedium

    link = ScriptedLink(script)
    medium = InProcessMedium(link, association_delay_s=association_delay_s)
    user_radio = medium.attach("user1", lambda: (0.0, 0.0, 0.0), ground=True)
    ferry_radio = medium.attach("ferry1", lambda: (0.0, 0.0, 2.0))
    p = StigmergyParams(s_min=0.1, s_max=0.5, decay_s=45.0, **params)
    user = UserNode(0, 2, p.decay_s, p.packet_period_s, DeliveryLog())
    ferry = Ferry(None, ferry_radio, [("user1", (0.0, 0.0)), ("user2", (6.0, 0.0))], 0, 0.3, p, None, 0.2)
    ferry.store.hwm[:] = [0, 7]
    task = asyncio.ensure_future(user.run(user_radio))
    return link, user, ferry, task


async def test_a_lost_reply_is_retried_and_the_user_visited_once():
    link, user, ferry, task = exchange_setup([True, False])  # the request gets through, the reply does not
    await hail.clock.sleep(10.0)
    reply = await ferry.exchange("user1")
    assert hail.clock.now() == 11.0  # one attempt timed out (exchange_retry_s), the retry answered at once
    assert link.calls == 4
    assert user.visits == [(10.0, "ferry1")]  # the retry did not count as a second visit
    assert reply.payload["pheromone"] == 0.0  # what the visit read, not the fresh trail it left
    assert reply.payload["marks"].tolist() == [10, 7]  # the user's data as of the visit
    assert user.store.hwm.tolist() == [10, 7]
    # The next visit of the same ferry is a new one.
    ferry.contacts.append((11.0, 0, 0.0))
    await hail.clock.sleep(9.0)
    reply = await ferry.exchange("user1")
    assert user.visits == [(10.0, "ferry1"), (20.0, "ferry1")]
    assert reply.payload["pheromone"] == pytest.approx(1 - 10.0 / 45.0)
    task.cancel()


async def test_an_unheard_request_is_retried_after_the_retry_interval():
    link, user, ferry, task = exchange_setup([False, False], exchange_retry_s=0.5)
    reply = await ferry.exchange("user1")
    assert hail.clock.now() == 1.0 and user.visits == [(1.0, "ferry1")]
    assert reply.payload["pheromone"] == 0.0
    task.cancel()


async def test_the_association_delay_is_not_mistaken_for_a_loss():
    link, user, ferry, task = exchange_setup([], association_delay_s=2.5)
    await ferry.exchange("user1")
    assert hail.clock.now() == 2.5 and link.calls == 2 and user.visits == [(2.5, "ferry1")]
    # A lost reply with the delay: the retry waits the delay again, the user answers from its cache.
    ferry.contacts.append((2.5, 0, 0.0))
    link.script = [True, False]
    await ferry.exchange("user1")
    assert hail.clock.now() == pytest.approx(2.5 + 3.5 + 2.5)
    assert user.visits == [(2.5, "ferry1"), (5.0, "ferry1")]
    task.cancel()


async def test_a_dead_link_still_fails_within_the_exchange_timeout():
    link, user, ferry, task = exchange_setup([False] * 1000, exchange_timeout_s=5.0)
    with pytest.raises(hail.LinkError, match="out of radio range"):
        await ferry.exchange("user1")
    assert 4.0 <= hail.clock.now() <= 5.0 and user.visits == []
    task.cancel()
    # Heard but never answered (no user program): each attempt times out, up to the timeout exactly.
    link2, user2, ferry2, task2 = exchange_setup([], exchange_timeout_s=5.0)
    task2.cancel()
    await asyncio.sleep(0)
    t0 = hail.clock.now()
    with pytest.raises(hail.LinkError, match="no reply"):
        await ferry2.exchange("user1")
    assert hail.clock.now() - t0 == pytest.approx(5.0)
