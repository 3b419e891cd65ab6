"""The safety monitor: bounds checked on telemetry, not only when a command is given.

One ``SafetyMonitor`` per vehicle watches every sample the driver reports. A vehicle
outside the geofence (polygon and altitude band) by more than ``fence_margin_m`` for
``fence_for_s``, or faster than the speed limit (horizontal ground speed, and vertical
speed) by more than ``speed_margin_m_s`` for ``speed_for_s``, *trips*: its gate closes
with ``OUT_OF_BOUNDS`` or ``SPEED_LIMIT`` and a detail carrying the measured value, and
a recovery starts:

1. hold (brake) and wait until the vehicle is still;
2. if outside: fly to the nearest point inside the fence, inset by ``recovery_inset_m``,
   at the altitude clamped into the band;
3. fly to the vehicle's layer (``layer_m``; without one, the altitude clamped into the band);
4. hold; once inside, at the point and within the limit: ``safety_recovered``, and with
   ``resume`` Autonomy Mode goes back on if the gate is still closed by this trip.

Recovery commands take the vehicle's own ungated path, logged with path ``safety``, at
``recovery_speed_m_s`` lowered to the limits. The operator switching Autonomy Mode, or
sending a motion command, takes over: the recovery stops, and the monitor trips again
only once it has seen the vehicle within bounds.

Cost per sample: a few comparisons. While all is calm (watching, no window open), a sample
slow enough, in the band and in a disc well inside the polygon, or (a convex fence) inside
every edge's half-plane, needs no other look. Otherwise the polygon is tested only when the
vehicle has left the disc about the last tested point in which it cannot be outside (its
clearance from the boundary plus the trip distance of that instant; a new trip distance
forgets the disc).

What a driver does not report is not seen: the simulator reports at every plan change and
arrival (and periodically with ``telemetry_period_s``); a condition that began is looked at
again when its window ends, with the state at that instant.
"""

from __future__ import annotations

import asyncio
import functools
import math
from dataclasses import dataclass
from typing import Any

from . import clock, geometry
from .errors import CommandCancelled, HailError, Reason
from .types import Telemetry, Vec3
from .vloop import running_loop

RETRIP_SLACK_M = 1.0  # while recovering, only a vehicle pushed this much farther out trips again
STOP_TIMEOUT_S = 20.0  # from the brake to a standstill
STOPPED_M_S = 0.3  # a braked vehicle is still (a noisy velocity estimate is not quite zero)
LEG_SLACK_S = 15.0  # a recovery leg may take this much longer than distance / speed
LEG_FACTOR = 2.0
LEG_MIN_TOLERANCE_M = 0.3  # a recovery leg is flown to within half the inset, or this
# A takeoff and a landing: the autopilot flies the vertical on its own (its climb and descent
# rates), and the vehicle rises from or sinks to the ground through the bottom of the altitude band.
TAKEOFF_NEAR_M = 0.5  # a takeoff's climb is over this close to its altitude


@dataclass(frozen=True)
class SafetySettings:
    """The ``world.safety`` section (hail.config.SafetyConfig), as the monitor uses it."""

    enabled: bool = True
    fence_margin_m: float = 0.0
    fence_for_s: float = 0.3
    speed_margin_m_s: float = 0.3
    speed_for_s: float = 1.0
    recovery_inset_m: float = 1.0
    recovery_speed_m_s: float = 1.0
    recovery_tolerance_m: float = 1.0
    resume: bool = True


@dataclass(frozen=True)
class Trip:
    reason: Reason
    detail: str
    value: float  # the measured value: metres outside, or m/s
    limit: float  # what it was measured against (the margin, or the limit plus the margin)


def _clearance_m(polygon, x: float, y: float) -> tuple[float, float, float]:
    """Distance from (x, y) to the polygon's boundary, and the nearest boundary point."""
    best = math.inf
    bx = by = 0.0
    n = len(polygon)
    for i in range(n):
        x1, y1 = polygon[i]
        x2, y2 = polygon[(i + 1) % n]
        dx, dy = x2 - x1, y2 - y1
        ll = dx * dx + dy * dy
        t = 0.0 if ll == 0 else max(0.0, min(1.0, ((x - x1) * dx + (y - y1) * dy) / ll))
        qx, qy = x1 + t * dx, y1 + t * dy
        d = math.hypot(x - qx, y - qy)
        if d < best:
            best, bx, by = d, qx, qy
    return best, bx, by


