"""The autonomy gate, property-tested against a reference model, and its semantics.

The property test drives one mock-driven vehicle through random sequences of
operator switches, readiness changes (link loss and staleness, landing, position
unknown), vehicle scripting and algorithm commands with good and bad arguments,
and checks after every step that:

- every algorithm command has the outcome the reference model predicts (accepted,
  or refused with the reason the documented precedence gives);
- the MockDriver saw exactly the commands the model says reach it: nothing from
  the algorithm path unless autonomy was on, the vehicle ready, the arguments valid
  and within bounds (the only other calls are the holds the gate and the fence
  guard send, and those are counted too);
- the vehicle's Autonomy Mode is what the model says.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass, field

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hail import (
    Bounds,
    CommandCancelled,
    CommandRejected,
    Geofence,
    Limits,
    Reason,
    Vec3,
    Vehicle,
    clock,
    run_virtual,
)
from hail.testing import MockDriver
from hail.commands import MAX_COORD_M

SQUARE = ((-50.0, -50.0), (50.0, -50.0), (50.0, 50.0), (-50.0, 50.0))
BOUNDS = Bounds(Limits(max_speed_m_s=5), Geofence(SQUARE, 0, 30))
MAX_AGE_S = 1.0
PERIOD_S = 0.5  # the mock's default telemetry period
SYNC_S = 0.6  # longer than a telemetry period: a fresh sample has certainly arrived
FRESH_DROP_S = 0.45  # link down this long or less: the last sample is < MAX_AGE_S old
STALE_DROP_S = 1.5  # link down this long or more: the last sample is > MAX_AGE_S old

OK, INVALID, SPEED, FENCE = "ok", "invalid", "speed", "fence"


# -- argument strategies: each draws (value, class, normalised value) ----------------------------

def _tagged(strategy, cls, norm=lambda v: v):
    return strategy.map(lambda v: (v, cls, norm(v)))


bad_number = st.sampled_from([math.nan, math.inf, -math.inf, "1", None, True, False, [1.0], (), 10**400,
                              -10**400, b"1", 1j])
inside_xy = st.floats(-45, 45) | st.integers(-45, 45)
inside_z = st.floats(1, 29) | st.integers(1, 29)
far = st.floats(55, 1e300) | st.just(1e300) | st.integers(55, 10**6)
sign = st.sampled_from([1, -1])


@st.composite
def vec_container(draw, comps):
    """The same three components as a tuple, a list or (when they are all numbers) a Vec3."""
    kind = draw(st.sampled_from(["tuple", "list", "vec3"]))
    if kind == "list":
        return list(comps)
    if kind == "vec3" and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in comps):
        return Vec3(*comps)
    return tuple(comps)


@st.composite
def point_inside(draw):
    comps = (draw(inside_xy), draw(inside_xy), draw(inside_z))
    return draw(vec_container(comps)), OK, Vec3(*map(float, comps))


@st.composite
def point_outside(draw):
    comps = [draw(inside_xy), draw(inside_xy), draw(inside_z)]
    axis = draw(st.sampled_from([0, 1, 2, 2]))
    if axis == 2 and draw(st.booleans()):
        comps[2] = -draw(st.floats(5, 1e300))  # below the band
    else:
        comps[axis] = draw(sign) * draw(far) if axis < 2 else draw(st.floats(35, 1e300) | st.integers(35, 10**6))
    # beyond the SDK's hard bound on coordinates it is not a place at all (INVALID), fence or not
    cls = INVALID if any(abs(c) > MAX_COORD_M for c in comps) else FENCE
    return draw(vec_container(tuple(comps))), cls, Vec3(*map(float, comps))


@st.composite
def vector_invalid(draw):
    choice = draw(st.integers(0, 3))
    if choice == 0:  # one bad component
        comps = [draw(inside_xy), draw(inside_xy), draw(inside_z)]
        comps[draw(st.integers(0, 2))] = draw(bad_number)
        return draw(vec_container(tuple(comps))), INVALID, None
    if choice == 1:  # wrong length
        n = draw(st.sampled_from([0, 1, 2, 4, 5]))
        return draw(st.sampled_from([list, tuple]))([1.0] * n), INVALID, None
    if choice == 2:  # not a vector at all
        return draw(st.sampled_from(["abc", "1,2,3", None, 3.0, 7, True, b"xyz", object()])), INVALID, None
    return {"x": 1, "y": 2}, INVALID, None  # a mapping of the wrong size


points = st.one_of(point_inside(), point_inside(), point_inside(), point_outside(), vector_invalid())

speed_ok = _tagged(st.floats(0.01, 5.0) | st.integers(1, 5), OK, float) | st.just((None, OK, 5.0))
speed_above = _tagged(st.floats(5.0, 1e300, exclude_min=True) | st.just(1e300) | st.integers(6, 10**9), SPEED, float)
speed_invalid = _tagged(bad_number.filter(lambda v: v is not None) |  # None means the limit: valid
                         st.sampled_from([0, 0.0, -0.0, -1, -5.0]) | st.floats(max_value=-1e-9),
                        INVALID, lambda v: None)
speeds = st.one_of(speed_ok, speed_ok, speed_ok, speed_above, speed_invalid)


@st.composite
def velocity_ok(draw):
    comps = tuple(draw(st.floats(-2.8, 2.8) | st.integers(-2, 2)) for _ in range(3))  # norm < 5
    return draw(vec_container(comps)), OK, Vec3(*map(float, comps))


@st.composite
def velocity_above(draw):
    comps = [draw(st.floats(-2.8, 2.8)) for _ in range(3)]
    comps[draw(st.integers(0, 2))] = draw(sign) * draw(st.floats(5.01, 1e300) | st.integers(6, 10**6))
    return draw(vec_container(tuple(comps))), SPEED, Vec3(*map(float, comps))


velocities = st.one_of(velocity_ok(), velocity_ok(), velocity_ok(), velocity_above(), vector_invalid())

altitudes = st.one_of(
    _tagged(st.floats(0.5, 30) | st.integers(1, 30), OK, float),
    (st.floats(30, 1e300, exclude_min=True) | st.integers(31, 10**6)).map(
        lambda v: (v, INVALID if v > MAX_COORD_M else FENCE, float(v))),
    _tagged(bad_number | st.sampled_from([0, 0.0, -1, -10.0]), INVALID, lambda v: None),
)

REJECTABLE = ["goto", "set_velocity", "hold", "land"]

_goto = st.tuples(st.just("agent"), st.just("goto"), points, speeds)
_velocity = st.tuples(st.just("agent"), st.just("set_velocity"), velocities)
agent_commands = st.one_of(
    _goto, _goto, _goto, _velocity, _velocity,
    st.tuples(st.just("agent"), st.just("takeoff"), altitudes),
    st.tuples(st.just("agent"), st.just("hold")),
    st.tuples(st.just("agent"), st.just("land")),
)
other_steps = st.one_of(
    st.tuples(st.just("auto"), st.booleans()),
    st.just(("drop",)),
    st.just(("restore",)),
    st.tuples(st.just("advance"), st.sampled_from([0.1, 0.3, 1.5])),
    st.tuples(st.just("position_known"), st.booleans()),
    st.tuples(st.just("reject"), st.sampled_from(REJECTABLE), st.none() | st.sampled_from(["busy", "no way"])),
    st.tuples(st.just("reject"), st.sampled_from(REJECTABLE), st.sampled_from(["busy", "no way"])),
    st.just(("op_land",)),
    st.just(("op_recover",)),
    st.just(("op_hold",)),
)
# Mostly algorithm commands, and the operator switching autonomy back on often, so that
# sequences spend much of their time with the gate open.
operations = st.one_of(agent_commands, agent_commands, agent_commands, agent_commands, agent_commands,
                       st.just(("auto", True)), st.just(("ready_up",)), st.just(("ready_up",)), other_steps,
                       other_steps)

CAPABILITY = {"goto": "goto", "set_velocity": "velocity", "takeoff": "takeoff", "hold": "hold", "land": "land"}


# -- the reference model -------------------------------------------------------------------------

@dataclass
class Model:
    unsupported: frozenset
    autonomy: bool = False
    link_up: bool = True
    since_drop_s: float = 0.0
    stale: bool = False  # the vehicle's view: last sample older than MAX_AGE_S
    position_known: bool = True  # the truth (the mock's option)
    position_known_seen: bool = True  # what the vehicle last heard
    airborne: bool = True  # armed and in the air (changed only by atomic steps)
    reject: dict = field(default_factory=dict)

    def readiness(self) -> Reason | None:
        if self.stale:
            return Reason.LINK_LOST
        if not self.position_known_seen or not self.airborne:
            return Reason.NOT_READY
        return None

    def gate_check(self) -> list[Reason]:
        """Reasons the gate gives, in order (empty: it lets the command through)."""
        if not self.autonomy:
            return [Reason.NOT_AUTONOMOUS]
        r = self.readiness()
        return [r] if r else []

    def at_vehicle(self, command: str) -> tuple[Reason | None, str]:
        """What the mock answers a command that reached it: link, then scripted refusal."""
        if not self.link_up:
            return Reason.LINK_LOST, ""
        if command in self.reject:
            return Reason.VEHICLE_REJECTED, self.reject[command]
        return None, ""


@dataclass
class Expect:
    reason: Reason | None  # None: accepted
    calls: list  # (command, args or None) expected to reach the mock
    holds: int = 0  # extra holds (gate closing)
    detail: str = ""


def expect_agent(m: Model, kind: str, args: tuple) -> Expect:
    gate = m.gate_check()
    if gate:
        return Expect(gate[0], [])
    if kind == "goto":
        (_, pcls, target), (_, scls, speed) = args
        classes = (pcls, scls)
        if INVALID in classes:
            return Expect(Reason.INVALID, [])
        if CAPABILITY[kind] in m.unsupported:
            return Expect(Reason.UNSUPPORTED, [])
        if SPEED in classes:
            return Expect(Reason.SPEED_LIMIT, [])
        if FENCE in classes:
            return Expect(Reason.OUT_OF_BOUNDS, [])
        call_args = (target, speed)
    elif kind in ("set_velocity", "takeoff"):
        (_, cls, norm), = args
        if cls == INVALID:
            return Expect(Reason.INVALID, [])
        if CAPABILITY[kind] in m.unsupported:
            return Expect(Reason.UNSUPPORTED, [])
        if cls == SPEED:
            return Expect(Reason.SPEED_LIMIT, [])
        if cls == FENCE:
            return Expect(Reason.OUT_OF_BOUNDS, [])
        call_args = (norm,)
    else:  # hold, land: nothing to validate
        if CAPABILITY[kind] in m.unsupported:
            return Expect(Reason.UNSUPPORTED, [])
        call_args = ()
    reason, detail = m.at_vehicle(kind)
    return Expect(reason, [(kind, call_args)], detail=detail)


# -- running one sequence ----------------------------------------------------------------------------

class Harness:
    def __init__(self, unsupported: frozenset):
        self.mock = MockDriver.create("p1", unsupported=sorted(unsupported))
        self.events: list[dict] = []
        # no readiness hold-off: the reference model closes the gate on the first bad sample
        self.vehicle = Vehicle(self.mock, bounds=BOUNDS, max_telemetry_age_s=MAX_AGE_S, on_event=self._on_event,
                               readiness_hold_off_s=0.0)
        self.model = Model(unsupported)
        self.outcomes: list[Reason | None] = []  # every step's outcome (None: accepted or no command)

    def _on_event(self, kind: str, record: dict) -> None:
        if kind == "event":
            self.events.append(record)

    async def start(self) -> None:
        v = self.vehicle
        await v.connect()
        await v.arm()
        await v.takeoff(10.0)
        await v.wait_until(lambda s: s.position.z >= 10.0 - 1e-9, 30)
        assert v.ready and not v.autonomy

    async def _flush(self) -> None:
        for _ in range(10):  # let spawned holds and zero-delay guard timers run (no time passes)
            await asyncio.sleep(0)

    def _close_gate_if_unready(self) -> int:
        """The vehicle closes the gate the moment it notices readiness is gone: one hold."""
        m = self.model
        if m.autonomy and m.readiness() is not None:
            m.autonomy = False
            return 1
        return 0

    async def step(self, op: tuple) -> None:
        m, v, mock = self.model, self.vehicle, self.mock
        n_calls, n_events = len(mock.calls), len(self.events)
        t_start = clock.now()
        outcome: Reason | None | str = None  # what actually happened
        detail = ""
        exp = Expect(None, [])

        async def attempt(coro):
            nonlocal outcome, detail
            try:
                await coro
            except CommandCancelled as exc:  # never expected here: nothing is left pending
                raise AssertionError(f"unexpected cancellation: {exc}") from exc
            except CommandRejected as exc:
                outcome, detail = exc.reason, exc.detail
                return False
            outcome = None
            return True

        kind = op[0]
        if kind == "auto":
            on = op[1]
            if on:
                r = m.readiness()
                exp = Expect(r, [])
                await attempt(_sync(lambda: v.set_autonomy(True)))
                if r is None:
                    m.autonomy = True
            else:
                exp = Expect(None, [], holds=1 if m.autonomy else 0)
                v.set_autonomy(False)
                m.autonomy = False
        elif kind == "drop":
            if m.link_up:
                mock.drop_link()
                m.link_up, m.since_drop_s = False, 0.0
        elif kind == "restore":
            if not m.link_up:
                mock.restore_link()
                await clock.sleep(SYNC_S)
                m.link_up, m.stale, m.position_known_seen = True, False, m.position_known
                exp.holds += self._close_gate_if_unready()
        elif kind == "advance":
            dt = op[1]
            if m.link_up:
                await clock.sleep(dt)
            elif m.since_drop_s + dt <= FRESH_DROP_S:
                await clock.sleep(dt)
                m.since_drop_s += dt
            else:
                dt = max(dt, STALE_DROP_S - m.since_drop_s)
                await clock.sleep(dt)
                m.since_drop_s += dt
                m.stale = True
                exp.holds += self._close_gate_if_unready()
        elif kind == "position_known":
            mock.options.position_known = op[1]
            m.position_known = op[1]
            if m.link_up:
                await clock.sleep(SYNC_S)
                m.position_known_seen = op[1]
                exp.holds += self._close_gate_if_unready()
        elif kind == "reject":
            _, command, text = op
            if text is None:
                mock.reject.pop(command, None)
                m.reject.pop(command, None)
            else:
                mock.reject[command] = m.reject[command] = text
        elif kind == "agent":
            command, args = op[1], op[2:]
            exp = expect_agent(m, command, args)
            agent = v.agent
            if command == "goto":
                coro = agent.goto(args[0][0], args[1][0])
            elif command == "set_velocity":
                coro = agent.set_velocity(args[0][0])
            elif command == "takeoff":
                coro = agent.takeoff(args[0][0])
            elif command == "hold":
                coro = agent.hold()
            else:
                coro = agent.land()
            accepted = await attempt(coro)
            if accepted and command == "land":
                await v.wait_until(lambda s: not s.in_air, 60)
                m.airborne = False
                exp.holds += self._close_gate_if_unready()
        elif kind == "op_land":
            if "land" in m.unsupported:
                exp = Expect(Reason.UNSUPPORTED, [])
            else:
                took_over = m.autonomy
                m.autonomy = False
                reason, text = m.at_vehicle("land")
                exp = Expect(reason, [("land", ())], holds=1 if (reason and took_over) else 0, detail=text)
            if await attempt(v.land()):
                await v.wait_until(lambda s: not s.in_air, 60)
                m.airborne = False
        elif kind == "op_hold":
            took_over = m.autonomy
            m.autonomy = False
            reason, text = m.at_vehicle("hold")
            exp = Expect(reason, [("hold", ())], holds=1 if (reason and took_over) else 0, detail=text)
            await attempt(v.hold())
        elif kind == "op_recover":
            if not m.link_up:
                exp = Expect(Reason.LINK_LOST, [("arm", ())])
                await attempt(v.arm())
            else:
                m.autonomy = False  # the takeoff takes over
                exp = Expect(None, [("arm", ()), ("takeoff", (10.0,))])
                if await attempt(v.arm()) and await attempt(v.takeoff(10.0)):
                    # at altitude, as at the start: a descent commanded next must not reach the ground
                    await v.wait_until(lambda s: s.position.z >= 10.0 - 1e-6, 30.0)
                    await clock.sleep(SYNC_S)
                    m.airborne = True
                    m.position_known_seen = m.position_known
        else:  # pragma: no cover
            raise AssertionError(op)

        await self._flush()
        self.outcomes.append(outcome)
        self._check(op, exp, outcome, detail, n_calls, n_events, t_start)

    def _check(self, op, exp: Expect, outcome, detail, n_calls, n_events, t_start) -> None:
        m, v = self.model, self.vehicle
        where = f"step {op!r} at t={t_start:.2f} (model {m})"
        assert outcome == exp.reason, f"{where}: outcome {outcome} (detail {detail!r}), expected {exp.reason}"
        if exp.reason is Reason.VEHICLE_REJECTED:
            assert exp.detail and exp.detail in detail, f"{where}: detail {detail!r} lacks {exp.detail!r}"
        new = self.mock.calls[n_calls:]
        got = [(c.command, c.args) for c in new if c.command != "hold"]
        want = [(name, args) for name, args in exp.calls if name != "hold"]
        assert got == want, f"{where}: driver saw {got}, expected {want}"
        guard_holds = sum(1 for e in self.events[n_events:] if e["event"] == "fence_guard_hold")
        want_holds = sum(1 for name, _ in exp.calls if name == "hold") + exp.holds + guard_holds
        holds = sum(1 for c in new if c.command == "hold")
        assert holds == want_holds, f"{where}: driver saw {holds} holds, expected {want_holds}"
        assert v.autonomy == m.autonomy, f"{where}: vehicle autonomy {v.autonomy}, model {m.autonomy}"


async def _sync(fn):
    fn()


async def run_sequence(unsupported: frozenset, ops: list) -> Harness:
    h = Harness(unsupported)
    await h.start()
    try:
        for op in ops:
            if op == ("ready_up",):  # whatever it takes to get the gate open again
                m = h.model
                steps = [("restore",), ("position_known", True)]
                steps += [] if m.airborne and m.link_up else [("op_recover",)]
                for sub in steps + [("auto", True)]:
                    await h.step(sub)
            else:
                await h.step(op)
    finally:
        await h.vehicle.close()
    return h


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    unsupported=st.just(frozenset()) | st.frozensets(st.sampled_from(["goto", "velocity", "land"]), max_size=2),
    autonomy_first=st.sampled_from([True, True, True, False]),
    ops=st.lists(operations, min_size=8, max_size=40),
)
def test_gate_matches_reference_model(unsupported, autonomy_first, ops):
    run_virtual(run_sequence(unsupported, [("auto", True)] + ops if autonomy_first else ops))


@settings(max_examples=60, deadline=None)
@given(ops=st.lists(st.tuples(st.just("agent"), st.just("goto"), points, speeds)
                    | st.tuples(st.just("agent"), st.just("set_velocity"), velocities)
                    | st.tuples(st.just("agent"), st.just("takeoff"), altitudes), min_size=1, max_size=15))
def test_nothing_reaches_the_driver_with_autonomy_off(ops):
    """With the gate closed every algorithm command, however malformed, is NOT_AUTONOMOUS."""

    async def main():
        h = await run_sequence(frozenset(), ops)
        assert [c.command for c in h.mock.calls] == ["arm", "takeoff"]
        assert h.vehicle.counts["rejected"] == len(ops)

    run_virtual(main())


def test_reference_model_covers_every_reason():
    """Sanity check on the model itself: hand-built sequences hit every refusal once."""
    async def main():
        h = Harness(frozenset({"velocity"}))
        await h.start()
        inside = ((10.0, 0.0, 10.0), OK, Vec3(10, 0, 10))
        ok_speed = (2.0, OK, 2.0)
        script = [
            ("agent", "goto", inside, ok_speed),  # NOT_AUTONOMOUS
            ("auto", True),
            ("agent", "goto", ((math.nan, 0, 10), INVALID, None), ok_speed),  # INVALID
            ("agent", "set_velocity", ((1.0, 0.0, 0.0), OK, Vec3(1, 0, 0))),  # UNSUPPORTED
            ("agent", "goto", inside, (6.0, SPEED, 6.0)),  # SPEED_LIMIT
            ("agent", "goto", ((60.0, 0.0, 10.0), FENCE, Vec3(60, 0, 10)), ok_speed),  # OUT_OF_BOUNDS
            ("reject", "goto", "busy"),
            ("agent", "goto", inside, ok_speed),  # VEHICLE_REJECTED
            ("reject", "goto", None),
            ("agent", "goto", inside, ok_speed),  # accepted
            ("drop",),
            ("agent", "hold"),  # link down, telemetry still fresh: LINK_LOST from the driver
            ("advance", 1.5),  # stale: the gate closes
            ("restore",),
            ("position_known", False),
            ("auto", True),  # NOT_READY
            ("position_known", True),
            ("auto", True),
            ("drop",),
            ("advance", 1.5),
            ("auto", True),  # LINK_LOST
        ]
        for op in script:
            await h.step(op)
        await h.vehicle.close()
        return h

    h = run_virtual(main())
    assert set(h.outcomes) - {None} == {Reason.NOT_AUTONOMOUS, Reason.INVALID, Reason.UNSUPPORTED, Reason.SPEED_LIMIT,
                    Reason.OUT_OF_BOUNDS, Reason.VEHICLE_REJECTED, Reason.LINK_LOST, Reason.NOT_READY}
    assert [c.command for c in h.mock.calls].count("goto") == 2  # the rejected one and the accepted one


@settings(max_examples=60, deadline=None)
@given(command=st.sampled_from(REJECTABLE), text=st.text(min_size=1, max_size=40))
def test_vehicle_refusal_keeps_the_vehicles_words(command, text):
    """A scripted refusal reaches the algorithm as VEHICLE_REJECTED with the vehicle's own text."""

    async def main():
        h = Harness(frozenset())
        await h.start()
        h.mock.reject[command] = text
        h.vehicle.set_autonomy(True)
        call = {"goto": lambda a: a.goto((5, 5, 10), 2), "set_velocity": lambda a: a.set_velocity((1, 0, 0)),
                "hold": lambda a: a.hold(), "land": lambda a: a.land()}[command]
        with pytest.raises(CommandRejected) as info:
            await call(h.vehicle.agent)
        assert info.value.reason is Reason.VEHICLE_REJECTED
        assert text in info.value.detail
        assert h.mock.calls[-1].command == command  # it did reach the vehicle
        assert h.vehicle.autonomy  # a refusal does not close the gate
        await h.vehicle.close()

    run_virtual(main())


