"""Argument checks shared by the algorithm and operator paths (reason ``INVALID``).

Besides types and finiteness, the checks bound what is physically absurd, so that no
arithmetic downstream (norms, planners, frame conversions) can overflow:

- a position coordinate (or altitude) is at most ``MAX_COORD_M`` (1e7 m, beyond the Earth's
  diameter) in magnitude;
- a speed, or a velocity component, is at most ``MAX_SPEED_M_S`` (1e3 m/s, about Mach 3)
  unless the configuration sets a speed limit, which then governs (``SPEED_LIMIT``).
"""

from __future__ import annotations

import math
from numbers import Real

from .errors import CommandRejected, Reason
from .types import Vec3

MAX_COORD_M = 1e7
MAX_SPEED_M_S = 1e3


def _to_float(value: Real) -> float:
    try:
        return float(value)
    except OverflowError:  # an int too large for a float: as unusable as infinity
        return -math.inf if value < 0 else math.inf


_PLAIN = (float,)  # exact type; ints (possibly huge) and the rest take the full path below
_isfinite = math.isfinite
_tuple_new = tuple.__new__


def _invalid(detail: str, command: str) -> CommandRejected:
    return CommandRejected(Reason.INVALID, detail, command)


def _short(value, limit: int = 60) -> str:
    try:
        text = repr(value)
    except Exception:  # a hostile __repr__ must not hide the rejection
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_vector_like(value) -> bool:
    """A sequence of components: a tuple, list or Vec3, or a 1-d array. Never a dict, set or string,
    whose iteration order (keys, hash order) has nothing to do with x, y, z."""
    if isinstance(value, (tuple, list)):
        return True
    shape = getattr(type(value), "shape", None)  # numpy arrays, without importing numpy
    return shape is not None and getattr(value, "ndim", None) == 1


def as_vec3(value, name: str, command: str, limit: float = MAX_COORD_M, unit: str = "m") -> Vec3:
    """A finite 3-vector (x, y, z), each component within ``limit``, from a tuple, list, Vec3 or
    1-d array; anything else is INVALID."""
    if type(value) in (Vec3, tuple, list) and len(value) == 3:  # the common case, checked cheaply
        x, y, z = value
        if (type(x) in _PLAIN and type(y) in _PLAIN and type(z) in _PLAIN
                and -limit <= x <= limit and -limit <= y <= limit and -limit <= z <= limit
                and _isfinite(x) and _isfinite(y) and _isfinite(z)):
            return _tuple_new(Vec3, (x, y, z))  # Vec3(x, y, z), without its Python-level __new__
    if not _is_vector_like(value):
        raise _invalid(f"{name} must be a 3-vector (tuple, list or array), not {type(value).__name__}", command)
    n = len(value)
    if n != 3:
        raise _invalid(f"{name} must have 3 components, not {n}", command)
    out = []
    for c in value:
        if isinstance(c, bool) or not isinstance(c, Real):
            raise _invalid(f"{name} components must be numbers, got {_short(c)}", command)
        c = _to_float(c)
        if not _isfinite(c):
            raise _invalid(f"{name} components must be finite, got {c!r}", command)
        if abs(c) > limit:
            raise _invalid(f"{name} component {c:g} {unit} is beyond the bound of {limit:g} {unit}", command)
        out.append(c)
    return Vec3(*out)


def as_number(value, name: str, command: str) -> float:
    """A real number as a float (possibly non-finite); a bool, string, None... is INVALID."""
    if type(value) is float:
        return value
    if isinstance(value, bool) or not isinstance(value, Real):
        raise _invalid(f"{name} must be a number, not {type(value).__name__}", command)
    return _to_float(value)


def as_positive(value, name: str, command: str, allow_zero: bool = False, limit: float = math.inf,
                unit: str = "") -> float:
    """A finite number > 0 (>= 0 with ``allow_zero``), at most ``limit``."""
    if type(value) is float and 0.0 < value <= limit and value < math.inf:  # the common case, checked cheaply
        return value
    v = as_number(value, name, command)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        what = "non-negative" if allow_zero else "positive"
        raise _invalid(f"{name} must be a finite {what} number, got {_short(value)}", command)
    if v > limit:
        raise _invalid(f"{name} {v:g}{unit and ' ' + unit} is beyond the bound of {limit:g}{unit and ' ' + unit}",
                       command)
    return v


def as_timeout(value, name: str, command: str) -> float | None:
    """A timeout in seconds: None (or infinity) waits forever, else a finite number >= 0."""
    if value is None:
        return None
    v = as_number(value, name, command)
    if v == math.inf:
        return None
    if not v >= 0:  # NaN fails too
        raise _invalid(f"{name} must be None or a number >= 0, got {_short(value)}", command)
    return v
