"""Crazyflie outcomes as HAIL errors, in the firmware's own words where it gives any.

The firmware answers few commands: a high-level command or a setpoint is never acknowledged,
and a refusal shows only in the supervisor's state (``supervisor.info``). So a refusal is
foreseen from that state, worded as the supervisor names its bits (cflib ``Supervisor.STATES``,
firmware ``supervisor.c``), and a connect that does not finish says which step never came.
"""

from __future__ import annotations

import errno
import os
from dataclasses import dataclass

from hail.errors import CommandRejected, DriverError, HailError, LinkError, Reason

# supervisor.info bits (firmware supervisor.h, cflib supervisor.py)
CAN_BE_ARMED, IS_ARMED, IS_AUTO_ARMED, CAN_FLY, IS_FLYING, IS_TUMBLED, IS_LOCKED, IS_CRASHED = range(8)
HL_CONTROL_ACTIVE, HL_TRAJ_FINISHED, HL_CONTROL_DISABLED = 8, 9, 10
# cflib's words for each bit
BIT_WORDS = ("Can be armed", "Is armed", "Is auto armed", "Can fly", "Is flying", "Is tumbled", "Is locked",
             "Is crashed", "HL control is active", "Finished HL trajectory", "HL control is disabled")

# The oldest CRTP protocol the driver speaks: the supervisor port (arming, its state) came with 12.
MIN_PROTOCOL_VERSION = 12


@dataclass(frozen=True)
class Supervisor:
    """The supervisor's state bitfield, decoded."""

    bits: int

    def bit(self, n: int) -> bool:
        return bool((self.bits >> n) & 1)

    @property
    def armed(self) -> bool:
        return self.bit(IS_ARMED)

    @property
    def flying(self) -> bool:
        return self.bit(IS_FLYING)

    @property
    def tumbled(self) -> bool:
        return self.bit(IS_TUMBLED)

    @property
    def locked(self) -> bool:
        return self.bit(IS_LOCKED)

    @property
    def crashed(self) -> bool:
        return self.bit(IS_CRASHED)

    @property
    def can_be_armed(self) -> bool:
        return self.bit(CAN_BE_ARMED)

    @property
    def can_fly(self) -> bool:
        return self.bit(CAN_FLY)

    def words(self) -> str:
        """The bits set, as cflib names them ("Can be armed, Is armed")."""
        return ", ".join(w for n, w in enumerate(BIT_WORDS) if self.bit(n)) or "no state bit set"

    def mode(self) -> str:
        """A short name for display (``Telemetry.mode``)."""
        if self.locked:
            return "LOCKED"
        if self.crashed:
            return "CRASHED"
        if self.tumbled:
            return "TUMBLED"
        if self.flying:
            return "FLYING"
        if self.armed:
            return "ARMED"
        return "READY" if self.can_be_armed else "NOT_READY"

    def refusal(self, command: str) -> str | None:
        """Why the supervisor would not carry out ``command`` (arm, takeoff, goto...), or None."""
        if self.locked:
            return "the supervisor is locked (Is locked): restart the Crazyflie"
        if self.crashed:
            return "the supervisor reports a crash (Is crashed): crash recovery needed"
        if self.tumbled:
            return "the Crazyflie is upside down (Is tumbled)"
        if command == "arm":
            if not self.armed and not self.can_be_armed:
                return f"the supervisor cannot arm it now (not 'Can be armed'; state: {self.words()})"
            return None
        if not self.armed:
            return f"not armed: the supervisor lets no motor run (state: {self.words()})"
        return None


def rejected(command: str, words: str) -> CommandRejected:
    return CommandRejected(Reason.VEHICLE_REJECTED, words, command)


def connect_failure(uri: str, timeout_s: float, stage: str, protocol_version: int | None = None) -> LinkError:
    """The error of a connect that did not finish within ``timeout_s``, naming the step that never came.

    ``stage``: the last step reached (see ``Stages``)."""
    missing = {
        "requested": "no answer (nothing answered the link request)",
        "answered": "no protocol version (the link answered, the platform service did not)",
        "version": "no log TOC",
        "log_toc": "no memory list",
        "memories": "no parameter TOC",
        "param_toc": "no parameter values",
    }.get(stage, stage)
    text = f"{uri}: connect did not finish within {timeout_s:g} s: {missing}"
    if protocol_version is not None and protocol_version >= 0:
        text += f" (CRTP protocol version {protocol_version})"
    return LinkError(text)


def wrong_protocol(uri: str, version: int) -> LinkError:
    if version < 0:
        return LinkError(f"{uri}: wrong protocol version: the link answered but not as a Crazyflie "
                         "(no 'Bitcraze Crazyflie' in its link-source reply)")
    return LinkError(f"{uri}: wrong protocol version: the Crazyflie speaks CRTP protocol version {version}, "
                     f"the driver needs {MIN_PROTOCOL_VERSION} or later (update its firmware)")


def translate(exc: BaseException, command: str) -> HailError:
    """A cflib exception as the HAIL error a caller sees."""
    if isinstance(exc, HailError):
        return exc
    if isinstance(exc, TimeoutError):
        return LinkError(f"{command}: no answer in time")
    text = str(exc) or type(exc).__name__
    if isinstance(exc, (ConnectionError, OSError)):
        return LinkError(f"{command}: {text}")
    if isinstance(exc, KeyError):  # cflib: a log or param name not in the TOC
        return CommandRejected(Reason.UNSUPPORTED, f"not in the Crazyflie's TOC: {text}", command)
    if isinstance(exc, AttributeError) and "log configuration" in text:
        return CommandRejected(Reason.INVALID, text, command)
    return DriverError(f"{command}: {type(exc).__name__}: {text}")


# High-level commander commands (crtp_commander_high_level.c) and their answers: the firmware
# echoes the first three bytes of the command with the result in the fourth.
HL_STOP, HL_TAKEOFF_2, HL_LAND_2, HL_GO_TO_2 = 3, 7, 8, 12
_HL_WORDS = {
    1: {HL_TAKEOFF_2: "the planner refuses a takeoff unless it is stopped (it is flying or taking off already)",
        HL_LAND_2: "the planner refuses to land (it is landing already)"},
    errno.EBUSY: "the high-level commander is blocked (EBUSY)",
    errno.ENOEXEC: "the firmware does not know this high-level command (ENOEXEC)",
    errno.EINVAL: "the firmware found the command malformed (EINVAL)",
}


def hl_refusal(command: str, cmd: int, ret: int) -> CommandRejected:
    """The high-level commander's non-zero answer ``ret`` to command byte ``cmd``."""
    words = _HL_WORDS.get(ret)
    if isinstance(words, dict):
        words = words.get(cmd)
    if words is None:
        name = errno.errorcode.get(ret)
        words = f"the high-level commander answered {ret}" + (f" ({name}: {os.strerror(ret)})" if name else "")
    reason = Reason.UNSUPPORTED if ret == errno.ENOEXEC else Reason.INVALID if ret == errno.EINVAL \
        else Reason.VEHICLE_REJECTED
    return CommandRejected(reason, words, command)