# -- gate semantics ------------------------------------------------------------------------------------

def make_vehicle(**options) -> tuple[MockDriver, Vehicle, list]:
    mock = MockDriver.create("g1", **options)
    events: list = []
    vehicle = Vehicle(mock, bounds=BOUNDS, max_telemetry_age_s=MAX_AGE_S,
                      on_event=lambda kind, rec: events.append((clock.now(), kind, rec)))
    return mock, vehicle, events


async def fly(vehicle: Vehicle, altitude_m: float = 10.0) -> None:
    await vehicle.connect()
    await vehicle.arm()
    await vehicle.takeoff(altitude_m)
    await vehicle.wait_until(lambda s: s.position.z >= altitude_m - 1e-9, 60)


def names(mock: MockDriver) -> list[str]:
    return [c.command for c in mock.calls]


async def test_switching_autonomy_off_cancels_an_in_flight_command_and_holds():
    mock, v, _ = make_vehicle(lag_s=2.0)
    await fly(v)
    v.set_autonomy(True)
    start = v.state.position
    task = asyncio.ensure_future(v.agent.goto((30, 0, 10), 3))
    await clock.sleep(0.5)  # the goto reached the vehicle, which has not acknowledged it yet
    assert names(mock)[-1] == "goto" and not task.done()
    v.set_autonomy(False)
    with pytest.raises(CommandCancelled) as info:
        await task
    assert info.value.reason is Reason.CANCELLED
    assert info.value.cause is Reason.NOT_AUTONOMOUS
    assert info.value.command == "goto"
    await clock.sleep(5)
    assert names(mock)[-2:] == ["goto", "hold"]
    assert mock.calls[-1].time_s == pytest.approx(mock.calls[-2].time_s + 0.5)
    s = v.state
    assert s.mode == "HOLD" and s.position.dist(start) < 1e-9  # the cancelled goto never took effect
    assert not s.autonomy
    await v.close()


