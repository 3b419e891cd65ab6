"""hail.seeding.generator is np.random.default_rng, stream for stream, however the seed is given."""

from __future__ import annotations

import random

import numpy as np
import pytest

from hail import seeding

SEEDS = [0, 1, 2, 5, 2**32 - 1, 2**32, 2**63 - 1, 2**64, 2**64 + 5, 2**128 - 1, 2**128, 2**200 + 7]


def _same(a: np.random.Generator, b: np.random.Generator) -> bool:
    return a.bit_generator.state == b.bit_generator.state and (a.uniform(0, 1, 7) == b.uniform(0, 1, 7)).all() \
        and a.integers(2**63) == b.integers(2**63)


@pytest.mark.parametrize("seed", SEEDS + [random.Random(13).getrandbits(k) for k in (7, 31, 64, 97, 160)])
def test_the_stream_of_default_rng_first_time_and_again(seed):
    assert _same(np.random.default_rng(seed), seeding.generator(seed))
    assert _same(np.random.default_rng(seed), seeding.generator(seed))  # from the kept state


def test_numpy_integers_and_other_seeds():
    assert _same(np.random.default_rng(9), seeding.generator(np.int64(9)))
    assert _same(np.random.default_rng(2**63 + 1), seeding.generator(np.uint64(2**63 + 1)))
    assert _same(np.random.default_rng([1, 2, 3]), seeding.generator([1, 2, 3]))
    with pytest.raises(ValueError):
        seeding.generator(-1)


def test_the_kept_state_cannot_be_changed_and_stays_bounded():
    state = seeding.pcg64_state(77)
    with pytest.raises(ValueError):
        state[0] = 1
    for s in range(1000, 1100):
        seeding.generator(s)
    assert len(seeding._words) <= seeding._KEPT_SEEDS
    assert _same(np.random.default_rng(77), seeding.generator(77))