def _half_planes(polygon) -> tuple[tuple[float, float, float], ...]:
    """(nx, ny, k) per edge of a convex polygon: nx * x + ny * y - k is the signed distance of
    (x, y) from the edge's line, positive inside."""
    from .geometry import signed_area

    sign = 1.0 if signed_area(polygon) >= 0 else -1.0
    out = []
    n = len(polygon)
    for i in range(n):
        (x1, y1), (x2, y2) = polygon[i], polygon[(i + 1) % n]
        length = math.hypot(x2 - x1, y2 - y1)
        if length == 0:
            continue
        nx, ny = -(y2 - y1) / length * sign, (x2 - x1) / length * sign
        out.append((nx, ny, nx * x1 + ny * y1))
    return tuple(out)


def _least_distance_m(planes, x: float, y: float) -> float:
    """``min`` of the signed distances of (x, y) from the half-planes' lines (the same value and the
    same NaN rule as the builtin over a generator: the first value, replaced by any smaller one)."""
    nx, ny, k = planes[0]
    c = nx * x + ny * y - k
    for nx, ny, k in planes:
        d = nx * x + ny * y - k
        if d < c:
            c = d
    return c


def _fence_shape(polygon, convex: bool):
    """``(half-planes or None, core disc)`` of a fence polygon, computed once per distinct polygon: a
    sweep builds the same fence for every vehicle of every run. The key tells a zero's sign apart
    (the results are floats, and -0.0 == 0.0 as a key)."""
    signs = tuple(math.copysign(1.0, c) for p in polygon for c in p)
    return _fence_shape_of(tuple(polygon), signs, convex)


@functools.lru_cache(maxsize=64)
def _fence_shape_of(polygon, signs, convex: bool):
    return (_half_planes(polygon) if convex else None), _core_disc(polygon)


def _core_disc(poly) -> tuple[float, float, float]:
    """(x, y, radius): a disc about the vertices' mean that lies inside the polygon (radius -inf
    when the mean is outside, as it can be for a concave fence)."""
    cx, cy = sum(p[0] for p in poly) / len(poly), sum(p[1] for p in poly) / len(poly)
    inside = geometry.contains(poly, (cx, cy))
    return cx, cy, _clearance_m(poly, cx, cy)[0] if inside else -math.inf


def _inward_normal(polygon, qx: float, qy: float) -> tuple[float, float]:
    """The inward unit normal of the edge nearest to boundary point q."""
    from .geometry import signed_area

    n = len(polygon)
    sign = 1.0 if signed_area(polygon) >= 0 else -1.0  # counter-clockwise: inside is on the left
    best, nx, ny = math.inf, 0.0, 0.0
    for i in range(n):
        x1, y1 = polygon[i]
        x2, y2 = polygon[(i + 1) % n]
        d, _, _ = _clearance_m(((x1, y1), (x2, y2)), qx, qy)
        length = math.hypot(x2 - x1, y2 - y1)
        if d < best and length > 0:
            best, nx, ny = d, -(y2 - y1) / length * sign, (x2 - x1) / length * sign
    return nx, ny


def outside_m(fence, p) -> float:
    """How far ``p`` is outside ``fence`` (0 inside): distance to the fence's prism."""
    dz = max(fence.altitude_min_m - p[2], p[2] - fence.altitude_max_m, 0.0)
    dxy = 0.0 if fence.contains((p[0], p[1], min(max(p[2], fence.altitude_min_m), fence.altitude_max_m))) \
        else _clearance_m(fence.polygon, p[0], p[1])[0]
    return math.hypot(dxy, dz)


