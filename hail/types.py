"""Frozen value types: vectors, geodetic points, telemetry and agent state.

Positions and velocities are local ENU metres (x east, y north, z up) about the
configured geodetic origin unless a name says otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Callable, NamedTuple, TypeVar

T = TypeVar("T")


class Vec3(NamedTuple):
    """A local ENU vector in metres (or metres per second)."""

    x: float = 0.0  # east
    y: float = 0.0  # north
    z: float = 0.0  # up

    def __add__(self, o):  # type: ignore[override]
        return Vec3(self.x + o[0], self.y + o[1], self.z + o[2])

    def __sub__(self, o):
        return Vec3(self.x - o[0], self.y - o[1], self.z - o[2])

    def scale(self, k: float) -> "Vec3":
        return Vec3(self.x * k, self.y * k, self.z * k)

    def norm(self) -> float:
        return math.hypot(self.x, self.y, self.z)  # no overflow of the squares

    def norm_xy(self) -> float:
        return math.hypot(self.x, self.y)

    def dist(self, o) -> float:
        return math.hypot(self.x - o[0], self.y - o[1], self.z - o[2])

    def is_finite(self) -> bool:
        return all(math.isfinite(c) for c in self)


ZERO = Vec3()


class Geodetic(NamedTuple):
    """WGS84 latitude and longitude in degrees; ``alt_m`` in metres above mean sea level (AMSL).

    AMSL everywhere in the SDK, as MAVSDK (``absolute_altitude_m``), PX4 and ground stations
    report it; ``hail.frames.Frame`` turns it into an ellipsoid height for the geodesy.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0


@dataclass(frozen=True, slots=True)
class Telemetry:
    """What a driver reports about its vehicle; the agent turns it into a ``State``."""

    time_s: float  # clock.now() when the sample was valid
    position: Vec3  # local ENU metres
    velocity: Vec3 = ZERO
    yaw_deg: float = 0.0  # ENU heading: 0 = east, counter-clockwise positive
    armed: bool = False
    in_air: bool = False
    connected: bool = True
    position_known: bool = True
    battery_fraction: float | None = None  # 0..1, None when not reported
    mode: str = ""  # the vehicle's own flight-mode name, for display
    target: Vec3 | None = None  # where the vehicle itself is heading, if it says


@dataclass(frozen=True)
class State:
    """The agent's view of one vehicle at one instant (immutable).

    ``age_s`` is how old the underlying telemetry was when this state was taken.
    ``geodetic`` is computed on first use from the agent's frame.
    """

    vehicle_id: str
    time_s: float
    position: Vec3
    velocity: Vec3
    yaw_deg: float
    armed: bool
    in_air: bool
    connected: bool
    position_known: bool
    battery_fraction: float | None
    mode: str
    autonomy: bool
    ready: bool
    not_ready_reason: str
    target: Vec3 | None
    link_ok: bool
    age_s: float
    _frame: object = field(default=None, repr=False, compare=False)

    @property
    def geodetic(self) -> Geodetic:
        if self._frame is None:
            raise AttributeError("state has no frame to convert to geodetic coordinates")
        return self._frame.to_geodetic(self.position)  # type: ignore[attr-defined]

    @property
    def speed_m_s(self) -> float:
        return self.velocity.norm()

    def evolve(self, **changes) -> "State":
        return replace(self, **changes)


def fast_constructor(cls: type[T]) -> Callable[..., T]:
    """``cls(*values)`` (all fields, positionally) for a frozen dataclass, without the field-by-field
    ``object.__setattr__`` of its generated ``__init__`` (half its cost, on objects built for every
    sample or command). The same object results. A dataclass with ``__dict__`` gets it filled at once;
    a slotted one (its own slots, exactly its fields) has each slot set through its descriptor, in a
    function generated unrolled as dataclasses generate theirs. With a ``__post_init__``, or slots of
    another shape, this returns ``cls`` itself."""
    names = tuple(f.name for f in fields(cls))
    if hasattr(cls, "__post_init__"):
        return cls
    new = object.__new__
    own_slots = cls.__dict__.get("__slots__")
    if own_slots is None:
        if hasattr(cls, "__slots__"):
            return cls
        set_dict = object.__setattr__

        def construct(*values) -> T:
            obj = new(cls)
            set_dict(obj, "__dict__", dict(zip(names, values)))
            return obj

        return construct
    if tuple(own_slots) != names:
        return cls
    scope = {"new": new, "cls": cls, **{f"set_{i}": cls.__dict__[n].__set__ for i, n in enumerate(names)}}
    body = "".join(f"    set_{i}(obj, {n})\n" for i, n in enumerate(names))
    exec(f"def construct({', '.join(names)}):\n    obj = new(cls)\n{body}    return obj\n", scope)
    return scope["construct"]
