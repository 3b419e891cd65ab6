"""Log blocks as ``hail.Telemetry`` samples, and the link watchdog.

Two log blocks at the telemetry rate (one block holds at most 26 bytes): the pose block
(stateEstimate position and velocity) makes a sample each time it arrives; the status block
(yaw, battery voltage, supervisor state) updates what the samples carry and makes one when the
supervisor state changes, so the agent sees arming and landing at once. Silence longer than
``link_timeout_s`` makes a ``connected=False`` sample: the agent's gate reports LINK_LOST.
"""

from __future__ import annotations

import asyncio
import math
from typing import Callable

from hail import clock
from hail.types import Telemetry, Vec3

from .results import Supervisor

NAN3 = Vec3(math.nan, math.nan, math.nan)
POSE_BLOCK = "hail_pose"
STATUS_BLOCK = "hail_status"
POSE_VARIABLES = [(f"stateEstimate.{v}", "float") for v in ("x", "y", "z", "vx", "vy", "vz")]
STATUS_VARIABLES = [("stateEstimate.yaw", "float"), ("pm.vbat", "float"), ("supervisor.info", "uint16_t")]
# A one-cell LiPo: about 4.2 V full; the firmware warns at 3.2 V and cuts at 3.0 V (pm_stm32f4.c)
VBAT_EMPTY_V, VBAT_FULL_V = 3.0, 4.2
MIN_RATE_HZ, MAX_RATE_HZ = 4.0, 100.0  # cflib: period in 10 ms units, 1..254


def battery_fraction(vbat_v: float) -> float | None:
    """A one-cell LiPo's voltage as a charge fraction, linear between empty and full."""
    if not math.isfinite(vbat_v) or vbat_v <= 0:
        return None
    return min(1.0, max(0.0, (vbat_v - VBAT_EMPTY_V) / (VBAT_FULL_V - VBAT_EMPTY_V)))


def period_ms(rate_hz: float) -> int:
    """A log block's period for ``rate_hz``, in what cflib accepts (10 ms steps, 10..2540 ms)."""
    rate_hz = min(MAX_RATE_HZ, max(MIN_RATE_HZ, rate_hz))
    return max(10, int(round(1000.0 / rate_hz / 10.0)) * 10)


class Feed:
    """The newest state of one Crazyflie from its log blocks; ``on_sample`` gets each ``Telemetry``."""

    def __init__(self, link_timeout_s: float, on_sample: Callable[[Telemetry], None],
                 on_link: Callable[[bool, str], None],
                 position_ok: Callable[[], bool] = lambda: True):
        self.link_timeout_s = link_timeout_s
        self._on_sample = on_sample
        self._on_link = on_link
        self._position_ok = position_ok  # an outside word on the estimate (fresh motion capture)
        self.position: Vec3 = NAN3
        self.velocity = Vec3()
        self.yaw_deg = 0.0
        self.battery: float | None = None
        self.vbat_v = math.nan
        self.supervisor: Supervisor | None = None
        self.target: Vec3 | None = None  # set by the driver while it flies a goto
        self.heard_s = -math.inf
        self.position_time_s = -math.inf
        self.connected = False
        self.samples = 0
        self._heard_before = False
        self._watchdog: asyncio.TimerHandle | None = None
        self.errors: list[str] = []  # log block errors the firmware reported

    @property
    def armed(self) -> bool:
        return self.supervisor is not None and self.supervisor.armed

    @property
    def in_air(self) -> bool:
        return self.supervisor is not None and self.supervisor.flying

    @property
    def complete(self) -> bool:
        """Both blocks have arrived: a position and the supervisor's state."""
        return self.position.is_finite() and self.supervisor is not None

    # -- lifecycle -----------------------------------------------------------
    def start(self) -> None:
        self._arm_watchdog()

    def stop(self) -> None:
        if self._watchdog is not None:
            self._watchdog.cancel()
            self._watchdog = None

    def _arm_watchdog(self, delay_s: float | None = None) -> None:
        delay_s = self.link_timeout_s / 4 if delay_s is None else delay_s
        self._watchdog = asyncio.get_running_loop().call_later(delay_s, self._check_link)

    def _check_link(self) -> None:
        silent_s = clock.now() - self.heard_s
        if self.connected and silent_s > self.link_timeout_s:
            self.link_down(f"no telemetry for {silent_s:.1f} s (limit {self.link_timeout_s:g} s)")
        # the next look just after the limit would be passed, so a silence is told at once
        due_s = self.link_timeout_s - silent_s + 0.002 if self.connected else self.link_timeout_s / 4
        self._arm_watchdog(min(self.link_timeout_s / 4, max(0.005, due_s)))

    def link_down(self, detail: str) -> None:
        if self.connected:
            self.connected = False
            self._on_link(False, detail)
            self.emit()

    def _heard(self) -> None:
        self.heard_s = clock.now()
        if not self.connected:
            self.connected = True
            if self._heard_before:
                self._on_link(True, "telemetry resumed")
            self._heard_before = True

    # -- samples ---------------------------------------------------------------
    def sample(self) -> Telemetry:
        sup = self.supervisor
        return Telemetry(
            time_s=self.position_time_s if math.isfinite(self.position_time_s) else clock.now(),
            position=self.position, velocity=self.velocity, yaw_deg=self.yaw_deg,
            armed=self.armed, in_air=self.in_air, connected=self.connected,
            position_known=self.position.is_finite() and self._position_ok(),
            battery_fraction=self.battery, mode=sup.mode() if sup is not None else "",
            target=self.target)

    def emit(self) -> None:
        if self.complete:
            self._on_sample(self.sample())

    def on_block(self, name: str, timestamp_ms: int, values: dict) -> None:
        """One log packet (on the loop's thread)."""
        self._heard()
        if name == POSE_BLOCK:
            p = Vec3(values["stateEstimate.x"], values["stateEstimate.y"], values["stateEstimate.z"])
            self.position = p if p.is_finite() else NAN3
            v = Vec3(values["stateEstimate.vx"], values["stateEstimate.vy"], values["stateEstimate.vz"])
            self.velocity = v if v.is_finite() else Vec3()
            self.position_time_s = clock.now()
            self.samples += 1
            self.emit()
        elif name == STATUS_BLOCK:
            yaw = values["stateEstimate.yaw"]  # degrees, counter-clockwise from x: ENU already
            if math.isfinite(yaw):
                self.yaw_deg = yaw
            self.vbat_v = values["pm.vbat"]
            self.battery = battery_fraction(self.vbat_v)
            before = self.supervisor
            self.supervisor = Supervisor(int(values["supervisor.info"]))
            if before is None or before.bits != self.supervisor.bits:
                self.emit()

    def on_block_error(self, name: str, message: str) -> None:
        self.errors.append(f"log block {name}: {message}")
