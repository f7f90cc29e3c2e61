r"""The registry of control laws: each law one object, built from a node's parameters.

Pure NumPy, no ROS.  A law turns the parameters every agent of a formation is given (the
``law`` name, the graph ``agents`` and ``topology``, the desired shape and the gains) into
a **controller** with

* ``graph`` -- who measures whom (:class:`triflex_core.formation.Graph`);
* ``agent_velocity(j, measurements)`` -- the scalar form: agent ``j``'s command from its own
  ``{neighbour: (range m, bearing rad)}``, in its own frame, m/s (what the agent node runs);
* ``velocity(positions, range_bias=None)`` -- the batch form: every agent's world velocity
  at world positions ``(..., n, 2)``, the biases in the order of
  :attr:`Graph.measured_pairs <triflex_core.formation.Graph.measured_pairs>` (what the
  reference, the stability check and the studies run);
* ``shape()`` -- the desired positions, m (:class:`~triflex_core.formation.ShapeError` if the
  law holds no single shape).

The laws (:data:`LAWS`):

``flexible``, ``biased``, ``triangle``
    The paper's three agents (Garcia de Marina, Sun, Cao, Anderson, IFAC 2017): agent 2's
    law is eq. 3flex, 3flexmu or 3flexW3, from ``d1, d2, c, mu1, mu2, theta_deg``
    (:mod:`triflex_core.control`).
``distance``
    Any number of agents on a chain or a ring holding the polygon ``vertices``: every link
    its length by the distance gradient, every agent that joins two links its angle by the
    paper's angle bias with gain ``c`` (:mod:`triflex_core.formation`; with three agents on
    a chain this is the triangle law).
``scale_free``
    A ring holding the *shape* of ``vertices`` at the size ``d1`` (the length of
    ``z_1 = p_1 - p_2``): every agent its corner's side ratio and angle, agents 1 and 2 the
    one distance (:mod:`triflex_core.ring_scale`); ``d1`` alone rescales the polygon.

Each law's parameters are in :data:`LAW_PARAMETERS`; :func:`build` refuses values outside
a law's domain with :class:`~triflex_core.control.ParameterError` naming the value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Callable, Dict, Mapping, Sequence, Tuple

import numpy as np

from triflex_core.control import (LAWS as PAPER_LAWS, FormationGains, ParameterError,
                                  agent_command, formation_velocity)
from triflex_core.formation import (Graph, Roster, ShapeError, agent_velocity,
                                    formation_velocity_n, roster_of_gains, roster_of_polygon)
from triflex_core.ring_scale import ScaleFreeRing, ring_of_polygon

__all__ = ['LAWS', 'PAPER_LAWS', 'N_AGENT_LAWS', 'LAW_PARAMETERS', 'GRAPH_PARAMETERS',
           'Law', 'PaperController', 'RosterController', 'ScaleFreeController', 'build',
           'graph_of', 'vertices_of', 'desired_shape', 'pairs_to_ends', 'ShapeError']

#: The laws that run any number of agents.
N_AGENT_LAWS = ('distance', 'scale_free')
#: Every law's name, the paper's first.
LAWS = PAPER_LAWS + N_AGENT_LAWS
#: The parameters that name the graph (every node of a formation reads them).
GRAPH_PARAMETERS = ('agents', 'topology')


def graph_of(values: Mapping[str, Any]) -> Graph:
    """Return the graph that ``agents`` and ``topology`` name (3 on a chain by default).

    Raises
    ------
    ParameterError
        For too few agents or an unknown topology.
    """
    return Graph(int(values.get('agents', 3)), str(values.get('topology', 'chain')))


def vertices_of(values: Mapping[str, Any], n: int) -> np.ndarray:
    """Return the desired polygon ``vertices`` as (n, 2), m.

    Raises
    ------
    ParameterError
        If they are not given (``[nan]``), not ``2 n`` finite numbers, or two consecutive
        vertices coincide.
    """
    flat = [float(v) for v in values.get('vertices', (math.nan,))]
    if len(flat) == 1 and math.isnan(flat[0]):
        raise ParameterError(f'law {values.get("law")!r} needs the desired shape: vertices '
                             f'x1 y1 .. x{n} y{n} (m)')
    if len(flat) != 2 * n or not all(math.isfinite(v) for v in flat):
        raise ParameterError(f'vertices needs {2 * n} finite numbers (x1 y1 .. x{n} y{n}, m, '
                             f'one pair per agent), got {len(flat)}')
    p = np.array(flat).reshape(n, 2)
    return p


def desired_shape(values: Mapping[str, Any]) -> np.ndarray:
    """Return the desired positions (n, 2), m, that an n-agent law's parameters name.

    ``distance``: the ``vertices``; ``scale_free``: the vertices scaled about vertex 1 so
    that ``|p_1 - p_2| = d1``.  (The paper's laws: use their controller's ``shape()``.)

    Raises
    ------
    ParameterError
        If the vertices are not given or do not suit the graph.
    """
    graph = graph_of(values)
    p = vertices_of(values, graph.n)
    if values.get('law') == 'scale_free':
        side = float(np.hypot(*(p[0] - p[1])))
        if side == 0.0:
            raise ParameterError('vertices 1 and 2 coincide: link z1 has no length')
        p = p[0] + (p - p[0]) * (float(values['d1']) / side)
    return p


def pairs_to_ends(graph: Graph, range_bias):
    """Return biases in :attr:`Graph.measured_pairs` order as (n, 2): before, after, m."""
    if range_bias is None:
        return None
    bias = [float(b) for b in range_bias]
    out = np.zeros((graph.n, 2))
    for (j, k), b in zip(graph.measured_pairs, bias):
        out[j - 1, 0 if k == graph.before(j) else 1] = b
    return out


@dataclass(frozen=True)
class PaperController:
    """The paper's three agents: agent 2's law of ``gains`` (eqs. 3flex, 3flexmu, 3flexW3)."""

    gains: FormationGains

    graph = Graph(3, 'chain')
    n = 3

    def agent_velocity(self, j: int, measurements) -> Tuple[float, float]:
        """Return agent ``j``'s command in its frame (:func:`control.agent_command`), m/s."""
        return agent_command(j, measurements, self.gains)

    def velocity(self, positions, range_bias=None) -> np.ndarray:
        """Return the world velocities (:func:`control.formation_velocity`), m/s."""
        return formation_velocity(positions, self.gains, range_bias)

    def shape(self) -> np.ndarray:
        """Return the desired triangle, m (a free angle for ``flexible`` and ``biased``)."""
        return roster_of_gains(self.gains).shape()