def recovery_point(fence, p, inset_m: float) -> Vec3:
    """The nearest point to ``p`` at least ``inset_m`` inside the fence's polygon (as near as a few
    trials along the inward direction find), at p's altitude clamped into the band (inset too,
    when the band is wide enough)."""
    lo, hi = fence.altitude_min_m, fence.altitude_max_m
    if hi - lo > 2 * inset_m:
        lo, hi = lo + inset_m, hi - inset_m
    else:
        lo = hi = (lo + hi) / 2
    z = min(max(p[2], lo), hi)
    poly = fence.polygon
    inside = fence.contains((p[0], p[1], z))
    c, qx, qy = _clearance_m(poly, p[0], p[1])
    if inside and c >= inset_m:
        return Vec3(p[0], p[1], z)
    if c > 1e-9:
        k = 1.0 if inside else -1.0  # from the boundary point, towards the inside
        ux, uy = k * (p[0] - qx) / c, k * (p[1] - qy) / c
    else:
        ux, uy = _inward_normal(poly, qx, qy)
    def deep_enough(d: float) -> bool:
        x, y = qx + ux * d, qy + uy * d
        return fence.contains((x, y, z)) and _clearance_m(poly, x, y)[0] >= inset_m * (1 - 1e-6)

    # At a corner the inset point lies farther along the inward direction than inset_m: the
    # first of a few steps that is deep enough, then bisected back towards the boundary.
    below = 0.0
    for step in (1.0, 1.5, 2.0, 3.0, 4.0):
        d = inset_m * step
        if deep_enough(d):
            lo_d, hi_d = max(below, inset_m), d
            for _ in range(40 if d > inset_m else 0):
                mid = (lo_d + hi_d) / 2
                lo_d, hi_d = (lo_d, mid) if deep_enough(mid) else (mid, hi_d)
            return Vec3(qx + ux * hi_d, qy + uy * hi_d, z)
        below = d
    # A fence too narrow for the inset: the deepest point found along the way.
    for frac in (0.5, 0.25, 0.1, 0.01):
        x, y = qx + ux * inset_m * frac, qy + uy * inset_m * frac
        if fence.contains((x, y, z)):
            return Vec3(x, y, z)
    return fence.clip((p[0], p[1], z))


class _Window:
    """A condition that must hold for ``for_s`` before it counts."""

    __slots__ = ("for_s", "since_s", "timer")

    def __init__(self, for_s: float):
        self.for_s = for_s
        self.since_s: float | None = None
        self.timer: asyncio.TimerHandle | None = None

    def clear(self) -> None:
        self.since_s = None
        if self.timer is not None:
            self.timer.cancel()
            self.timer = None


