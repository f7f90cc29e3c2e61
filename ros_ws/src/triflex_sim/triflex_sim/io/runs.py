"""A run read back: the monitor CSV's columns from the CSV itself or from the run's bag.

:func:`load_run` is the one reader the plots, the animation and the reproduction use;
:func:`layout_of` tells from the columns alone which formation they describe.  The monitor
writes two layouts (:mod:`triflex_core.metrics`):

* the paper's three agents (laws flexible, biased, triangle): ``t, x1 .. y3, e1, e2, d3,
  e3, angle_deg, speed``, the links z1 = p1 - p2 and z2 = p2 - p3 and the uncontrolled
  third side p3 - p1 (:data:`triflex_core.metrics.COLUMNS`);
* any other formation of ``n`` agents: ``t, x1, y1 .. xn, yn``, one error ``e<k>`` per link,
  ``angle<j>_deg`` at each agent that joins two links, ``shape_error``, ``mirror_error``,
  ``speed`` (:attr:`triflex_core.metrics.Target.columns`): ``n - 1`` errors on a chain, ``n``
  on a ring.

Headings ``psi<j>_deg`` follow in either when the robots have them.  A reader never needs
the run's summary for ``n`` or the topology: they are in the columns.
"""

from __future__ import annotations

import csv
import os
import re
from dataclasses import dataclass
from typing import Dict, Iterable, Optional, Tuple

import numpy as np

from triflex_core.formation import Graph
from triflex_core.metrics import Target

__all__ = ['is_bag_path', 'run_folder', 'load_run', 'Layout', 'layout_of', 'scenario_target']

#: The columns that only the paper's three-agent layout has.
PAPER_MARKS = ('d3', 'angle_deg')


@dataclass(frozen=True)
class Layout:
    """Which formation a run's columns describe (:func:`layout_of`).

    Attributes
    ----------
    n : int
        Number of agents (the ``x<j>`` columns).
    topology : str
        ``chain`` or ``ring``; the paper's three agents are a chain (z1, z2) with the
        uncontrolled third side.
    paper : bool
        Whether the columns are the paper's three-agent layout (``e1 e2 d3 e3 angle_deg``).
    errors : tuple of str
        The link errors ``e<k>``, k = 1 .. (the paper's: ``e1``, ``e2``), m.
    corners : tuple of int
        The agents with an ``angle<j>_deg`` column (the paper's: agent 2, ``angle_deg``).
    headings : bool
        Whether every agent has a ``psi<j>_deg`` column.
    """

    n: int
    topology: str
    paper: bool
    errors: Tuple[str, ...]
    corners: Tuple[int, ...]
    headings: bool

    @property
    def graph(self) -> Graph:
        """Return the formation's graph (:class:`triflex_core.formation.Graph`)."""
        return Graph(self.n, self.topology)

    @property
    def links(self) -> Tuple[Tuple[int, int], ...]:
        """Return ``(tail, head)`` of each link with an error column, in order."""
        return self.graph.links[:len(self.errors)]

    @property
    def angles(self) -> Tuple[str, ...]:
        """Return the angle columns, deg: ``angle_deg`` or ``angle<j>_deg`` per corner."""
        if self.paper:
            return ('angle_deg',)
        return tuple(f'angle{j}_deg' for j in self.corners)


def _numbered(names, pattern: str) -> Tuple[int, ...]:
    found = (re.fullmatch(pattern, name) for name in names)
    return tuple(sorted(int(m.group(1)) for m in found if m))


def layout_of(columns: Iterable[str]) -> Layout:
    """Return the :class:`Layout` of a run's columns (a header, or :func:`load_run`'s keys).

    ``n`` is the number of ``x<j>`` columns; a ring has ``n`` error columns ``e<k>``, a
    chain ``n - 1``; the paper's layout is told by its ``d3`` and ``angle_deg``.

    Raises
    ------
    ValueError
        If the positions are not ``x1, y1 .. xn, yn`` of two agents or more, or the errors
        fit neither a chain nor a ring of them.
    """
    names = list(columns)
    xs, ys = _numbered(names, r'x(\d+)'), _numbered(names, r'y(\d+)')
    n = len(xs)
    if n < 2 or xs != tuple(range(1, n + 1)) or ys != xs:
        raise ValueError(f'a run has the columns x1, y1 .. xn, yn of 2 agents or more, '
                         f'got {", ".join(names)}')
    headings = all(f'psi{j}_deg' in names for j in range(1, n + 1))
    if n == 3 and all(c in names for c in PAPER_MARKS):
        return Layout(3, 'chain', True, ('e1', 'e2'), (2,), headings)
    ks = _numbered(names, r'e(\d+)')
    if ks != tuple(range(1, len(ks) + 1)) or len(ks) not in (n - 1, n) \
            or (len(ks) == n and n < 3):
        raise ValueError(f'{n} agents have n - 1 link errors e1 .. (a chain) or n (a ring), '
                         f'got {", ".join(f"e{k}" for k in ks) or "none"}')
    topology = 'ring' if len(ks) == n else 'chain'
    corners = tuple(j for j in _numbered(names, r'angle(\d+)_deg') if 1 <= j <= n)
    return Layout(n, topology, False, tuple(f'e{k}' for k in ks), corners, headings)


def scenario_target(scenario) -> Optional[Target]:
    """Return what the monitor of a scenario file holds a formation of any size to, or None.

    The :class:`triflex_core.metrics.Target` of the monitor's ``law``, ``agents``,
    ``topology``, ``vertices`` and ``d1`` (:func:`triflex_core.metrics.target_of`); None
    for the paper's three-agent laws, and when the file cannot be read or holds no single
    shape.
    """
    from triflex_core import laws
    from triflex_core.metrics import target_of
    from triflex_core.scenario import node_parameters
    from triflex_core.specs.agent import AGENT_SPECS
    try:
        monitor = node_parameters(str(scenario), 'monitor')
    except (OSError, ValueError, TypeError):
        return None
    if monitor.get('law') not in laws.N_AGENT_LAWS:
        return None
    values = {**{spec.name: spec.default for spec in AGENT_SPECS}, **monitor}
    try:
        return target_of(laws.graph_of(values), laws.desired_shape(values))
    except (ValueError, TypeError):         # ParameterError and ShapeError among them
        return None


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

    The columns are those of the CSV's header, in either layout (see the module docstring
    and :func:`layout_of`), headings included when the CSV has them.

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
