"""One exception tree for the whole SDK.

Native errors of vendor libraries (MAVSDK, cflib) are translated at the driver
boundary with ``raise ... from exc`` so user code only ever catches ``HailError``.
"""

from __future__ import annotations

import enum


class Reason(str, enum.Enum):
    """Why a command did not reach, or was refused by, the vehicle."""

    NOT_AUTONOMOUS = "NOT_AUTONOMOUS"  # algorithm command while Autonomy Mode is off
    OUT_OF_BOUNDS = "OUT_OF_BOUNDS"  # target or path leaves the geofence / altitude band
    SPEED_LIMIT = "SPEED_LIMIT"  # requested speed above the configured limit
    NOT_READY = "NOT_READY"  # vehicle not connected/armed/airborne/localised/fresh
    LINK_LOST = "LINK_LOST"  # telemetry stale or the transport failed
    VEHICLE_REJECTED = "VEHICLE_REJECTED"  # the autopilot said no
    UNSUPPORTED = "UNSUPPORTED"  # the driver or vehicle cannot do this
    INVALID = "INVALID"  # malformed argument (NaN, wrong type, negative speed...)
    CANCELLED = "CANCELLED"  # pending command cancelled: the gate closed, or a newer command superseded it


class HailError(Exception):
    """Root of every error the SDK raises."""


class ConfigError(HailError):
    """A configuration value is wrong; ``path`` names the key (``vehicles[1].driver``)."""

    def __init__(self, path: str, message: str, value: object = None, expected: str | None = None):
        self.path = path
        self.value = value
        self.expected = expected
        text = f"{path}: {message}" if path else message
        if expected:
            text += f" (expected {expected})"
        super().__init__(text)


class PluginNotFound(ConfigError):
    """A driver or algorithm name is not registered."""


class DriverError(HailError):
    """A driver failed in a way that is not a refusal of one command."""


class LinkError(DriverError):
    """The link to the vehicle is down or timed out."""


class DeadlockError(HailError):
    """A virtual-time run has nothing left to wait for yet did not finish."""


class LivelockError(HailError):
    """A virtual-time run keeps running callbacks without its clock ever advancing."""


class CommandRejected(HailError):
    """A command was refused by the gate, the bounds, or the vehicle."""

    def __init__(self, reason: Reason, detail: str = "", command: str = ""):
        self.reason = Reason(reason)
        self.detail = detail
        self.command = command
        prefix = f"{command}: " if command else ""
        super().__init__(f"{prefix}{self.reason.value}: {detail}" if detail else f"{prefix}{self.reason.value}")


class CommandCancelled(CommandRejected):
    """A pending command was cancelled: Autonomy Mode ended or readiness was lost (``cause`` says
    which), or a newer command for the same vehicle superseded it (``cause`` is ``CANCELLED``)."""

    def __init__(self, detail: str = "", command: str = "", cause: Reason = Reason.NOT_AUTONOMOUS):
        self.cause = cause
        super().__init__(Reason.CANCELLED, detail or f"gate closed ({cause.value})", command)


class WaitTimeout(HailError, TimeoutError):
    """A wait on the run's clock ran out (``clock.timeout``, a wait for a vehicle state)."""


class ArrivalTimeout(WaitTimeout):
    """The vehicle did not arrive within the given time."""


class AutonomyTimeout(WaitTimeout):
    """Autonomy Mode did not switch within the given time."""