async def test_switching_autonomy_off_cancels_a_pending_arrival_wait():
    mock, v, _ = make_vehicle()
    await fly(v)
    v.set_autonomy(True)
    cmd = await v.agent.goto((40, 0, 10), 2)  # 20 s away
    wait = asyncio.ensure_future(cmd.arrived(timeout_s=60))
    await clock.sleep(5)
    v.set_autonomy(False)
    with pytest.raises(CommandCancelled) as info:
        await wait
    assert info.value.cause is Reason.NOT_AUTONOMOUS and info.value.command == "arrived"
    assert clock.now() == pytest.approx(10.0)  # cancelled at once, not at arrival or timeout
    await clock.sleep(10)
    assert names(mock)[-2:] == ["goto", "hold"]
    x = v.state.position.x
    assert 9 <= x <= 11  # stopped where it was (10 m along), far from the target
    await clock.sleep(10)
    assert v.state.position.x == x
    await v.close()


async def test_losing_the_link_cancels_an_in_flight_command_with_link_lost():
    mock, v, events = make_vehicle(lag_s=3.0)
    await fly(v)
    v.set_autonomy(True)
    task = asyncio.ensure_future(v.agent.goto((30, 0, 10), 3))
    await clock.sleep(0.1)
    mock.drop_link()
    t_drop = clock.now()
    with pytest.raises(CommandCancelled) as info:
        await task
    assert info.value.cause is Reason.LINK_LOST
    # Cancelled once the last sample got older than the limit (samples come every 0.5 s).
    assert t_drop + MAX_AGE_S - PERIOD_S < clock.now() <= t_drop + MAX_AGE_S + 0.01
    assert not v.autonomy and not v.ready and v.readiness()[0] is Reason.LINK_LOST
    await clock.sleep(5)
    assert names(mock)[-2:] == ["goto", "hold"]  # the hold was tried (and failed: the link is down)
    assert any(rec["event"] == "hold_failed" for _, kind, rec in events if kind == "event")
    await v.close()


