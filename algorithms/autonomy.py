"""Riding out a closed gate: which refusals only mean "Autonomy Mode is off for now".

A command cancelled because the gate closed, or refused because Autonomy Mode is off or the vehicle is not
ready (link lost, not airborne...), is not the algorithm's failure: the vehicle is holding, and the
algorithm waits for Autonomy Mode and carries on from where it was. Any other refusal (outside the fence,
refused by the autopilot) is a real failure of that vehicle's program.
"""

from __future__ import annotations

from hail import CommandCancelled, CommandRejected, Reason, clock

GATE_REASONS = frozenset({Reason.NOT_AUTONOMOUS, Reason.NOT_READY, Reason.LINK_LOST})


def gate_closed(exc: BaseException) -> bool:
    """Whether ``exc`` means only that Autonomy Mode is (or is about to be) off for this vehicle."""
    if isinstance(exc, CommandCancelled):
        return True
    return isinstance(exc, CommandRejected) and exc.reason in GATE_REASONS


async def wait_for_autonomy(agent, retry_s: float) -> None:
    """Wait until the agent's Autonomy Mode is on again. A refusal for readiness can come a moment before
    the gate notices and closes (stale telemetry before the watchdog fires), and a newer command can
    supersede one while the gate stays open: then wait ``retry_s`` first, so the caller never spins."""
    if agent.autonomous:
        await clock.sleep(retry_s)
    await agent.wait_autonomous()


def layer_of(agent) -> float:
    """The altitude to fly: the layer the launch gave the vehicle, else (not launched by the run) the
    altitude it has when its program starts."""
    return agent.layer_m if agent.layer_m is not None else agent.state.position.z
