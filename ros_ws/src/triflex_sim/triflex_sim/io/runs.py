"""A run read back: the monitor CSV's columns from the CSV itself or from the run's bag.

:func:`load_run` is the one reader the plots, the animation and the reproduction use.
"""

from __future__ import annotations

import csv
import os
from typing import Dict, Optional

import numpy as np

__all__ = ['is_bag_path', 'run_folder', 'load_run']


def is_bag_path(path: str) -> bool:
    """Whether ``path`` is a bag (its folder, with ``metadata.yaml``, or its ``.mcap``)."""
    return path.endswith('.mcap') or os.path.isfile(os.path.join(path, 'metadata.yaml'))


def run_folder(path: str) -> str:
    """Return the run folder of a CSV (its folder) or of a bag (the bag folder's parent)."""
    path = os.path.abspath(path)
    if path.endswith('.mcap'):
        path = os.path.dirname(path)
    return os.path.dirname(path)


def load_run(path: str, d1: Optional[float] = None,
             d2: Optional[float] = None) -> Dict[str, np.ndarray]:
    """Return the columns of a monitor CSV as float arrays.

    The columns are :data:`triflex_core.metrics.COLUMNS`, plus the headings of unicycles when
    the CSV has them.

    ``path`` may also be a rosbag2 bag of the run (its folder or ``.mcap`` file): the same
    columns from its ground truth and metrics (:func:`triflex_sim.io.bag.bag_columns`; ``d1``,
    ``d2`` in m for metrics the bag lacks).
    """
    if is_bag_path(path):
        from triflex_sim.io.bag import bag_columns
        return bag_columns(path, d1=d1, d2=d2)
    with open(path, newline='', encoding='utf-8') as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = [r for r in reader if len(r) == len(header)]
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    return {name: data[:, k] for k, name in enumerate(header)}
