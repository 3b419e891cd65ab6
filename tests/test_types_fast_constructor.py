"""``hail.types.fast_constructor`` builds what the dataclass's own constructor builds, for a dataclass
with ``__dict__`` (State) and a slotted one (Telemetry), and falls back to the class where its
shortcut would skip work (``__post_init__``, slots of another shape)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from hail.types import State, Telemetry, Vec3, fast_constructor


def _same(built, constructed, cls) -> None:
    assert type(built) is cls
    assert built == constructed and repr(built) == repr(constructed)
    for f in dataclasses.fields(cls):
        assert getattr(built, f.name) is getattr(constructed, f.name), f.name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(built, dataclasses.fields(cls)[0].name, None)


def test_a_state_is_the_constructors_state():
    values = ("v1", 3.5, Vec3(1.0, -0.0, 2.0), Vec3(), 0.0, True, True, True, True, None, "HOLD", True, True, "",
              None, True, 0.0, None)
    make = fast_constructor(State)
    assert make is not State
    _same(make(*values), State(*values), State)
    assert hash(make(*values)) == hash(State(*values))


def test_a_sample_is_the_constructors_sample():
    values = (1.0, Vec3(0.0, 1.0, 2.0), Vec3(0.5, 0.0, 0.0), 90.0, False, True, True, False, 0.5, "GOTO", None)
    make = fast_constructor(Telemetry)
    assert make is not Telemetry
    _same(make(*values), Telemetry(*values), Telemetry)
    odd = Vec3(math.nan, -0.0, 0.0)
    assert make(1.0, odd, *values[2:]).position is odd  # values are stored as given, not converted
    with pytest.raises(TypeError):
        make(*values[:-1])  # every field, positionally: a missing one is an error, not a default


def test_classes_it_cannot_shortcut_get_their_own_constructor():
    @dataclasses.dataclass(frozen=True)
    class Checked:
        x: float

        def __post_init__(self):
            if self.x < 0:
                raise ValueError("negative")

    @dataclasses.dataclass(frozen=True, slots=True)
    class Base:
        a: int

    @dataclasses.dataclass(frozen=True, slots=True)
    class Derived(Base):  # own slots ("b",) are not all its fields
        b: int

    assert fast_constructor(Checked) is Checked
    assert fast_constructor(Derived) is Derived
    assert fast_constructor(Base)(1) == Base(1)