@dataclass(frozen=True)
class RosterController:
    """The distance law on a chain or a ring (:class:`~triflex_core.formation.Roster`)."""

    roster: Roster

    @property
    def graph(self) -> Graph:
        return self.roster.graph

    @property
    def n(self) -> int:
        return self.roster.n

    def agent_velocity(self, j: int, measurements) -> Tuple[float, float]:
        """Return agent ``j``'s command in its frame (:func:`formation.agent_velocity`), m/s."""
        return agent_velocity(j, measurements, self.roster)

    def velocity(self, positions, range_bias=None) -> np.ndarray:
        """Return the world velocities (:func:`formation.formation_velocity_n`), m/s."""
        return formation_velocity_n(positions, self.roster,
                                    pairs_to_ends(self.graph, range_bias))

    def shape(self) -> np.ndarray:
        return self.roster.shape()


@dataclass(frozen=True)
class ScaleFreeController:
    """The scale-free ring (:class:`~triflex_core.ring_scale.ScaleFreeRing`)."""

    ring: ScaleFreeRing

    @property
    def graph(self) -> Graph:
        return self.ring.graph

    @property
    def n(self) -> int:
        return self.ring.n

    def agent_velocity(self, j: int, measurements) -> Tuple[float, float]:
        return self.ring.agent_velocity(j, measurements)

    def velocity(self, positions, range_bias=None) -> np.ndarray:
        return self.ring.velocity(positions, pairs_to_ends(self.graph, range_bias))

    def shape(self) -> np.ndarray:
        return self.ring.shape()


