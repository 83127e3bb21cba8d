"""Seeded standard-normal noise for the 500 Hz step, drawn from pre-generated numpy blocks.

Drawing one sample at a time from numpy costs microseconds; handing out rows of a block
generated every ``NOISE_BLOCK_ROWS`` draws costs a list index. Sensors and turbulence both use it.
"""

from __future__ import annotations

import itertools
from typing import Iterator, Sequence

import numpy as np

NOISE_BLOCK_ROWS = 4096
"""Rows (draws) generated per refill; each row holds one sample per channel."""


class NormalRows:
    """Rows of ``cols`` independent standard-normal samples, reproducible from ``seed``.

    ``seed`` is a ``numpy.random.SeedSequence`` or the entropy to build one from (an int or a
    sequence of ints), so two streams seeded with different spawn keys never overlap.

    ``row()`` returns the next row (a list of ``cols`` floats); ``next(rows)`` does the same
    without a Python frame (the hot path: ``rows`` is an ``itertools.chain`` over the blocks). A
    block is drawn when the previous one runs out (the first at the first draw), the same draws
    in the same order as a refill on demand.
    """

    __slots__ = ("_rng", "_cols", "rows")

    def __init__(self, seed: np.random.SeedSequence | int | Sequence[int], cols: int) -> None:
        seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        self._rng = np.random.Generator(np.random.PCG64(seq))
        self._cols = cols
        self.rows: Iterator[list[float]] = itertools.chain.from_iterable(_blocks(self._rng, cols))

    def row(self) -> list[float]:
        """The next row."""
        return next(self.rows)


def _blocks(rng: np.random.Generator, cols: int) -> Iterator[list[list[float]]]:
    """Blocks of NOISE_BLOCK_ROWS rows, drawn one at a time as they are asked for."""
    while True:
        yield rng.standard_normal((NOISE_BLOCK_ROWS, cols)).tolist()
