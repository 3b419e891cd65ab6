"""The supervisor: arming, whether the motors may run, flying, locked, and its info bitfield.

After crazyflie-firmware's supervisor.c and its state machine, on a platform that requires
arming (``CONFIG_MOTORS_REQUIRE_ARMING``; ``auto_arm`` models the Crazyflie 2.x default
that arms by itself once the pre-flight checks pass):

- an arming request succeeds when it asks for the state already held, or asks to arm while
  the pre-flight checks pass (not locked); a disarm always succeeds, and in the air the
  motors stop;
- the motors run only when armed and not locked: before that the high-level commander
  plans a takeoff (and answers 0) but the vehicle stays on the ground;
- "is flying" is the motors above idle, kept for 2 s after they stop (the firmware's
  hysteresis); armed on the ground without flying for ``preflight_timeout_s`` (30 s)
  disarms, as does ``landed_timeout_s`` (3 s) after a flight ends;
- an emergency stop (localization or supervisor port, ``stabilizer.stop``, a missed
  emergency-stop watchdog) or a commander watchdog timeout in the air locks the system:
  motors off, no arming until a reboot.

``info_bits`` is ``supervisor.info`` as current firmware logs it (cflib
``cflib.crazyflie.supervisor`` decodes the same bits).
"""

from __future__ import annotations

from dataclasses import dataclass

CAN_BE_ARMED = 1 << 0
IS_ARMED = 1 << 1
IS_AUTO_ARMED = 1 << 2
CAN_FLY = 1 << 3
IS_FLYING = 1 << 4
IS_TUMBLED = 1 << 5
IS_LOCKED = 1 << 6
IS_CRASHED = 1 << 7
HL_CONTROL_ACTIVE = 1 << 8
HL_TRAJ_FINISHED = 1 << 9
HL_CONTROL_DISABLED = 1 << 10

IS_FLYING_HYSTERESIS_S = 2.0
EMERGENCY_STOP_WATCHDOG_S = 1.0


@dataclass
class Supervisor:
    auto_arm: bool = False
    preflight_timeout_s: float = 30.0
    landed_timeout_s: float = 3.0

    def __post_init__(self):
        self.armed = False
        self.locked = False
        self.lock_reason = ""
        self.armed_at_s: float | None = None  # when the vehicle became ready to fly
        self.motors_on_until_s: float | None = None  # last instant the motors were above idle
        self.landed_at_s: float | None = None  # when "is flying" last went false
        self.was_flying = False
        self.watchdog_fed_s: float | None = None  # emergency-stop watchdog: None until first notified

    # -- requests ----------------------------------------------------------------
    def can_arm(self) -> bool:
        return not self.locked and not self.armed

    def request_arming(self, do_arm: bool, t_s: float) -> bool:
        """The firmware's ``supervisorRequestArming``: True when the request is (or was) met."""
        if do_arm == self.armed:
            return True
        if do_arm and not self.can_arm():
            return False
        self.armed = do_arm
        self.armed_at_s = t_s if do_arm else None
        return True

    def lock(self, reason: str) -> None:
        self.locked, self.lock_reason = True, self.lock_reason or reason
        self.armed = False
        self.armed_at_s = None

    def feed_watchdog(self, t_s: float) -> None:
        self.watchdog_fed_s = t_s

    # -- state -------------------------------------------------------------------
    @property
    def motors_allowed(self) -> bool:
        return self.armed and not self.locked

    def motors_running(self, t_s: float) -> None:
        """The motors are above idle at ``t_s`` (the vehicle is in the air or climbing)."""
        self.motors_on_until_s = t_s

    def is_flying(self, t_s: float) -> bool:
        m = self.motors_on_until_s
        return m is not None and t_s - m < IS_FLYING_HYSTERESIS_S

    def update(self, t_s: float, in_air: bool) -> str | None:
        """Run the timeouts at ``t_s``; returns what happened ("disarmed: ...", "locked: ...") or None."""
        if self.auto_arm and not self.armed and not self.locked:
            self.request_arming(True, t_s)
        if in_air and self.motors_allowed:
            self.motors_running(t_s)
        if self.watchdog_fed_s is not None and t_s - self.watchdog_fed_s > EMERGENCY_STOP_WATCHDOG_S \
                and not self.locked:
            self.lock("emergency stop watchdog")
            return "locked: emergency stop watchdog"
        flying = self.is_flying(t_s)
        if self.was_flying and not flying:
            self.landed_at_s = t_s
        if flying:
            self.landed_at_s = None
        self.was_flying = flying
        if not self.armed or self.auto_arm:
            return None
        if self.landed_at_s is not None and t_s - self.landed_at_s > self.landed_timeout_s:
            self.request_arming(False, t_s)
            self.landed_at_s = None
            return "disarmed: landed timeout"
        if not flying and self.landed_at_s is None and self.armed_at_s is not None \
                and t_s - self.armed_at_s > self.preflight_timeout_s:
            self.request_arming(False, t_s)
            return "disarmed: preflight timeout"
        return None

    def info_bits(self, t_s: float, hl_active: bool, hl_finished: bool) -> int:
        bits = 0
        if not self.locked and not self.armed:
            bits |= CAN_BE_ARMED
        if self.armed:
            bits |= IS_ARMED
        if self.auto_arm:
            bits |= IS_AUTO_ARMED
        if self.motors_allowed:
            bits |= CAN_FLY
        if self.is_flying(t_s):
            bits |= IS_FLYING
        if self.locked:
            bits |= IS_LOCKED
        if hl_active:
            bits |= HL_CONTROL_ACTIVE
        if hl_finished:
            bits |= HL_TRAJ_FINISHED
        return bits
