"""MAVSDK telemetry subscriptions merged into ``hail.Telemetry`` samples, and link-loss detection.

One task per MAVSDK subscription keeps the newest value of each; every global position
(GLOBAL_POSITION_INT, 20 Hz from PX4 SITL) makes a sample, and so does every change of
armed, in-air, flight mode or health, so the agent sees those at once. Silence longer than
``link_timeout_s`` makes a ``connected=False`` sample: the agent's gate reports LINK_LOST.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import math
from typing import Callable

from hail import clock
from hail.frames import yaw_ned_to_enu_deg
from hail.types import Geodetic, Telemetry, Vec3

from .local_frame import LocalFrame

log = logging.getLogger(__name__)

NAN3 = Vec3(math.nan, math.nan, math.nan)
# A global/local pair re-ties the local frame only this slow: the two messages are not of
# exactly the same instant, and speed times that skew is the error.
FIX_MAX_SPEED_M_S = 0.3
STATUS_TEXTS_KEPT = 32
# STATUSTEXT severities (MAVSDK StatusTextType names) that can carry the reason of a refusal
REASON_SEVERITIES = frozenset({"WARNING", "ERROR", "CRITICAL", "ALERT", "EMERGENCY"})
# Two autopilots answering as one system id on one link (two SITLs or emulators on one port): MAVSDK
# merges them, and the position alternates between the two. No multicopter moves this fast, so jumps
# at this speed, this often, mean two vehicles, not one.
JUMP_SPEED_M_S = 100.0
JUMPS_TO_TELL = 3
JUMP_WINDOW_S = 3.0
REQUIRED = {"armed", "in_air", "flight_mode", "health"}  # heard before the first sample counts


class Feed:
    """The newest telemetry of one vehicle; ``on_sample`` gets each new ``Telemetry``."""

    def __init__(self, telemetry_plugin, local: LocalFrame, link_timeout_s: float,
                 on_sample: Callable[[Telemetry], None], on_link: Callable[[bool, str], None],
                 on_mode: Callable[[str], None]):
        self._t = telemetry_plugin
        self.local = local
        self.link_timeout_s = link_timeout_s
        self._on_sample = on_sample
        self._on_link = on_link
        self._on_mode = on_mode
        self.position: Vec3 = NAN3  # run frame ENU
        self.velocity = Vec3()
        self.yaw_ned_deg = 0.0
        self.armed = self.in_air = False
        self.mode = ""
        self.battery: float | None = None
        self.health_ok = False  # global, local and home position known
        self.home_amsl_m: float | None = None
        self.home_time_s = -math.inf  # clock.now() of the newest home position
        self.target: Vec3 | None = None  # set by the driver while it flies a goto
        self.texts: collections.deque[tuple[float, str, str]] = collections.deque(maxlen=STATUS_TEXTS_KEPT)
        self.position_time_s = -math.inf  # clock.now() of the newest global position
        self.heard_s = -math.inf  # clock.now() of the newest message of any kind
        self.connected = False
        self._heard_before = False  # the first message is not a link coming back
        self._global: tuple[float, Geodetic] | None = None
        self._tasks: list[asyncio.Task] = []
        self.heard: set[str] = set()  # subscriptions that have had an item
        self._watchdog: asyncio.TimerHandle | None = None
        self._jumps: list[float] = []  # times of impossible position jumps, recent ones
        self.duplicate: str | None = None  # why this link seems to carry two vehicles as one system

    # -- lifecycle -------------------------------------------------------------
    def start(self) -> None:
        handlers = {  # MAVSDK telemetry subscription name -> what to do with each item
            "position": self._position, "position_velocity_ned": self._local_position,
            "attitude_euler": self._attitude, "armed": self._armed, "in_air": self._in_air,
            "flight_mode": self._flight_mode, "battery": self._battery, "health": self._health,
            "home": self._home, "status_text": self._status_text,
        }
        loop = asyncio.get_running_loop()
        self._tasks = [loop.create_task(self._follow(name, getattr(self._t, f"subscribe_{name}"), handler),
                                        name=f"hail-mavsdk-{name}") for name, handler in handlers.items()]
        self._arm_watchdog()

    async def stop(self) -> None:
        if self._watchdog is not None:
            self._watchdog.cancel()
            self._watchdog = None
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)  # each generator unsubscribes
        self._tasks = []

    async def _follow(self, name: str, subscribe, handler) -> None:
        gen = subscribe()
        try:
            async for item in gen:
                self.heard_s = clock.now()
                self.heard.add(name)
                if not self.connected:
                    self._link(True, "telemetry resumed" if self._heard_before else "first telemetry")
                handler(item)
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # this stream is gone; the others and the link watchdog carry on
            log.warning("MAVSDK %s subscription ended: %r", name, exc)
        finally:
            await gen.aclose()

    # -- link watchdog ---------------------------------------------------------
    def _arm_watchdog(self) -> None:
        self._watchdog = asyncio.get_running_loop().call_later(self.link_timeout_s / 4, self._check_link)

    def _check_link(self) -> None:
        silent_s = clock.now() - self.heard_s
        if self.connected and silent_s > self.link_timeout_s:
            self._link(False, f"no telemetry for {silent_s:.1f} s (limit {self.link_timeout_s:g} s)")
        self._arm_watchdog()

    def _link(self, up: bool, detail: str) -> None:
        if self._heard_before:
            self._on_link(up, detail)
        self._heard_before = True
        self.connected = up
        self.emit()

    @property
    def complete(self) -> bool:
        """A position, the local frame, and the first word of every flag a sample carries."""
        return self.position.is_finite() and self.local.known and REQUIRED <= self.heard

    # -- samples ---------------------------------------------------------------
    def sample(self) -> Telemetry:
        return Telemetry(
            time_s=self.position_time_s if math.isfinite(self.position_time_s) else clock.now(),
            position=self.position, velocity=self.velocity, yaw_deg=yaw_ned_to_enu_deg(self.yaw_ned_deg),
            armed=self.armed, in_air=self.in_air, connected=self.connected,
            position_known=self.health_ok and self.position.is_finite() and self.local.known
            and self.duplicate is None,
            battery_fraction=self.battery, mode=self.mode, target=self.target)

    def emit(self) -> None:
        self._on_sample(self.sample())

    def _position(self, p) -> None:
        geo = Geodetic(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)
        if not all(math.isfinite(x) for x in geo):
            return
        now_s = clock.now()
        self._global = (now_s, geo)
        position = self.local.run_frame.to_enu(geo)
        self._note_jump(position, now_s)
        self.position = position
        self.position_time_s = now_s
        self.emit()

    def _note_jump(self, position: Vec3, now_s: float) -> None:
        if not self.position.is_finite():
            return
        jump_m, dt_s = position.dist(self.position), max(now_s - self.position_time_s, 1e-3)
        if jump_m > 1.0 and jump_m / dt_s > JUMP_SPEED_M_S:
            self._jumps = [t for t in self._jumps if now_s - t <= JUMP_WINDOW_S] + [now_s]
            if len(self._jumps) >= JUMPS_TO_TELL and self.duplicate is None:
                self.duplicate = f"two vehicles answer as one system (its position jumps {jump_m:.1f} m " \
                                 f"in {dt_s:.2f} s, back and forth): two autopilots on one port?"
                log.error("%s", self.duplicate)

    def _local_position(self, pv) -> None:
        p, v = pv.position, pv.velocity
        self.velocity = Vec3(v.east_m_s, v.north_m_s, -v.down_m_s)
        if self._global is None or (self.local.known and self.velocity.norm() > FIX_MAX_SPEED_M_S):
            return
        # The local position moved on since the global one was taken: carry it back.
        dt_s = clock.now() - self._global[0]
        self.local.fix(self._global[1], (p.north_m - v.north_m_s * dt_s, p.east_m - v.east_m_s * dt_s,
                                         p.down_m - v.down_m_s * dt_s))

    def _attitude(self, a) -> None:
        if math.isfinite(a.yaw_deg):
            self.yaw_ned_deg = a.yaw_deg

    def _armed(self, armed: bool) -> None:
        if armed != self.armed:
            self.armed = armed
            self.emit()

    def _in_air(self, in_air: bool) -> None:
        if in_air != self.in_air:
            self.in_air = in_air
            self.emit()

    def _flight_mode(self, mode) -> None:
        name = mode.name  # FlightMode is an IntEnum: its name is the mode
        if name != self.mode:
            self.mode = name
            self._on_mode(name)
            self.emit()

    def _battery(self, b) -> None:
        pct = b.remaining_percent  # MAVSDK: 0..100
        self.battery = min(1.0, max(0.0, pct / 100.0)) if math.isfinite(pct) else None

    def _health(self, h) -> None:
        ok = bool(h.is_global_position_ok and h.is_local_position_ok and h.is_home_position_ok)
        if ok != self.health_ok:
            self.health_ok = ok
            self.emit()

    def _home(self, home) -> None:
        if math.isfinite(home.absolute_altitude_m):
            self.home_amsl_m = home.absolute_altitude_m
            self.home_time_s = clock.now()

    def _status_text(self, st) -> None:
        self.texts.append((clock.now(), st.type.name, st.text))

    def words_since(self, t_s: float) -> str:
        """The vehicle's warnings and errors since ``t_s``, joined: the reasons PX4 gives for a refusal,
        without the informational chatter (its logger, its mission manager) sent meanwhile."""
        return "; ".join(text for when, severity, text in self.texts if when >= t_s and severity in REASON_SEVERITIES)