async def test_stale_telemetry_cancels_an_arrival_wait_with_link_lost():
    mock, v, _ = make_vehicle(drop_link_at_s=12.0)
    await fly(v)
    v.set_autonomy(True)
    cmd = await v.agent.goto((40, 0, 10), 2)
    with pytest.raises(CommandCancelled) as info:
        await cmd.arrived(timeout_s=60)
    assert info.value.cause is Reason.LINK_LOST
    assert 12.0 + MAX_AGE_S - PERIOD_S < clock.now() <= 12.0 + MAX_AGE_S + 0.01
    assert "telemetry" in info.value.detail
    assert names(mock)[-2:] == ["goto", "hold"]
    await v.close()


async def test_after_the_gate_closed_itself_a_refusal_names_the_cause():
    mock, v, _ = make_vehicle(drop_link_at_s=12.0)
    await fly(v)
    v.set_autonomy(True)
    await clock.sleep(20)  # the link went at 12 s: the gate closed on stale telemetry
    with pytest.raises(CommandRejected) as info:
        await v.agent.goto((10, 0, 10), 2)
    assert info.value.reason is Reason.NOT_AUTONOMOUS
    assert info.value.detail.startswith("Autonomy Mode is off (LINK_LOST: telemetry ")
    v.set_autonomy(False)  # already off: the cause stays
    with pytest.raises(CommandRejected) as info:
        await v.agent.hold()
    assert "LINK_LOST" in info.value.detail
    await v.close()


