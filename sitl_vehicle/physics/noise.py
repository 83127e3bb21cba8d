"""Seeded standard-normal noise for the 500 Hz step, drawn from pre-generated numpy blocks.

Drawing one sample at a time from numpy costs microseconds; handing out rows of a block
generated every ``NOISE_BLOCK_ROWS`` draws costs a list index. Sensors and turbulence both use it.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

NOISE_BLOCK_ROWS = 4096
"""Rows (draws) generated per refill; each row holds one sample per channel."""


class NormalRows:
    """Rows of ``cols`` independent standard-normal samples, reproducible from ``seed``.

    ``seed`` is a ``numpy.random.SeedSequence`` or the entropy to build one from (an int or a
    sequence of ints), so two streams seeded with different spawn keys never overlap.
    """

    __slots__ = ("_rng", "_cols", "_rows", "_i")

    def __init__(self, seed: np.random.SeedSequence | int | Sequence[int], cols: int) -> None:
        seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        self._rng = np.random.Generator(np.random.PCG64(seq))
        self._cols = cols
        self._rows: list[list[float]] = []
        self._i = 0

    def row(self) -> list[float]:
        i = self._i
        if i >= len(self._rows):
            self._rows = self._rng.standard_normal((NOISE_BLOCK_ROWS, self._cols)).tolist()
            i = 0
        self._i = i + 1
        return self._rows[i]
