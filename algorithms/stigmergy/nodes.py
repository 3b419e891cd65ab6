"""The two node programs: a user (ground) node and a ferry. Both talk only through
their ``hail.comms.Radio``; the ferry moves only through its mobility agent.

A ferry rides out its gate closing (the link lost, the operator taking Autonomy Mode
off): the vehicle holds, the ferry waits for Autonomy Mode and re-issues its current
leg. Any other failure ends that ferry's program alone, kept in ``Ferry.failure``."""

from __future__ import annotations

import math

from hail import HailError, LinkError, clock

from ..autonomy import gate_closed, layer_of, wait_for_autonomy
from . import rules
from .datastore import DeliveryLog, Marks, Store, generated_by

VISIT, VISITED = "visit", "visited"


class UserNode:
    """Broadcasts a pheromone decaying since the last ferry visit (eq. 2); on a visit it
    reports the pheromone, swaps data with the ferry and resets to the maximum."""

    def __init__(self, index: int, users: int, decay_s: float, packet_period_s: float, log: DeliveryLog):
        self.index = index
        self.decay_s = decay_s
        self.packet_period_s = packet_period_s
        self.store = Store(users)
        self.log = log
        self.last_visit_s = -math.inf  # the paper's users start with zero pheromone
        self.visits: list[tuple[float, str]] = []
        self._answered: dict[str, tuple[int, dict]] = {}  # per ferry: its latest visit number, our reply

    def pheromone(self, t_s: float) -> float:
        return rules.pheromone(t_s - self.last_visit_s, self.decay_s)

    def visit(self, t_s: float, ferry_id: str, ferry_marks) -> tuple[float, object]:
        level = rules.pheromone(t_s - self.last_visit_s, self.decay_s)  # self.pheromone(t_s), one call fewer
        hwm = self.store.hwm
        hwm[self.index] = generated_by(t_s, self.packet_period_s)
        self.log.merge(t_s, self.index, self.store, ferry_marks)
        self.last_visit_s = t_s
        self.visits.append((t_s, ferry_id))
        return level, Marks(hwm)  # a copy: the reply must not change with our store

    async def run(self, radio) -> None:
        answered = self._answered
        async for msg in radio:
            if msg.kind == VISIT:
                sender, payload = msg.sender, msg.payload
                last = answered.get(sender)
                if last is None or last[0] != payload["visit"]:  # a retried visit gets the same answer
                    level, marks = self.visit(clock.now(), sender, payload["marks"])
                    last = answered[sender] = (payload["visit"], {"pheromone": level, "marks": marks})
                radio.reply(msg, VISITED, last[1])


class Ferry:
    """Traverses the users' polygon in one direction; at each user reads the pheromone,
    sets its speed by eq. (1), and moves on to the next user at that speed."""

    def __init__(self, agent, radio, route: list[tuple[str, tuple[float, float]]], first: int, speed_m_s: float,
                 params, recorder, tolerance_m: float):
        self.agent = agent
        self.radio = radio
        self.route = route
        self.next_user = first
        self.speed_m_s = speed_m_s
        self.p = params
        self.recorder = recorder
        self.tolerance_m = tolerance_m
        self.store = Store(len(route))
        self.speeds: list[tuple[float, float]] = []  # (t, requested speed)
        self.contacts: list[tuple[float, int, float]] = []  # (t, user index, pheromone read)
        self.pauses: list[tuple[float, float | None]] = []  # (gate seen closed at t, resumed at t or None)
        self.failure: HailError | None = None  # why this ferry's program ended before the run did

    def _set_speed(self, speed_m_s: float, t_s: float | None = None) -> None:
        """Take ``speed_m_s`` from now (``t_s``: now, when the caller has just read the clock)."""
        self.speed_m_s = speed_m_s
        self.speeds.append((clock.now() if t_s is None else t_s, speed_m_s))
        self.recorder.record("requested_speed_m_s", speed_m_s, self.agent.id)

    async def exchange(self, user_id: str):
        """One visit's request and reply. A lost request or reply (a lossy link, or an arrival at the edge
        of the range) is retried until ``exchange_timeout_s``; the user answers a retry of the same visit
        with the reply it already gave, so each visit reads and resets the pheromone once."""
        p = self.p
        payload = {"visit": len(self.contacts), "marks": Marks(self.store.hwm)}  # a copy, as sent
        started_s = clock.now()  # the first attempt starts now: one read for it and the deadline
        deadline_s = started_s + p.exchange_timeout_s
        attempt_s = p.exchange_retry_s + self.radio.association_delay_s
        while True:
            try:
                return await self.radio.request(user_id, VISIT, payload, min(attempt_s, deadline_s - started_s))
            except LinkError:
                retry_at_s = started_s + p.exchange_retry_s  # at once after a timeout; later when unheard
                if max(clock.now(), retry_at_s) >= deadline_s:
                    raise
            await clock.sleep_until(retry_at_s)
            started_s = clock.now()

    async def run(self) -> None:
        """Fly the route until cancelled. A failure of this vehicle (not a closed gate) ends only this
        program: recorded, not raised, so the other ferries and the users carry on."""
        try:
            await self._fly()
        except HailError as exc:
            self.failure = exc
            self.recorder.record("ferry_stopped", str(exc), self.agent.id)

    async def _fly(self) -> None:
        await self.agent.wait_autonomous()
        altitude_m = layer_of(self.agent)
        self._set_speed(self.speed_m_s)
        p = self.p
        while True:
            user_id, (x, y) = self.route[self.next_user]
            try:
                cmd = await self.agent.goto((x, y, altitude_m), self.speed_m_s)
                await cmd.arrived(timeout_s=p.leg_timeout_s, horizontal_m=self.tolerance_m,
                                  vertical_m=p.vertical_tolerance_m)
            except HailError as exc:
                if not gate_closed(exc):
                    raise
                await self._pause()
                continue  # the same leg again, from wherever the vehicle now holds
            reply = await self.exchange(user_id)
            answer = reply.payload
            level = answer["pheromone"]
            self.store.update(answer["marks"])
            t_s = clock.now()  # one instant: no await until the next leg
            self.contacts.append((t_s, self.next_user, level))
            self.recorder.record("pheromone", level, self.agent.id, user=user_id)
            self._set_speed(rules.speed_for(level, p.s_min, p.s_max), t_s)
            self.next_user = (self.next_user + 1) % len(self.route)

    async def _pause(self) -> None:
        self.pauses.append((clock.now(), None))
        await wait_for_autonomy(self.agent, self.p.gate_retry_s)
        self.pauses[-1] = (self.pauses[-1][0], clock.now())
