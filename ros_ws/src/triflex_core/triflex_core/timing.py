"""Bounded timing records for the benchmark (pure NumPy).

A :class:`Ring` keeps the newest ``capacity`` samples in a preallocated
array, so recording costs O(1) and memory stays constant however long a run
is.
"""

from __future__ import annotations

from typing import Dict

import numpy as np

__all__ = ['Ring', 'percentiles']


class Ring:
    """The newest ``capacity`` float samples."""

    def __init__(self, capacity: int = 200_000):
        if capacity < 1:
            raise ValueError(f'capacity must be >= 1, got {capacity}')
        self._data = np.empty(capacity)
        self._n = 0

    def record(self, value: float) -> None:
        self._data[self._n % self._data.size] = value
        self._n += 1

    @property
    def count(self) -> int:
        """Return the number of samples recorded in all (including those overwritten)."""
        return self._n

    def values(self) -> np.ndarray:
        """Return the kept samples (order not guaranteed once wrapped)."""
        return self._data[:min(self._n, self._data.size)].copy()


def percentiles(values, scale: float = 1.0) -> Dict[str, float]:
    """count, p50, p99, max and mean of ``values * scale``."""
    v = np.asarray(values, dtype=float) * scale
    if v.size == 0:
        return {'count': 0, 'p50': float('nan'), 'p99': float('nan'), 'max': float('nan'),
                'mean': float('nan')}
    return {'count': int(v.size), 'p50': float(np.percentile(v, 50)),
            'p99': float(np.percentile(v, 99)), 'max': float(v.max()), 'mean': float(v.mean())}