async def test_position_lost_cancels_an_arrival_wait_with_not_ready():
    mock, v, _ = make_vehicle()
    await fly(v)
    v.set_autonomy(True)
    cmd = await v.agent.goto((40, 0, 10), 2)
    wait = asyncio.ensure_future(cmd.arrived())
    await clock.sleep(3)
    mock.options.position_known = False
    with pytest.raises(CommandCancelled) as info:
        await wait
    assert info.value.cause is Reason.NOT_READY and "position unknown" in info.value.detail
    assert clock.now() <= 8.0 + PERIOD_S + 1e-9  # at the next sample
    await clock.sleep(1)
    assert names(mock)[-2:] == ["goto", "hold"]
    await v.close()


async def test_landing_closes_the_gate():
    mock, v, _ = make_vehicle()
    await fly(v, 4.0)
    v.set_autonomy(True)
    await v.agent.land()
    await v.wait_autonomy(False, timeout_s=10)
    s = v.state
    assert not s.in_air and not s.ready
    with pytest.raises(CommandRejected) as info:
        await v.agent.goto((1, 1, 4), 1)
    assert info.value.reason is Reason.NOT_AUTONOMOUS
    with pytest.raises(CommandRejected) as info:
        v.set_autonomy(True)
    assert info.value.reason is Reason.NOT_READY
    await v.close()


