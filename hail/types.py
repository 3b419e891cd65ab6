"""Frozen value types: vectors, geodetic points, telemetry and agent state.

Positions and velocities are local ENU metres (x east, y north, z up) about the
configured geodetic origin unless a name says otherwise.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields, replace
from typing import Callable, NamedTuple, TypeVar

T = TypeVar("T")


class Vec3(NamedTuple):
    """A local ENU vector in metres (or metres per second)."""

    x: float = 0.0  # east
    y: float = 0.0  # north
    z: float = 0.0  # up

    # _tuple_new(Vec3, (x, y, z)) is Vec3(x, y, z) without the named tuple's Python-level __new__
    def __add__(self, o):  # type: ignore[override]
        return _tuple_new(Vec3, (self.x + o[0], self.y + o[1], self.z + o[2]))

    def __sub__(self, o):
        return _tuple_new(Vec3, (self.x - o[0], self.y - o[1], self.z - o[2]))

    def scale(self, k: float) -> "Vec3":
        return _tuple_new(Vec3, (self.x * k, self.y * k, self.z * k))

    def norm(self) -> float:
        return math.hypot(self.x, self.y, self.z)  # no overflow of the squares

    def norm_xy(self) -> float:
        return math.hypot(self.x, self.y)

    def dist(self, o) -> float:
        return math.hypot(self.x - o[0], self.y - o[1], self.z - o[2])

    def is_finite(self) -> bool:
        return all(math.isfinite(c) for c in self)


_tuple_new = tuple.__new__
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
    """A function that builds what ``cls(...)`` builds for a frozen dataclass, without the field-by-field
    ``object.__setattr__`` of its generated ``__init__`` (half its cost, on objects built for every
    sample, command or message). It takes the arguments that ``__init__`` takes: the same names, order,
    defaults (a ``default_factory`` called when its argument is left out) and keyword-only fields. A
    dataclass with ``__dict__`` gets it filled at once; a slotted one (its own slots, exactly its fields)
    has each slot set through its descriptor. The function is generated unrolled, as dataclasses generate
    their ``__init__``. With a ``__post_init__``, a field left out of ``__init__`` (``init=False``), an
    ``InitVar`` or ``ClassVar``, or slots of another shape, this returns ``cls`` itself."""
    if hasattr(cls, "__post_init__"):
        return cls
    flds = fields(cls)
    if len(flds) != len(cls.__dataclass_fields__) or not all(f.init for f in flds):
        return cls  # pseudo-fields or init=False: the generated __init__ does more than fill the fields
    names = tuple(f.name for f in flds)
    own_slots = cls.__dict__.get("__slots__")
    scope: dict = {"__fc_new__": object.__new__, "__fc_cls__": cls, "__fc_factory__": _HAS_FACTORY}
    if own_slots is None:
        if hasattr(cls, "__slots__"):
            return cls
        scope["__fc_set__"] = object.__setattr__
        fill = ", ".join(f"{n!r}: {n}" for n in names)
        body = f"    __fc_set__(obj, '__dict__', {{{fill}}})\n"
    elif tuple(own_slots) == names:
        scope.update({f"__fc_set_{i}__": cls.__dict__[n].__set__ for i, n in enumerate(names)})
        body = "".join(f"    __fc_set_{i}__(obj, {n})\n" for i, n in enumerate(names))
    else:
        return cls
    params, factories = _parameters(flds, scope)
    source = f"def construct({', '.join(params)}):\n{factories}    obj = __fc_new__(__fc_cls__)\n{body}    return obj\n"
    exec(source, scope)
    construct = scope["construct"]
    construct.__qualname__ = f"fast_constructor({cls.__qualname__})"
    return construct


class _HasFactory:
    """The default of an argument whose field has a ``default_factory`` (as dataclasses do)."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "<factory>"


_HAS_FACTORY = _HasFactory()


def _parameters(flds, scope: dict) -> tuple[list[str], str]:
    """The generated constructor's parameters (as ``__init__``'s: keyword-only fields after a ``*``) and
    the lines that call the default factories of arguments left out; the defaults go into ``scope``."""
    positional, keyword = [], []
    factories = ""
    for i, f in enumerate(flds):
        if f.default is not MISSING:
            scope[f"__fc_default_{i}__"] = f.default
            param = f"{f.name}=__fc_default_{i}__"
        elif f.default_factory is not MISSING:
            scope[f"__fc_make_{i}__"] = f.default_factory
            param = f"{f.name}=__fc_factory__"
            factories += f"    if {f.name} is __fc_factory__:\n        {f.name} = __fc_make_{i}__()\n"
        else:
            param = f.name
        (keyword if f.kw_only else positional).append(param)
    return positional + (["*", *keyword] if keyword else []), factories
