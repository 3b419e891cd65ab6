"""The agent's inputs: any Python value to goto, set_velocity, takeoff, arrived and
wait_autonomous, on the algorithm path and the operator path.

The only outcomes allowed: accepted with finite, in-bounds values reaching the driver, or
``CommandRejected`` with a reason and a detail (a wait may also time out). Never another
exception, never a hang (the virtual-time loop; every call has a backstop timeout).
"""

from __future__ import annotations

import math
import random

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hail import (
    Bounds,
    CommandRejected,
    Geofence,
    Limits,
    Vehicle,
    WaitTimeout,
    clock,
    run_virtual,
)
from hail.commands import MAX_COORD_M, MAX_SPEED_M_S
from hail.testing import MockDriver

SQUARE = ((-50.0, -50.0), (50.0, -50.0), (50.0, 50.0), (-50.0, 50.0))
BOUNDS = [Bounds(Limits(max_speed_m_s=5), Geofence(SQUARE, 0, 30)), Bounds()]
BACKSTOP_S = 1000.0  # virtual seconds: a call still running by then hangs

_SCALARS = [0, 1, -1, 2.5, 1e-300, 1e200, 1e308, -1e308, 10**400, -(10**400), math.nan, math.inf, -math.inf,
            True, False, None, "1", "", b"x", 1j, np.float64(3.0), np.float32(np.nan), np.int64(7), np.bool_(True),
            np.array(2.0), object()]


def _array(items):
    try:
        return np.array(items, dtype=float)
    except (TypeError, ValueError, OverflowError):
        arr = np.empty(len(items), dtype=object)
        arr[:] = items
        return arr


_CONTAINERS = [tuple, list, _array, lambda xs: dict(enumerate(xs)),
               lambda xs: {x for x in xs if isinstance(x, (int, float))}]


def _value(rng: random.Random, depth: int = 0):
    kind = rng.random()
    if kind < 0.35 or depth > 1:
        return rng.choice(_SCALARS) if rng.random() < 0.6 else rng.uniform(-60, 60)
    if kind < 0.85:
        n = rng.choice([3, 3, 3, 0, 1, 2, 4])
        items = [_value(rng, depth + 1) if rng.random() < 0.3 else rng.uniform(-40, 40) for _ in range(n)]
        return rng.choice(_CONTAINERS)(items)
    return {"x": 1, "y": 2, "z": 3} if rng.random() < 0.5 else np.zeros((3, 1))


def _sane(args, bounds: Bounds) -> bool:
    """Every value that reached the driver is a finite float, coordinates within the hard bound."""
    for a in args:
        vals = list(a) if isinstance(a, tuple) and len(a) == 3 else [a]
        if not all(isinstance(x, float) and math.isfinite(x) for x in vals):
            return False
        if isinstance(a, tuple) and len(a) == 3 and not all(abs(x) <= MAX_COORD_M for x in a):
            return False
    return True


async def _one(rng: random.Random, out: dict) -> None:
    bounds = rng.choice(BOUNDS)
    mock = MockDriver.create("f1", start=(0.0, 0.0, 10.0))
    v = Vehicle(mock, bounds=bounds)
    await v.connect()
    v.set_autonomy(True)
    for _ in range(4):
        path = rng.choice(["agent", "operator"])
        target = v.agent if path == "agent" else v
        command = rng.choice(["goto", "set_velocity", "takeoff", "arrived", "wait"])
        x, y = _value(rng), _value(rng)
        if command == "goto":
            call = target.goto(x, y if rng.random() < 0.8 else None)
        elif command == "set_velocity":
            call = target.set_velocity(x)
        elif command == "takeoff":
            call = target.takeoff(x)
        elif command == "arrived":
            call = target.arrived(x if rng.random() < 0.5 else None, tolerance_m=y, timeout_s=_value(rng))
        else:
            call = v.agent.wait_autonomous(x) if path == "agent" else v.wait_autonomy(True, x)
        n_calls = len(mock.calls)
        out["cases"] += 1
        try:
            await clock.wait_for(call, BACKSTOP_S)
        except CommandRejected as exc:
            if not exc.detail or len(mock.calls) != n_calls:
                out["accepted_bad"] += 1  # rejected without saying why, or after reaching the driver
        except WaitTimeout:
            if command not in ("arrived", "wait"):
                out["hangs"] += 1
        except Exception:
            out["tracebacks"] += 1
        else:
            new = mock.calls[n_calls:]
            if not all(_sane(c.args, bounds) for c in new if c.command != "hold"):
                out["escapes"] += 1
            if bounds.geofence is not None:
                for c in new:
                    if c.command == "goto" and not bounds.geofence.contains(c.args[0]):
                        out["escapes"] += 1
            for c in new:
                if c.command == "set_velocity" and math.hypot(*c.args[0]) > max(
                        MAX_SPEED_M_S if math.isinf(bounds.limits.max_speed_m_s) else 0,
                        bounds.limits.max_speed_m_s if math.isfinite(bounds.limits.max_speed_m_s) else 0) * (1 + 1e-9):
                    out["escapes"] += 1
        if not v.autonomy:
            try:
                v.set_autonomy(True)
            except CommandRejected:
                break
    await v.close()


def campaign(examples: int, seed: int) -> dict:
    rng = random.Random(seed)
    out = {"cases": 0, "tracebacks": 0, "hangs": 0, "accepted_bad": 0, "escapes": 0}

    async def run():
        for _ in range(examples):
            await _one(rng, out)

    run_virtual(run())
    return out


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.integers(0, 2**32 - 1))
def test_any_input_is_accepted_sanely_or_rejected_with_a_reason(seed):
    out = campaign(1, seed)
    assert out["tracebacks"] == out["hangs"] == out["accepted_bad"] == out["escapes"] == 0, out