async def test_set_autonomy_requires_readiness():
    mock, v, _ = make_vehicle()

    def refused() -> CommandRejected:
        with pytest.raises(CommandRejected) as info:
            v.set_autonomy(True)
        assert info.value.command == "set_autonomy"
        assert not v.autonomy
        return info.value

    exc = refused()  # not even connected
    assert exc.reason is Reason.LINK_LOST and "no telemetry" in exc.detail
    await v.connect()
    exc = refused()
    assert exc.reason is Reason.NOT_READY and "not armed" in exc.detail
    await v.arm()
    await clock.sleep(0.1)
    exc = refused()
    assert exc.reason is Reason.NOT_READY and "not airborne" in exc.detail
    await v.takeoff(10)
    await clock.sleep(0.1)
    v.set_autonomy(True)
    v.set_autonomy(False)
    mock.drop_link()
    await clock.sleep(0.3)
    v.set_autonomy(True)  # still fresh: the gate cannot know yet
    v.set_autonomy(False)
    await clock.sleep(1.5)
    exc = refused()
    assert exc.reason is Reason.LINK_LOST and "old" in exc.detail
    mock.restore_link()
    await clock.sleep(SYNC_S)
    v.set_autonomy(True)
    await v.close()


async def test_position_unknown_vehicle_can_never_be_autonomous():
    mock, v, _ = make_vehicle(position_known=False)
    await fly(v)
    with pytest.raises(CommandRejected) as info:
        v.set_autonomy(True)
    assert info.value.reason is Reason.NOT_READY and info.value.detail == "position unknown"
    # Armed and airborne, yet not ready: the state says why.
    assert v.state.armed and v.state.in_air
    assert v.state.ready is False and v.state.not_ready_reason == "position unknown"
    await v.close()


async def test_link_lost_is_reported_before_not_ready():
    mock, v, _ = make_vehicle(position_known=False)
    await v.connect()  # neither armed nor localised
    mock.drop_link()
    await clock.sleep(2)
    with pytest.raises(CommandRejected) as info:
        v.set_autonomy(True)
    assert info.value.reason is Reason.LINK_LOST
    await v.close()


@pytest.mark.parametrize("command", ["goto", "set_velocity", "hold", "land", "takeoff"])
async def test_an_operator_motion_command_takes_over(command):
    mock, v, events = make_vehicle()
    await fly(v)
    v.set_autonomy(True)
    cmd = await v.agent.goto((-40, 0, 10), 2)
    wait = asyncio.ensure_future(cmd.arrived())
    await clock.sleep(2)
    op = {"goto": lambda: v.goto((0, 20, 10), 2), "set_velocity": lambda: v.set_velocity((0, 1, 0)),
          "hold": v.hold, "land": v.land, "takeoff": lambda: v.takeoff(20)}[command]
    await op()
    assert not v.autonomy
    with pytest.raises(CommandCancelled) as info:
        await wait
    assert info.value.cause is Reason.NOT_AUTONOMOUS
    await clock.sleep(0)
    # The operator's command is the last thing the vehicle heard: no hold after it undoes it.
    assert names(mock)[-1] == command
    await clock.sleep(15)
    s = v.state
    expected = {"goto": lambda: s.position.dist((0, 20, 10)) < 1e-6,
                "set_velocity": lambda: s.velocity == (0, 1, 0),
                "hold": lambda: s.position.dist((-4, 0, 10)) < 1e-9,
                "land": lambda: not s.in_air,
                "takeoff": lambda: abs(s.position.z - 20) < 1e-9}[command]
    assert expected(), s
    with pytest.raises(CommandRejected) as refused:
        await v.agent.hold()
    assert refused.value.reason is Reason.NOT_AUTONOMOUS
    await v.close()


async def test_operator_takeover_on_the_simulator_flies_the_operators_goto():
    from hail_drivers.sim import SimDriver
    from hail.driver import RunContext, VehicleSpec

    drv = SimDriver(VehicleSpec("s1", "sim", start=Vec3(0, 0, 10)), RunContext(frame=None))
    v = Vehicle(drv, bounds=BOUNDS)
    await v.connect()
    v.set_autonomy(True)
    await v.agent.goto((-40, 0, 10), 2)
    await clock.sleep(2)
    cmd = await v.goto((0, 20, 10), 2)
    state = await cmd.arrived(tolerance_m=1e-6, timeout_s=30)
    assert state.position.dist((0, 20, 10)) < 1e-6 and not v.autonomy
    await v.close()


async def test_arming_does_not_take_over():
    mock, v, _ = make_vehicle()
    await fly(v)
    v.set_autonomy(True)
    await v.arm()
    assert v.autonomy
    await v.close()


