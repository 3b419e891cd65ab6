"""``generator(seed)``: ``np.random.default_rng(seed)``, the same stream, cheaper when a seed comes
again. A run seeds several generators from its one seed (its start positions, its algorithm, its
simulated world); of the ~25 us each costs, ~20 go to ``SeedSequence(seed).generate_state`` (the
four words that seed ``PCG64``), which depend on the seed only: they are kept for the last few
seeds, and a generator for a seed seen again is its ``PCG64`` built from them. Such a generator
draws exactly what numpy's would; only ``spawn`` (child generators) is not offered: no run uses it.
"""

from __future__ import annotations

import numpy as np
from numpy.random import PCG64, Generator, SeedSequence
from numpy.random.bit_generator import ISeedSequence

_KEPT_SEEDS = 8  # a run's seeds; the oldest goes first
_words: dict[int, np.ndarray] = {}


class _Words(ISeedSequence):
    """A seed sequence whose state is already known: what ``PCG64`` asks of it (four uint64 words)."""

    __slots__ = ("_state",)

    def __init__(self, state: np.ndarray):
        self._state = state

    def generate_state(self, n_words, dtype=np.uint32):
        if n_words != 4 or dtype is not np.uint64:  # PCG64 asks for nothing else
            raise ValueError("only PCG64's four uint64 words are kept")
        return self._state


def pcg64_state(seed: int) -> np.ndarray:
    """``SeedSequence(seed).generate_state(4, np.uint64)`` (read-only), kept for the last few seeds."""
    state = _words.get(seed)
    if state is None:
        state = SeedSequence(seed).generate_state(4, np.uint64)
        state.setflags(write=False)
        if len(_words) >= _KEPT_SEEDS:
            del _words[next(iter(_words))]
        _words[seed] = state
    return state


def generator(seed) -> Generator:
    """``np.random.default_rng(seed)`` for a non-negative integer seed (a numpy integer included),
    through ``pcg64_state``; numpy's own for anything else."""
    if type(seed) is not int:
        if not isinstance(seed, np.integer):
            return np.random.default_rng(seed)
        seed = int(seed)
    if seed < 0:
        return np.random.default_rng(seed)  # numpy's own error
    return Generator(PCG64(_Words(pcg64_state(seed))))
