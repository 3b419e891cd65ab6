"""Readiness: may Autonomy Mode be on for this vehicle right now?"""

from __future__ import annotations

from .errors import Reason
from .types import Telemetry


def readiness(tel: Telemetry | None, age_s: float, max_age_s: float) -> tuple[Reason | None, str]:
    """``(None, "")`` when ready, else the reason code and a human-readable detail.

    Ready means connected, armed, airborne, position known and telemetry fresher
    than ``max_age_s``. Link problems come first: they make the rest unknowable.
    """
    if tel is None:
        return Reason.LINK_LOST, "no telemetry received"
    if not tel.connected:
        return Reason.LINK_LOST, "vehicle disconnected"
    if age_s > max_age_s:
        return Reason.LINK_LOST, f"telemetry {age_s:.2f} s old (limit {max_age_s:g} s)"
    if not tel.position_known:
        return Reason.NOT_READY, "position unknown"
    if not tel.armed:
        return Reason.NOT_READY, "not armed"
    if not tel.in_air:
        return Reason.NOT_READY, "not airborne"
    return None, ""