async def test_a_failed_takeover_leaves_the_vehicle_holding():
    mock, v, _ = make_vehicle()
    await fly(v)
    v.set_autonomy(True)
    await v.agent.set_velocity((1, 0, 0))
    mock.reject["goto"] = "mode change refused"
    with pytest.raises(CommandRejected) as info:
        await v.goto((0, 20, 10), 2)
    assert info.value.reason is Reason.VEHICLE_REJECTED and "mode change refused" in info.value.detail
    assert not v.autonomy
    await clock.sleep(1)
    assert names(mock)[-2:] == ["goto", "hold"]
    x = v.state.position.x
    await clock.sleep(5)
    assert v.state.position.x == x
    await v.close()


async def test_operator_commands_need_no_autonomy():
    mock, v, _ = make_vehicle()
    await fly(v)
    assert not v.autonomy
    cmd = await v.goto((10, 10, 12), 2)
    await cmd.arrived(timeout_s=20)
    await v.set_velocity((0, -1, 0))
    await clock.sleep(2)
    await v.hold()
    await v.takeoff(15)
    await v.land()
    await v.wait_until(lambda s: not s.in_air, 30)
    assert names(mock) == ["arm", "takeoff", "goto", "set_velocity", "hold", "takeoff", "land"]
    assert not v.autonomy
    await v.close()


async def test_bounds_apply_to_the_operator_path():
    mock, v, _ = make_vehicle()
    await fly(v)
    v.set_autonomy(True)
    refusals = [
        (lambda: v.goto((60, 0, 10), 2), Reason.OUT_OF_BOUNDS),
        (lambda: v.goto((0, 0, 31), 2), Reason.OUT_OF_BOUNDS),
        (lambda: v.goto((10, 0, 10), 5.5), Reason.SPEED_LIMIT),
        (lambda: v.goto((10, 0, 10), 1e300), Reason.SPEED_LIMIT),
        (lambda: v.goto((math.nan, 0, 10), 2), Reason.INVALID),
        (lambda: v.goto((1, 0, 10), -1), Reason.INVALID),
        (lambda: v.set_velocity((4, 4, 0)), Reason.SPEED_LIMIT),
        (lambda: v.set_velocity((1, 0)), Reason.INVALID),
        (lambda: v.takeoff(31), Reason.OUT_OF_BOUNDS),
        (lambda: v.takeoff(0), Reason.INVALID),
    ]
    for make, reason in refusals:
        with pytest.raises(CommandRejected) as info:
            await make()
        assert info.value.reason is reason, (info.value, reason)
    assert names(mock) == ["arm", "takeoff"]  # none reached the vehicle
    assert v.autonomy  # and a refused operator command does not take over
    await v.close()


# -- one command at a time; a cancelled command's late effect ------------------------------------------

