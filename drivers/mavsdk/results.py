"""MAVSDK outcomes as HAIL errors: every call bounded in time, every failure a ``HailError``.

MAVSDK's asyncio calls run in executor threads and cannot be cancelled; ``bounded``
stops waiting after a timeout (the thread finishes on its own) so a call that hangs
never hangs the agent.
"""

from __future__ import annotations

import asyncio
from typing import Awaitable, TypeVar

from hail import clock
from hail.errors import CommandRejected, DriverError, HailError, LinkError, Reason

T = TypeVar("T")

# Result names shared by MAVSDK's Action, Offboard and Telemetry results.
_LINK = {"NO_SYSTEM", "CONNECTION_ERROR", "TIMEOUT"}
_UNSUPPORTED = {"UNSUPPORTED", "NO_VTOL_TRANSITION_SUPPORT", "VTOL_TRANSITION_SUPPORT_UNKNOWN"}
_INVALID = {"INVALID_ARGUMENT", "PARAMETER_ERROR"}

# How MAVSDK words each refusal, for a detail that reads as a sentence.
_WORDS = {
    "BUSY": "vehicle busy",
    "COMMAND_DENIED": "command denied",
    "COMMAND_DENIED_LANDED_STATE_UNKNOWN": "denied: landed state unknown",
    "COMMAND_DENIED_NOT_LANDED": "denied: not landed",
    "NO_SETPOINT_SET": "no setpoint set before offboard start",
    "FAILED": "command failed",
    "UNKNOWN": "unknown result",
    "NO_SYSTEM": "no system",
    "CONNECTION_ERROR": "connection error",
    "TIMEOUT": "no answer (MAVSDK timed out)",
    "UNSUPPORTED": "unsupported by the vehicle",
    "INVALID_ARGUMENT": "invalid argument",
    "PARAMETER_ERROR": "parameter error",
}


def result_name(exc: BaseException) -> str | None:
    """The MAVSDK result name an ``ActionError``/``OffboardError``/... carries, if any."""
    result = getattr(exc, "result", None)
    name = getattr(result, "name", None)
    return name if isinstance(name, str) else None


def translate(exc: BaseException, command: str, vehicle_words: str = "", param_set: bool = False) -> HailError:
    """One MAVSDK exception as the HAIL error a caller should see.

    ``vehicle_words`` (the vehicle's STATUSTEXT around the refusal) goes into the detail.
    ``param_set``: the call set a parameter whose value the driver already checked, so MAVSDK's
    ``PARAMETER_ERROR`` means the parameter exchange went unanswered (a lossy or lost link).
    """
    if isinstance(exc, HailError):
        return exc
    name = result_name(exc)
    detail = _WORDS.get(name, name.lower().replace("_", " ")) if name else f"{type(exc).__name__}: {exc}"
    if vehicle_words:
        detail = f"{detail}: {vehicle_words}"
    if name in _LINK:
        return LinkError(f"{command}: {detail}")
    if param_set and name == "PARAMETER_ERROR":
        return LinkError(f"{command}: parameter set unanswered ({detail})")
    if name in _UNSUPPORTED:
        return CommandRejected(Reason.UNSUPPORTED, detail, command)
    if name in _INVALID:
        return CommandRejected(Reason.INVALID, detail, command)
    if name is not None:
        return CommandRejected(Reason.VEHICLE_REJECTED, detail, command)
    return DriverError(f"{command}: {detail}")


async def bounded(awaitable: Awaitable[T], timeout_s: float, command: str) -> T:
    """Await a MAVSDK call for at most ``timeout_s``; its own errors are left for ``translate``."""
    try:
        return await clock.wait_for(awaitable, timeout_s)
    except asyncio.TimeoutError:
        raise LinkError(f"{command}: no answer within {timeout_s:g} s") from None