class SafetyMonitor:
    """The watcher of one vehicle (``vehicle.safety_monitor``); ``on_sample`` is called with every sample."""

    def __init__(self, vehicle: Any, settings: SafetySettings):  # a hail.vehicle.Vehicle, which owns this
        self._v = vehicle
        self.settings = s = settings
        lim = vehicle.bounds.limits
        self._fence = fence = vehicle.bounds.geofence
        # A convex fence: per edge its inward unit normal and offset, so that one pass over the edges
        # gives both "inside" and the clearance (the least signed distance to an edge's line).
        # And a disc well inside the polygon, fixed: in it a vehicle is inside whatever its path.
        self._half_planes, self._core = _fence_shape(fence.polygon, fence.convex) if fence is not None \
            else (None, (0.0, 0.0, -math.inf))
        # The fast path's bounds: within them a sample needs no other look while all is calm.
        core_m = self._core[2] + s.fence_margin_m
        self._calm_xy2 = core_m * core_m if core_m > 0 else (math.inf if fence is None else -1.0)
        self._calm_z = (fence.altitude_min_m - s.fence_margin_m, fence.altitude_max_m + s.fence_margin_m) \
            if fence is not None else (-math.inf, math.inf)
        self._calm = False  # watching, no window open, not suppressed: the fast path may answer
        self._h_limit = lim.max_speed_m_s
        self._v_limit = lim.max_vertical_speed_m_s
        self._h_trip = lim.max_speed_m_s + s.speed_margin_m_s  # inf without a limit
        self._h_trip2 = self._h_trip * self._h_trip
        self._v_trip = lim.max_vertical_speed_m_s + s.speed_margin_m_s
        self._fence_trip_m = s.fence_margin_m  # raised while recovering (RETRIP_SLACK_M)
        self._safe_xy: tuple[float, float, float] | None = None  # (x, y, radius^2): cannot be outside in there
        self._fence_win = _Window(s.fence_for_s)
        self._speed_win = _Window(s.speed_for_s)
        self._fence_value = 0.0
        self._speed_value = (0.0, "")
        self.watching = False
        self.recovering = False
        self._braking = False  # the recovery's brake: no trip until it has stopped
        self._suppressed = False  # after a takeover or a failed recovery: until seen within bounds
        self._task: asyncio.Task | None = None
        self._tasks: set[asyncio.Task] = set()
        self._closed_epoch: int | None = None  # the gate epoch this monitor's trip closed
        self.trips: list[Trip] = []

    # -- lifecycle -------------------------------------------------------------
    def start(self) -> None:
        self.watching = True
        self._update_calm()

    def _update_calm(self) -> None:
        self._calm = (self.watching and not self._suppressed and self._fence_win.since_s is None
                      and self._speed_win.since_s is None)

    async def stop(self) -> None:
        """Stop watching and recovering; returns once every task of the monitor has ended."""
        self.watching = self._calm = False
        self._fence_win.clear()
        self._speed_win.clear()
        self._cancel_recovery()
        while self._tasks:
            await asyncio.gather(*tuple(self._tasks), return_exceptions=True)

    def operator_took_over(self) -> bool:
        """The operator decides now: stop recovering (True if it was); trip again only once seen
        within bounds."""
        was = self._task is not None
        if was:
            self._emit("safety_takeover", "the operator took over: recovery stopped")
            self._suppressed = True
            self._calm = False
        self._cancel_recovery()
        return was

    # -- watching --------------------------------------------------------------
    def on_sample(self, tel: Telemetry) -> None:
        if self._calm and tel.in_air and tel.position_known and tel.connected:
            # The usual sample, in a few comparisons: slow enough, in the band, in the core disc.
            v, p = tel.velocity, tel.position
            if v.x * v.x + v.y * v.y <= self._h_trip2 and abs(v.z) <= self._v_trip:
                z_lo, z_hi = self._calm_z
                if z_lo <= p.z <= z_hi:
                    x, y = p.x, p.y
                    dx, dy = x - self._core[0], y - self._core[1]
                    if dx * dx + dy * dy < self._calm_xy2:
                        return
                    planes = self._half_planes
                    if planes is not None:
                        # A convex fence: inside every edge's half-plane is what ``_outside`` calls
                        # inside (its least signed distance >= -1e-9), and in the band it is then
                        # not out; any other answer (NaN included) takes the general path.
                        for nx, ny, k in planes:
                            if not nx * x + ny * y - k >= -1e-9:
                                break
                        else:
                            return
        if not (self.watching and tel.in_air and tel.position_known and tel.connected):
            if not self.watching:
                return
            # On the ground (or blind) nothing can be brought back.
            if self._fence_win.since_s is not None or self._speed_win.since_s is not None:
                self._fence_win.clear()
                self._speed_win.clear()
            return
        self._judge(tel, clock.now())
        self._update_calm()

    def _judge(self, tel: Telemetry, now_s: float) -> None:
        own_vertical = self._own_vertical(tel.position.z)
        fast = self._too_fast(tel.velocity, own_vertical)
        out = self._fence is not None and self._outside(tel.position, own_vertical)
        if not (fast or out or self._suppressed or self._braking or self._speed_win.since_s is not None
                or self._fence_win.since_s is not None):
            return  # the usual sample: within bounds, nothing pending
        if self._suppressed or self._braking:
            if fast or out:
                return
            self._suppressed = False
        self._step(self._speed_win, fast, now_s, self._trip_speed)
        self._step(self._fence_win, out, now_s, self._trip_fence)

    def _own_vertical(self, z_m: float) -> bool:
        """Is the autopilot flying the vertical on its own: landing, or climbing to a takeoff's
        altitude (until within TAKEOFF_NEAR_M of it)?"""
        v = self._v
        if v.last_motion == "land":
            return True
        if v.last_motion == "takeoff":
            return z_m < v.last_motion_args.get("altitude_m", math.inf) - TAKEOFF_NEAR_M
        return False

    def _too_fast(self, vel: Vec3, own_vertical: bool) -> bool:
        h2 = vel.x * vel.x + vel.y * vel.y
        if h2 > self._h_trip2:
            self._speed_value = (math.sqrt(h2), "ground")
            return True
        if not own_vertical and abs(vel.z) > self._v_trip:
            self._speed_value = (abs(vel.z), "vertical")
            return True
        return False

    def _outside(self, p: Vec3, own_vertical: bool) -> bool:
        fence = self._fence
        trip_m = self._fence_trip_m
        z_out = 0.0
        if not own_vertical:
            z_out = max(fence.altitude_min_m - p.z, p.z - fence.altitude_max_m, 0.0)
        cx, cy, core_m = self._core
        dx, dy = p.x - cx, p.y - cy
        reach_m = core_m + trip_m
        if reach_m > 0 and dx * dx + dy * dy < reach_m * reach_m:  # the cheapest test first
            if z_out <= trip_m:
                return False
            self._fence_value = z_out
            return True
        safe = self._safe_xy
        if safe is not None:
            dx, dy = p.x - safe[0], p.y - safe[1]
            if dx * dx + dy * dy < safe[2]:  # horizontally it cannot be outside by the margin
                if z_out <= trip_m:
                    return False
                self._fence_value = z_out
                return True
        planes = self._half_planes
        if planes is not None:
            x, y = p.x, p.y
            c = _least_distance_m(planes, x, y)
            inside = c >= -1e-9
            if not inside:
                c = _clearance_m(fence.polygon, x, y)[0]
        else:
            zc = min(max(p.z, fence.altitude_min_m), fence.altitude_max_m)
            c = _clearance_m(fence.polygon, p.x, p.y)[0]
            inside = fence.contains((p.x, p.y, zc))
        if inside:
            r = c + trip_m
            self._safe_xy = (p.x, p.y, r * r)
            d = z_out
        else:
            self._safe_xy = None
            d = math.hypot(c, z_out)
        if d <= trip_m:
            return False
        self._fence_value = d
        return True

    def _set_fence_trip_m(self, trip_m: float) -> None:
        """How far out a vehicle must be to trip; the disc of ``_safe_xy`` was sized with the old distance."""
        self._fence_trip_m = trip_m
        self._safe_xy = None

    def _step(self, win: _Window, bad: bool, now_s: float, trip) -> None:
        if not bad:
            if win.since_s is not None:
                win.clear()
            return
        if win.since_s is None:
            win.since_s = now_s
            if win.for_s > 0:
                # Look again when the window ends, with the state of that instant (a driver may
                # report nothing in between).
                win.timer = running_loop().call_later(win.for_s, self._recheck, win)
                return
        if now_s - win.since_s >= win.for_s - 1e-9:  # (the timer's instant, less rounding)
            duration_s = now_s - win.since_s
            win.clear()
            trip(duration_s)

    def _recheck(self, win: _Window) -> None:
        win.timer = None
        tel = self._v._telemetry_now()
        if tel is None or not self.watching:
            return
        self.on_sample(tel)

    # -- tripping --------------------------------------------------------------
    def _trip_speed(self, duration_s: float) -> None:
        value, kind = self._speed_value
        limit = self._h_limit if kind == "ground" else self._v_limit
        detail = (f"{kind} speed {value:.2f} m/s for {duration_s:.1f} s, limit {limit:g} m/s "
                  f"+ margin {self.settings.speed_margin_m_s:g}")
        self._trip(Trip(Reason.SPEED_LIMIT, detail, value, limit + self.settings.speed_margin_m_s))

    def _trip_fence(self, duration_s: float) -> None:
        p = self._v.position
        value = self._fence_value
        detail = f"{value:.2f} m outside the geofence at ({p.x:.1f}, {p.y:.1f}, {p.z:.1f})"
        if duration_s > 0:
            detail += f" for {duration_s:.1f} s"
        self._trip(Trip(Reason.OUT_OF_BOUNDS, detail, value, self.settings.fence_margin_m))
        self._set_fence_trip_m(max(self.settings.fence_margin_m, value + RETRIP_SLACK_M))

    def _trip(self, trip: Trip) -> None:
        v = self._v
        self.trips.append(trip)
        self._fence_win.clear()
        self._speed_win.clear()
        v._emit("event", {"vehicle": v.id, "event": "safety_trip", "detail": trip.detail,
                          "reason": trip.reason.value, "value": round(trip.value, 3),
                          "limit": round(trip.limit, 3)})
        was_on = v.gate.on
        v._close_gate(trip.reason, trip.detail, hold=False)  # the recovery's hold is the next command
        if was_on:
            self._closed_epoch = v.gate.epoch
        restart = self._task is not None
        self._cancel_recovery()
        previous = tuple(self._tasks)
        self.recovering = True
        task = asyncio.get_running_loop().create_task(self._recover(trip, previous, restart),
                                                      name=f"hail-safety-{v.id}")
        self._task = task
        self._tasks.add(task)
        task.add_done_callback(self._ended)

    def _ended(self, task: asyncio.Task) -> None:
        self._tasks.discard(task)
        if self._task is task:
            self._task = None
            self.recovering = self._braking = False
            self._set_fence_trip_m(self.settings.fence_margin_m)

    def _cancel_recovery(self) -> None:
        task, self._task = self._task, None
        self.recovering = self._braking = False
        self._set_fence_trip_m(self.settings.fence_margin_m)
        if task is not None:
            task.cancel()

    def _emit(self, event: str, detail: str, **extra) -> None:
        v = self._v
        v._emit("event", {"vehicle": v.id, "event": event, "detail": detail, **extra})

    # -- recovering ------------------------------------------------------------
    async def _recover(self, trip: Trip, previous: tuple, restart: bool) -> None:
        v = self._v
        if previous:  # a recovery this trip restarts: it has unwound before this one commands
            await asyncio.gather(*previous, return_exceptions=True)
        self._emit("safety_recovery", f"{'restarted' if restart else 'started'} after {trip.reason.value}: "
                   f"{trip.detail}", reason=trip.reason.value)
        step = "hold"
        try:
            self._braking = True
            await v.safety_command(v.orders.hold)
            step = "brake"
            await self._settle(STOP_TIMEOUT_S)
            self._braking = False
            goal = None
            fence = self._fence
            here = v.position
            if fence is not None:  # from here only a vehicle pushed farther out trips again
                self._set_fence_trip_m(max(self.settings.fence_margin_m, outside_m(fence, here) + RETRIP_SLACK_M))
            if fence is not None and (trip.reason is Reason.OUT_OF_BOUNDS or outside_m(fence, here) > 0):
                step = "return inside"
                goal = recovery_point(fence, here, self.settings.recovery_inset_m)
                await self._fly(goal)
                layer = getattr(v, "layer_m", None)
                z = goal.z if layer is None else min(max(layer, fence.altitude_min_m), fence.altitude_max_m)
                if abs(z - goal.z) > 1e-9:
                    step = "return to layer"
                    goal = Vec3(goal.x, goal.y, z)
                    await self._fly(goal)
                step = "hold"
                await v.safety_command(v.orders.hold)
            step = "settle"
            await self._back(goal)
        except CommandCancelled:
            return  # a newer command (the operator's, the run's stop) decides
        except (HailError, TimeoutError) as exc:
            self._suppressed = True  # no storm of trips for a vehicle that cannot be brought back
            self._calm = False
            self._emit("safety_recovery_failed", f"{step}: {exc}", reason=trip.reason.value)
            return
        self._emit("safety_recovered", f"back after {trip.reason.value} at "
                   f"({v.position.x:.1f}, {v.position.y:.1f}, {v.position.z:.1f})", reason=trip.reason.value)
        self._resume()

    def _speed_ok(self, vel: Vec3) -> bool:
        return vel.x * vel.x + vel.y * vel.y <= self._h_limit * self._h_limit and abs(vel.z) <= self._v_limit

    async def _settle(self, timeout_s: float) -> None:
        still_m_s = min(STOPPED_M_S, self._h_limit, self._v_limit)

        def still(s) -> bool:
            vel = s.velocity
            return vel.x * vel.x + vel.y * vel.y <= still_m_s * still_m_s and abs(vel.z) <= still_m_s

        await self._v.wait_until(still, timeout_s)

    def _speed_to(self, here: Vec3, goal: Vec3) -> float:
        """The recovery speed, within the limits, the vertical one along this path included."""
        speed = min(self.settings.recovery_speed_m_s, self._h_limit)
        dz, dist = abs(goal.z - here.z), goal.dist(here)
        if dz > 0 and math.isfinite(self._v_limit):
            speed = min(speed, self._v_limit * dist / dz * (1 - 1e-9))
        return speed

    async def _fly(self, goal: Vec3) -> None:
        v = self._v
        here = v.position
        dist = goal.dist(here)
        if dist <= 1e-6:
            return
        speed = self._speed_to(here, goal)
        await v.safety_command(lambda: v.orders.goto(goal, speed))
        # Closer than "back" needs: the hold that follows must not stop it short, on the fence's edge.
        tol = min(self.settings.recovery_tolerance_m, max(self.settings.recovery_inset_m / 2, LEG_MIN_TOLERANCE_M))
        await v.wait_until(lambda s: s.position.dist(goal) <= tol, dist / speed * LEG_FACTOR + LEG_SLACK_S)

    async def _back(self, goal: Vec3 | None) -> None:
        fence, tol = self._fence, self.settings.recovery_tolerance_m

        def back(s) -> bool:
            if not self._speed_ok(s.velocity):
                return False
            if fence is not None and outside_m(fence, s.position) > 0:
                return False
            return goal is None or s.position.dist(goal) <= tol

        await self._v.wait_until(back, STOP_TIMEOUT_S)

    def _resume(self) -> None:
        v = self._v
        epoch, self._closed_epoch = self._closed_epoch, None
        if not self.settings.resume or epoch is None or v.gate.on or v.gate.epoch != epoch:
            return  # not closed by this trip, or someone changed it since
        reason, detail = v.readiness()
        if reason is not None:
            self._emit("safety_resume_refused", f"{reason.value}: {detail}")
            return
        v.resume_autonomy()
