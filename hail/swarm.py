"""``Swarm``: many vehicles from one configuration, broadcast helpers, and the
paper's multi-vehicle launch (staggered takeoff, vehicles layered in altitude,
Autonomy Mode for all only once all are ready)."""

from __future__ import annotations

import asyncio
from typing import Awaitable, Callable, Iterable

from . import clock
from .errors import CommandRejected, HailError, Reason
from .layers import launch_altitudes
from .together import together
from .vehicle import Vehicle


class Swarm:
    def __init__(self, vehicles: Iterable[Vehicle]):
        self.vehicles: tuple[Vehicle, ...] = tuple(vehicles)
        self._by_id = {v.id: v for v in self.vehicles}

    def __getitem__(self, vehicle_id: str) -> Vehicle:
        return self._by_id[vehicle_id]

    def __iter__(self):
        return iter(self.vehicles)

    def __len__(self) -> int:
        return len(self.vehicles)

    @property
    def agents(self):
        return tuple(v.agent for v in self.vehicles)

    async def each(self, fn: Callable[[Vehicle], Awaitable], return_exceptions: bool = False) -> list:
        """Run ``fn(vehicle)`` for all vehicles concurrently. The first failure cancels the others
        (awaited) and is raised; with ``return_exceptions`` every call runs to its end and the
        results hold the exceptions instead."""
        if return_exceptions:  # nothing is cancelled: gather awaits every call
            return await asyncio.gather(*(fn(v) for v in self.vehicles), return_exceptions=True)
        return await together(fn(v) for v in self.vehicles)

    async def connect(self, timeout_s: float) -> None:
        await self.each(lambda v: v.connect(timeout_s))

    async def close(self) -> None:
        await self.each(lambda v: v.close(), return_exceptions=True)

    async def hold(self) -> list:
        return await self.each(lambda v: v.hold(), return_exceptions=True)

    async def land(self) -> list:
        return await self.each(lambda v: v.land(), return_exceptions=True)

    def launch_altitudes(self, altitude_m: float, separation_m: float, highest_first: bool = True) -> dict[str, float]:
        """Launch order (dict order) and altitude per vehicle: the first launched flies highest."""
        return launch_altitudes((v.id for v in self.vehicles), altitude_m, separation_m, highest_first)

    async def launch(self, altitude_m: float, separation_m: float = 2.0, stagger_s: float = 2.0,
                     highest_first: bool = True, timeout_s: float = 120.0, tolerance_m: float = 0.3,
                     autonomy: bool = True, arm_timeout_s: float = 30.0) -> dict[str, float]:
        """Arm and take off one by one, ``stagger_s`` apart; wait until every vehicle holds its
        layer; then switch Autonomy Mode on for all (if ``autonomy``). Airborne vehicles are left
        where they are. A vehicle that refuses to arm is asked again for ``arm_timeout_s``."""
        plan = self.launch_altitudes(altitude_m, separation_m, highest_first)
        climbing = []
        first_launch_s = None
        for v in self.vehicles:
            s = v.state
            if s.in_air and s.armed:
                plan[v.id] = v.layer_m = s.position.z
                continue
            # The k-th launch starts k * stagger_s after the first, not stagger_s after the previous
            # one's commands returned (their latency would add up); already airborne ones do not count.
            if first_launch_s is None:
                first_launch_s = clock.now()
            else:
                await clock.sleep_until(first_launch_s + stagger_s * len(climbing))
            v.layer_m = plan[v.id]
            await _arm(v, arm_timeout_s)
            await v.takeoff(plan[v.id])
            climbing.append(v)

        at_layer: set[str] = set()

        async def settled(v: Vehicle):
            alt = plan[v.id]
            await v.wait_until(lambda s: s.in_air and abs(s.position.z - alt) <= tolerance_m and s.ready,
                               timeout_s)
            at_layer.add(v.id)

        try:
            await together(settled(v) for v in climbing)
        except TimeoutError:
            late = [v.id for v in climbing if v.id not in at_layer]  # ready is not enough: at altitude
            raise CommandRejected(Reason.NOT_READY, f"not at launch altitude within {timeout_s:g} s: "
                                  f"{', '.join(late)}", "launch") from None
        if autonomy:
            self.set_autonomy(True)
        return plan

    def set_autonomy(self, on: bool) -> None:
        """All or none: on only if every vehicle is ready (the rejection lists who is not)."""
        if on:
            not_ready = [(v.id, v.readiness()) for v in self.vehicles if not v.ready]
            if not_ready:
                first_reason = not_ready[0][1][0]
                detail = "; ".join(f"{vid}: {why}" for vid, (_, why) in not_ready)
                raise CommandRejected(first_reason or Reason.NOT_READY, detail, "set_autonomy")
        for v in self.vehicles:
            try:
                v.set_autonomy(on)
            except HailError:
                if on:
                    for w in self.vehicles:
                        w.set_autonomy(False)
                raise


ARM_RETRY_S = 1.0


async def _arm(v: Vehicle, within_s: float) -> None:
    """Arm, asking again while the vehicle refuses: an autopilot refuses for its preflight checks for
    a while after boot (PX4: "Preflight Fail: heading estimate not stable"), then arms."""
    deadline_s = clock.now() + within_s
    while True:
        try:
            return await v.arm()
        except CommandRejected as exc:
            if exc.reason is not Reason.VEHICLE_REJECTED or clock.now() + ARM_RETRY_S > deadline_s:
                raise
        await clock.sleep(ARM_RETRY_S)
