"""PX4 flight modes: main/sub mode numbers, the HEARTBEAT ``custom_mode`` encoding, names and base_mode flags.

PX4 packs its mode into the 32-bit ``custom_mode`` as bytes: bits 16-23 hold the
main mode and bits 24-31 the sub mode (used by the AUTO main mode); the low 16
bits are zero. ``base_mode`` always carries MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.
"""

from __future__ import annotations

import enum

# MAV_MODE_FLAG bits (MAVLink common)
FLAG_CUSTOM_MODE_ENABLED = 1
FLAG_STABILIZE_ENABLED = 16
FLAG_GUIDED_ENABLED = 8
FLAG_AUTO_ENABLED = 4
FLAG_MANUAL_INPUT_ENABLED = 64
FLAG_SAFETY_ARMED = 128

# PX4 main modes
MAIN_MANUAL = 1
MAIN_ALTCTL = 2
MAIN_POSCTL = 3
MAIN_AUTO = 4
MAIN_ACRO = 5
MAIN_OFFBOARD = 6
MAIN_STABILIZED = 7

# PX4 sub modes of AUTO
SUB_AUTO_READY = 1
SUB_AUTO_TAKEOFF = 2
SUB_AUTO_LOITER = 3
SUB_AUTO_MISSION = 4
SUB_AUTO_RTL = 5
SUB_AUTO_LAND = 6
SUB_AUTO_FOLLOW_TARGET = 8
SUB_AUTO_PRECLAND = 9


class Mode(enum.Enum):
    """The modes the emulator knows, as (main, sub) pairs."""

    MANUAL = (MAIN_MANUAL, 0)
    ALTCTL = (MAIN_ALTCTL, 0)
    POSCTL = (MAIN_POSCTL, 0)
    ACRO = (MAIN_ACRO, 0)
    STABILIZED = (MAIN_STABILIZED, 0)
    OFFBOARD = (MAIN_OFFBOARD, 0)
    AUTO_TAKEOFF = (MAIN_AUTO, SUB_AUTO_TAKEOFF)
    AUTO_LOITER = (MAIN_AUTO, SUB_AUTO_LOITER)
    AUTO_MISSION = (MAIN_AUTO, SUB_AUTO_MISSION)
    AUTO_RTL = (MAIN_AUTO, SUB_AUTO_RTL)
    AUTO_LAND = (MAIN_AUTO, SUB_AUTO_LAND)
    AUTO_FOLLOW_TARGET = (MAIN_AUTO, SUB_AUTO_FOLLOW_TARGET)
    AUTO_PRECLAND = (MAIN_AUTO, SUB_AUTO_PRECLAND)

    @property
    def main(self) -> int:
        return self.value[0]

    @property
    def sub(self) -> int:
        return self.value[1]

    @property
    def label(self) -> str:
        """PX4's own name (``AUTO.LOITER``), as a ground station shows it."""
        return self.name.replace("AUTO_", "AUTO.", 1)

    @property
    def custom_mode(self) -> int:
        return (self.main << 16) | (self.sub << 24)

    @property
    def is_manual(self) -> bool:
        """Modes flown from stick input (MANUAL_CONTROL messages)."""
        return self.main in (MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_ACRO, MAIN_STABILIZED)

    def base_mode(self, armed: bool) -> int:
        flags = FLAG_CUSTOM_MODE_ENABLED | (FLAG_SAFETY_ARMED if armed else 0)
        if self.main in (MAIN_AUTO, MAIN_OFFBOARD):
            flags |= FLAG_AUTO_ENABLED | FLAG_GUIDED_ENABLED | FLAG_STABILIZE_ENABLED
        elif self.main == MAIN_POSCTL:
            flags |= FLAG_MANUAL_INPUT_ENABLED | FLAG_STABILIZE_ENABLED | FLAG_GUIDED_ENABLED
        elif self.main in (MAIN_ALTCTL, MAIN_STABILIZED):
            flags |= FLAG_MANUAL_INPUT_ENABLED | FLAG_STABILIZE_ENABLED
        else:
            flags |= FLAG_MANUAL_INPUT_ENABLED
        return flags


_BY_PAIR = {m.value: m for m in Mode}


def decode_custom_mode(custom_mode: int) -> Mode | None:
    """The mode a HEARTBEAT ``custom_mode`` names, or None."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    if main != MAIN_AUTO:
        sub = 0
    return _BY_PAIR.get((main, sub))


def mode_from_set_mode(base_mode: int, main: int, sub: int) -> Mode | None:
    """The mode a DO_SET_MODE / SET_MODE asks for (PX4's reading of its parameters), or None.

    With the custom-mode flag, ``main``/``sub`` are PX4 modes (AUTO with sub mode 0
    means MISSION). Without it, the standard base_mode flags choose a mode.
    """
    if base_mode & FLAG_CUSTOM_MODE_ENABLED:
        if main == MAIN_AUTO:
            return _BY_PAIR.get((MAIN_AUTO, sub or SUB_AUTO_MISSION))
        return _BY_PAIR.get((main, 0))
    if base_mode & FLAG_AUTO_ENABLED:
        return Mode.AUTO_MISSION
    if base_mode & FLAG_MANUAL_INPUT_ENABLED:
        if base_mode & FLAG_GUIDED_ENABLED:
            return Mode.POSCTL
        if base_mode & FLAG_STABILIZE_ENABLED:
            return Mode.STABILIZED
        return Mode.MANUAL
    return None
