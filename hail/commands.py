"""Argument checks shared by the algorithm and operator paths (reason ``INVALID``)."""

from __future__ import annotations

import math
from numbers import Real

from .errors import CommandRejected, Reason
from .types import Vec3


def _to_float(value: Real) -> float:
    try:
        return float(value)
    except OverflowError:  # an int too large for a float: as unusable as infinity
        return -math.inf if value < 0 else math.inf


_PLAIN = (float,)  # exact type; ints (possibly huge) and the rest take the full path below
_isfinite = math.isfinite


def as_vec3(value, name: str, command: str) -> Vec3:
    """A finite 3-vector (x, y, z) from a tuple, list, Vec3 or array; anything else is INVALID."""
    if type(value) in (Vec3, tuple, list) and len(value) == 3:  # the common case, checked cheaply
        x, y, z = value
        if (type(x) in _PLAIN and type(y) in _PLAIN and type(z) in _PLAIN
                and _isfinite(x) and _isfinite(y) and _isfinite(z)):
            return Vec3(float(x), float(y), float(z))
    try:
        n = None if isinstance(value, (str, bytes)) else len(value)
    except TypeError:  # no length (a number, None) or an unsized one (a 0-d array)
        n = None
    if n is None:
        raise CommandRejected(Reason.INVALID, f"{name} must be a 3-vector, not {type(value).__name__}", command)
    if n != 3:
        raise CommandRejected(Reason.INVALID, f"{name} must have 3 components, not {n}", command)
    out = []
    for c in value:
        if isinstance(c, bool) or not isinstance(c, Real):
            raise CommandRejected(Reason.INVALID, f"{name} components must be numbers, got {c!r}", command)
        c = _to_float(c)
        if not math.isfinite(c):
            raise CommandRejected(Reason.INVALID, f"{name} components must be finite, got {c!r}", command)
        out.append(c)
    return Vec3(*out)


def as_positive(value, name: str, command: str, allow_zero: bool = False) -> float:
    if type(value) is float and 0.0 < value < math.inf:  # the common case, checked cheaply
        return value
    if isinstance(value, bool) or not isinstance(value, Real):
        raise CommandRejected(Reason.INVALID, f"{name} must be a number, not {type(value).__name__}", command)
    v = _to_float(value)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise CommandRejected(Reason.INVALID, f"{name} must be a finite positive number, got {value!r}", command)
    return v
