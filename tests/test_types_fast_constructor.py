"""``hail.types.fast_constructor`` builds what the dataclass's own constructor builds, for a dataclass
with ``__dict__`` (State) and a slotted one (Telemetry), and falls back to the class where its
shortcut would skip work (``__post_init__``, slots of another shape)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from hail.types import State, Telemetry, Vec3, fast_constructor


def _same(built, constructed, cls, fresh: tuple[str, ...] = ()) -> None:
    """The same object; ``fresh`` fields are made by a default factory, per object: equal, not identical."""
    assert type(built) is cls
    assert built == constructed and repr(built) == repr(constructed)
    for f in dataclasses.fields(cls):
        if f.name in fresh:
            assert getattr(built, f.name) == getattr(constructed, f.name), f.name
        else:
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
    _same(make(*values[:-1]), Telemetry(*values[:-1]), Telemetry)  # a field left out takes its default
    at = Vec3()
    _same(make(1.0, at, mode="X", armed=True), Telemetry(1.0, at, mode="X", armed=True), Telemetry)
    with pytest.raises(TypeError):
        make(1.0)  # a field without a default is still required


def test_it_takes_the_arguments_init_takes():
    """Defaults, default factories (a fresh object per call), keyword-only fields, and the errors of a
    missing, repeated or unknown argument, for a dataclass with ``__dict__`` and a slotted one."""
    for slots in (False, True):
        @dataclasses.dataclass(frozen=True, slots=slots)
        class Rec:
            a: int
            tags: list = dataclasses.field(default_factory=list)
            b: str = "b"
            c: float = dataclasses.field(default=1.5, kw_only=True)
            d: int = dataclasses.field(kw_only=True, default_factory=lambda: 7)
            e: object = dataclasses.field(kw_only=True)

        make = fast_constructor(Rec)
        assert make is not Rec
        tags = [2]
        for args, kw, fresh in [((1,), {"e": None}, ("tags",)), ((1, tags, "x"), {"c": 0.5, "d": 1, "e": "e"}, ()),
                                ((), {"a": 3, "b": "y", "e": 0}, ("tags",))]:
            _same(make(*args, **kw), Rec(*args, **kw), Rec, fresh)
        first, second = make(1, e=0), make(1, e=0)
        assert first.tags == [] and first.tags is not second.tags  # the factory is called per object
        for args, kw in [((), {"e": 0}), ((1,), {}), ((1, [], "b", 2.0), {"e": 0}), ((1,), {"a": 1, "e": 0}),
                         ((1,), {"e": 0, "z": 1})]:
            with pytest.raises(TypeError):
                Rec(*args, **kw)
            with pytest.raises(TypeError):
                make(*args, **kw)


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

    @dataclasses.dataclass(frozen=True)
    class Derived_field:  # a field the generated __init__ fills (or leaves out) itself
        x: float
        y: float = dataclasses.field(default=0.0, init=False)

    @dataclasses.dataclass(frozen=True)
    class WithInitVar:
        x: float
        scale: dataclasses.InitVar[float] = 1.0

    assert fast_constructor(Checked) is Checked
    assert fast_constructor(Derived_field) is Derived_field
    assert fast_constructor(WithInitVar) is WithInitVar
    assert fast_constructor(Derived) is Derived
    assert fast_constructor(Base)(1) == Base(1)
