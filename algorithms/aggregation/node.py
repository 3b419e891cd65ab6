"""One vehicle's program: the 10 Hz field controller and its data exchanges at rendezvous.

Each tick (on the common grid k x period of the run's clock, so every vehicle ticks at the same instants)
the vehicle reads every vehicle's position, advances its own tracker, picks its goal (its vertex, or the
meeting point while its pair's rendezvous is on and its data not yet exchanged), and commands the
limited field velocity through the mobility agent; that is all it commands.

Data moves only at a rendezvous, over the run's radio medium: the pair member with the lower index sends
its store (``DATA``), the other merges it and answers with its own (``DATA_REPLY``). Nothing else is ever
sent: the schedule and the phases need no message.
"""

from __future__ import annotations

import asyncio
import math

from hail import CommandRejected, HailError, LinkError, clock

from ..autonomy import gate_closed
from ..stigmergy.datastore import DeliveryLog, Store, generated_by
from . import field
from .schedule import meeting_point
from .tracker import Tracker

DATA, DATA_REPLY = "data", "data_reply"
DATA_KINDS = frozenset({DATA, DATA_REPLY})


def point_of(cycle, vertices, axes):
    """The meeting point of a cycle: eq. (9) on its edge, r the scheduled fraction of half the edge."""
    a, b = (vertices[i] for i in cycle.pair)
    rv = cycle.rendezvous
    return meeting_point(a, b, rv.theta, rv.phi, rv.r_scale * math.dist(a, b) / 2, axes)