class CountingMock(MockDriver):
    """Records, in one sequence with the gate's changes, each command reaching the vehicle, and how many
    are in flight at once."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.sequence: list[tuple[str, str]] = []
        self.in_flight = self.most_in_flight = 0

    async def _command(self, command, *args, **kwargs):
        self.sequence.append(("call", command))
        self.in_flight += 1
        self.most_in_flight = max(self.most_in_flight, self.in_flight)
        try:
            await super()._command(command, *args, **kwargs)
        finally:
            self.in_flight -= 1


def counting_vehicle(lag_s: float, late: bool) -> tuple[CountingMock, Vehicle]:
    from hail.driver import VehicleSpec

    options = {"lag_s": lag_s, "late_effect": ["goto", "set_velocity", "hold", "land"] if late else []}
    mock = CountingMock(VehicleSpec("c1", "mock", start=Vec3(), options=options))

    def on_event(kind, rec):
        if kind == "event" and rec["event"] in ("autonomy_on", "autonomy_off"):
            mock.sequence.append(("gate", rec["event"]))

    return mock, Vehicle(mock, bounds=BOUNDS, max_telemetry_age_s=MAX_AGE_S, on_event=on_event,
                         readiness_hold_off_s=0.0)


async def test_a_command_that_takes_effect_after_its_cancellation_is_followed_by_the_hold():
    mock, v = counting_vehicle(lag_s=2.0, late=True)
    await fly(v)
    v.set_autonomy(True)
    start = v.state.position
    task = asyncio.ensure_future(v.agent.goto((30, 0, 10), 3))
    await clock.sleep(0.5)  # the goto is on its way to the vehicle
    v.set_autonomy(False)
    with pytest.raises(CommandCancelled) as info:
        await task
    assert info.value.cause is Reason.NOT_AUTONOMOUS
    await clock.sleep(5)
    late = [a for a in mock.applied if a.call.command == "goto"]
    assert len(late) == 1 and late[0].after_cancel  # the vehicle did carry it out, 2 s after it was sent
    assert mock.applied[-1].call.command == "hold"
    assert mock.applied[-1].time_s >= late[0].time_s  # the hold came after it, not before
    assert mock.most_in_flight == 1
    s = v.state
    # it flew the late goto for as long as the hold took to be acknowledged (2 s at 3 m/s), then stopped
    assert s.mode == "HOLD" and s.position.dist(start + Vec3(6.0, 0, 0)) < 1e-9
    await clock.sleep(5)
    assert v.state.position == s.position
    await v.close()


async def test_two_tasks_commanding_one_agent_take_turns_and_the_latest_wins():
    mock, v = counting_vehicle(lag_s=1.0, late=False)
    await fly(v)
    v.set_autonomy(True)
    first = asyncio.ensure_future(v.agent.goto((30, 0, 10), 3))
    await clock.sleep(0.3)
    second = asyncio.ensure_future(v.agent.goto((0, 30, 10), 3))
    with pytest.raises(CommandCancelled) as info:
        await first
    assert info.value.cause is Reason.CANCELLED and "superseded by goto" in info.value.detail
    cmd = await second
    assert cmd.target == Vec3(0, 30, 10) and v.autonomy  # supersession does not close the gate
    assert [a.call.args[0] for a in mock.applied if a.call.command == "goto"] == [Vec3(0, 30, 10)]
    assert mock.most_in_flight == 1
    arrived = await cmd.arrived(timeout_s=30)
    assert arrived.position.dist(Vec3(0, 30, 10)) <= 0.5
    await v.close()


async def test_a_command_waiting_its_turn_is_dropped_when_a_newer_one_comes():
    mock, v = counting_vehicle(lag_s=1.0, late=True)
    await fly(v)
    v.set_autonomy(True)
    tasks = [asyncio.ensure_future(v.agent.goto((10.0 * k, 0, 10), 3)) for k in (1, 2, 3)]
    results = await asyncio.gather(*tasks, return_exceptions=True)
    assert [type(r).__name__ for r in results] == ["CommandCancelled", "CommandCancelled", "Command"]
    # the first was in flight (and, being late, still took effect); the second never reached the vehicle
    assert [c.args[0].x for c in mock.commands("goto")[-2:]] == [10.0, 30.0]
    assert mock.applied[-1].call.args[0] == Vec3(30, 0, 10)
    await v.close()


_actions = st.sampled_from(["a_goto", "b_goto", "a_velocity", "b_velocity", "close", "open", "open",
                            "op_hold"])


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(lag_s=st.sampled_from([0.0, 0.05, 0.4, 1.2]), late=st.booleans(),
       script=st.lists(st.tuples(st.sampled_from([0.0, 0.0, 0.1, 0.3, 0.7, 1.5]), _actions), min_size=3,
                       max_size=25))
def test_commands_never_overlap_and_a_closed_gate_always_ends_holding(lag_s, late, script):
    """Two algorithm tasks and an operator command one vehicle at random moments while the gate opens
    and closes; commands may take effect after their cancellation. Whatever happens: at most one
    command is in flight at the vehicle, no algorithm command reaches it while the gate is closed,
    and after each closing the last command the vehicle carries out is a hold."""

    async def main():
        mock, v = counting_vehicle(lag_s, late)
        await fly(v)
        v.set_autonomy(True)
        mock.sequence.append(("gate", "autonomy_on"))
        tasks = []

        async def algorithm(command):
            try:
                if command == "goto":
                    await v.agent.goto((float(len(tasks) % 7) * 5.0, 5.0, 12.0), 2.0)
                else:
                    await v.agent.set_velocity((0.5, -0.5, 0.0))
            except CommandRejected:
                pass

        async def operator_hold():
            try:
                await v.hold()
            except CommandRejected:
                pass

        for delay_s, action in script:
            await clock.sleep(delay_s)
            if action.endswith("goto") or action.endswith("velocity"):
                tasks.append(asyncio.ensure_future(algorithm(action.split("_")[1])))
            elif action == "close":
                v.set_autonomy(False)
            elif action == "open":
                if v.ready:
                    v.set_autonomy(True)
            else:
                tasks.append(asyncio.ensure_future(operator_hold()))
        v.set_autonomy(False)
        await asyncio.gather(*tasks)
        await clock.sleep(10)
        final = v.state
        await v.close()
        return mock, final

    mock, final = run_virtual(main())
    assert mock.most_in_flight == 1
    gate_on = False
    for entry in mock.sequence:
        if entry[0] == "gate":
            gate_on = entry[1] == "autonomy_on"
        elif entry[1] in ("goto", "set_velocity"):
            assert gate_on, f"an algorithm {entry[1]} reached the vehicle with the gate closed: {mock.sequence}"
    assert mock.applied[-1].call.command == "hold", mock.applied
    assert final.mode == "HOLD" and final.velocity.norm() == 0.0


async def test_every_cancelled_command_is_in_the_log_once():
    mock = MockDriver.create("l1", lag_s=1.0)
    records = []
    v = Vehicle(mock, bounds=BOUNDS, on_event=lambda kind, rec: records.append(rec) if kind == "command" else None)
    await fly(v)
    v.set_autonomy(True)
    first = asyncio.ensure_future(v.agent.goto((20, 0, 10), 2))  # superseded in flight
    await clock.sleep(0.2)
    second = asyncio.ensure_future(v.agent.goto((0, 20, 10), 2))
    await clock.sleep(0.2)
    third = asyncio.ensure_future(v.hold())  # the operator: the gate closes, the second is cancelled
    for task in (first, second):
        with pytest.raises(CommandCancelled):
            await task
    await third
    cancelled = [r for r in records if r["reason"] == "CANCELLED"]
    assert [(r["path"], r["command"], r["target"]) for r in cancelled] == [
        ("algorithm", "goto", [20.0, 0.0, 10.0]), ("algorithm", "goto", [0.0, 20.0, 10.0])]
    assert v.counts["cancelled"] == 2
    assert records[-1]["command"] == "hold" and records[-1]["accepted"]
    await v.close()


def campaign(examples: int, seed: int) -> dict:
    """The gate against its reference model for ``examples`` random sequences, without pytest: the
    counts a campaign reports (``escapes``: a step whose outcome, driver calls or Autonomy Mode the
    model did not predict)."""
    from hypothesis import Phase
    from hypothesis import seed as seeded

    counts = {"cases": 0, "steps": 0, "tracebacks": 0, "hangs": 0, "escapes": 0}

    @seeded(seed)
    @settings(max_examples=examples, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(unsupported=st.just(frozenset()) | st.frozensets(st.sampled_from(["goto", "velocity", "land"]),
                                                            max_size=2),
           autonomy_first=st.sampled_from([True, True, True, False]),
           ops=st.lists(operations, min_size=8, max_size=40))
    def check(unsupported, autonomy_first, ops):
        counts["cases"] += 1
        counts["steps"] += len(ops)
        try:
            run_virtual(run_sequence(unsupported, [("auto", True)] + ops if autonomy_first else ops))
        except AssertionError:
            counts["escapes"] += 1
        except Exception:  # noqa: BLE001 - counted, the campaign goes on
            counts["tracebacks"] += 1

    check()
    return counts