@dataclass(frozen=True)
class Law:
    """One law of the registry: its name, what it runs on, its parameters and its builder.

    Attributes
    ----------
    name : str
    summary : str
        One line, for the docs and the refusals.
    topologies : tuple of str
        The graphs it runs on.
    sizes : tuple of (int or None)
        ``(least, most)`` agents (None: no limit).
    parameters : tuple of str
        The agent parameters it reads (besides ``agents`` and ``topology``).
    make : callable
        ``make(values, graph) -> controller``.
    """

    name: str
    summary: str
    topologies: Tuple[str, ...]
    sizes: Tuple[int, Any]
    parameters: Tuple[str, ...]
    make: Callable[[Mapping[str, Any], Graph], Any]

    def build(self, values: Mapping[str, Any]):
        """Return the controller of these parameter values.

        Raises
        ------
        ParameterError
            If the graph does not suit the law or a value is outside its domain.
        """
        graph = graph_of(values)
        least, most = self.sizes
        if graph.topology not in self.topologies or graph.n < least or \
                (most is not None and graph.n > most):
            size = f'{least}' if most == least else f'{least} or more'
            raise ParameterError(
                f'law {self.name!r} runs {size} agents on a '
                f'{" or ".join(self.topologies)}, not {graph.n} on a {graph.topology} '
                f'({self.summary})')
        return self.make(values, graph)


def _paper(values, graph):
    return PaperController(FormationGains(
        d1=values['d1'], d2=values['d2'], law=values['law'], c=values['c'], mu1=values['mu1'],
        mu2=values['mu2'], theta=math.radians(values['theta_deg'])))


def _distance(values, graph):
    p = vertices_of(values, graph.n)
    _check_sides(p, graph)
    return RosterController(roster_of_polygon(p, gain=float(values['c']),
                                              topology=graph.topology))


def _scale_free(values, graph):
    p = vertices_of(values, graph.n)
    _check_sides(p, graph)
    ring = ring_of_polygon(p, shape_gain=float(values['shape_gain']),
                           scale_gain=float(values['scale_gain']),
                           angle_gain=float(values['c']))
    return ScaleFreeController(replace(ring, d1=float(values['d1'])))


def _check_sides(p: np.ndarray, graph: Graph) -> None:
    for k, (a, b) in enumerate(graph.links, start=1):
        if np.hypot(*(p[a - 1] - p[b - 1])) == 0.0:
            raise ParameterError(f'vertices {a} and {b} coincide: link z{k} has no length')


_PAPER_PARAMETERS = ('d1', 'd2', 'law', 'c', 'mu1', 'mu2', 'theta_deg')

#: The registry, by name.
REGISTRY: Dict[str, Law] = {
    **{name: Law(name, f"the paper's three agents, agent 2 on eq. "
                 f"{ {'flexible': '3flex', 'biased': '3flexmu', 'triangle': '3flexW3'}[name]}",
                 ('chain',), (3, 3), _PAPER_PARAMETERS, _paper) for name in PAPER_LAWS},
    'distance': Law('distance', 'every link its length, every corner its angle (gain c)',
                    ('chain', 'ring'), (2, None), ('law', 'vertices', 'c'), _distance),
    'scale_free': Law('scale_free', "a ring holding the vertices' shape at the size d1",
                      ('ring',), (3, None),
                      ('law', 'vertices', 'd1', 'c', 'shape_gain', 'scale_gain'), _scale_free),
}

#: The agent parameters each law reads, by law.
LAW_PARAMETERS: Dict[str, Tuple[str, ...]] = {name: law.parameters
                                              for name, law in REGISTRY.items()}


def build(values: Mapping[str, Any]):
    """Return the controller that the parameter values name (``law`` picks the law).

    Raises
    ------
    ParameterError
        For an unknown law, a graph the law does not run, or a value out of its domain.
    """
    name = values.get('law', 'triangle')
    if name not in REGISTRY:
        raise ParameterError(f'law must be one of {", ".join(LAWS)}, got {name!r}')
    return REGISTRY[name].build(values)


def describe_laws() -> Sequence[str]:
    """Return one line per law: its name, graph and summary (for the docs)."""
    return [f'{law.name}: {law.summary}' for law in REGISTRY.values()]