class SwarmNode:
    def __init__(self, index: int, agent, radio, agents, tracker: Tracker, params, recorder, log: DeliveryLog):
        self.index = index
        self.agent = agent
        self.radio = radio
        self.agents = agents  # every vehicle's agent, in vertex order (positions are known to all)
        self.tracker = tracker
        self.p = params
        self.recorder = recorder
        self.log = log
        self.vertex = tracker.vertices[index]
        self.store = Store(len(tracker.vertices))
        self.exchanged: dict[int, float] = {}  # rendezvous index -> when this vehicle's data was swapped
        self._swapped: dict[int, asyncio.Event] = {}
        self.sent = {DATA: 0, DATA_REPLY: 0}
        self.max_speed_m_s = 0.0  # the fastest velocity commanded
        self.commands = 0
        self.rejections: dict[str, int] = {}  # reason -> commands refused
        self.pauses: list[tuple[float, float | None]] = []
        self.failure: HailError | None = None

    # -- data ------------------------------------------------------------------------------

    def _refresh(self, t_s: float) -> None:
        """The user node below feeds this vehicle its packets: its own origin's mark is the count so far."""
        mark = generated_by(t_s, self.p.packet_period_s)
        if mark > self.store.hwm[self.index]:
            old = self.store.hwm.copy()
            self.store.hwm[self.index] = mark
            self.log.note(t_s, self.index, old, self.store.hwm)

    def _merge(self, t_s: float, marks) -> None:
        old = self.store.merge(marks)
        self.log.note(t_s, self.index, old, self.store.hwm)

    def _done(self, k: int, t_s: float) -> None:
        self.exchanged.setdefault(k, t_s)
        self._swapped.setdefault(k, asyncio.Event()).set()
        self.recorder.record("exchange", k, self.agent.id)

    async def answer(self) -> None:
        """Answer every data request: merge the partner's store, reply with ours (it then holds the union)."""
        async for msg in self.radio:
            if msg.kind != DATA:
                continue
            t = clock.now()
            self._refresh(t)
            self._merge(t, msg.payload["marks"])
            self.sent[DATA_REPLY] += 1  # sent, whether or not it is heard: as the medium counts
            self.radio.reply(msg, DATA_REPLY, {"rendezvous": msg.payload["rendezvous"],
                                               "marks": self.store.hwm.copy()})
            self._done(msg.payload["rendezvous"], t)

    async def _exchange(self, k: int, partner: int) -> None:
        """At a tick where the pair is within exchange range and this vehicle's data is not yet swapped."""
        wait_s = self.p.exchange_wait_s
        if self.index < partner:  # the initiator
            t = clock.now()
            self._refresh(t)
            self.sent[DATA] += 1
            try:
                reply = await self.radio.request(self.agents[partner].id, DATA,
                                                 {"rendezvous": k, "marks": self.store.hwm.copy()}, wait_s)
            except LinkError:
                return  # unheard or unanswered: again at the next tick, while the pair is in range
            self._merge(clock.now(), reply.payload["marks"])
            self._done(k, clock.now())
        else:  # the responder: the request comes at this same tick (or is retried at the next)
            event = self._swapped.setdefault(k, asyncio.Event())
            try:
                await clock.wait_for(event.wait(), wait_s)
            except TimeoutError:
                pass

    # -- control ---------------------------------------------------------------------------

    def goal(self, positions):
        """Where this vehicle's attraction points now."""
        cycle = self.tracker.current
        if cycle is None or self.index not in cycle.pair or cycle.index in self.exchanged:
            return self.vertex
        return point_of(cycle, self.tracker.vertices, self.p.ellipsoid_abc)

    def velocity(self, positions):
        p = self.p
        here = positions[self.index]
        others = [q for i, q in enumerate(positions) if i != self.index]
        v = field.field_velocity(here, self.goal(positions), others, p.kappa_per_m2, p.epsilon,
                                 p.attraction_gain, p.repulsion_gain)
        return field.limit(v, p.max_speed_m_s, p.max_vertical_speed_m_s)

    async def act(self, positions) -> None:
        """This tick's exchange (if due) and velocity command."""
        cycle = self.tracker.current
        if (cycle is not None and cycle.met_s is not None and self.index in cycle.pair
                and cycle.index not in self.exchanged):
            partner = cycle.pair[1] if cycle.pair[0] == self.index else cycle.pair[0]
            await self._exchange(cycle.index, partner)
        v = self.velocity(positions)
        try:
            await self.agent.set_velocity(v)
        except CommandRejected as exc:
            self.rejections[exc.reason.value] = self.rejections.get(exc.reason.value, 0) + 1
            raise
        self.commands += 1
        self.max_speed_m_s = max(self.max_speed_m_s, math.hypot(*v))

    async def run(self) -> None:
        """Tick until the tracker has seen the cycles wanted (then hold), or until cancelled. A failure of
        this vehicle (not a closed gate) ends only this program, kept in ``failure``."""
        try:
            await self._fly()
        except HailError as exc:
            self.failure = exc
            self.recorder.record("aggregation_stopped", str(exc), self.agent.id)

    async def _fly(self) -> None:
        """Observe at every tick, Autonomy Mode or not (the tracker must see what every other vehicle's
        sees, or it would fall out of step); command only while Autonomy Mode is on. A closed gate holds
        the vehicle; its program carries on observing and resumes commanding when the gate opens."""
        await self.agent.wait_autonomous()
        period_s = 1.0 / self.p.control_rate_hz
        k = math.ceil(clock.now() / period_s - 1e-9)
        while not self.tracker.done:
            await clock.sleep_until(k * period_s)
            t = k * period_s
            k = max(k + 1, math.ceil(clock.now() / period_s - 1e-9))  # a slow tick skips, never bunches
            positions = [tuple(a.state.position) for a in self.agents]
            self.tracker.observe(t, positions)
            if not self.agent.autonomous:
                self._pause(t)
                continue
            try:
                await self.act(positions)
            except HailError as exc:
                if not gate_closed(exc):
                    raise
                self._pause(t)
                continue
            if self.pauses and self.pauses[-1][1] is None:
                self.pauses[-1] = (self.pauses[-1][0], t)
        try:
            await self.agent.hold()  # the cycles wanted are done: stay at the vertex
        except HailError as exc:
            if not gate_closed(exc):
                raise

    def _pause(self, t_s: float) -> None:
        if not self.pauses or self.pauses[-1][1] is not None:
            self.pauses.append((t_s, None))
