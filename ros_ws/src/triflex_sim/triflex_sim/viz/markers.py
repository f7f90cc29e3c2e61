"""What the markers show, built from ground truth as plain data (no ROS).

:func:`build_scene` turns the three true positions (world frame, m) into a list of
:class:`Shape` s, one per marker of ``visualization_msgs/MarkerArray`` that
``triflex_sim.nodes.markers_node`` publishes on ``markers`` (and the live view forwards):

=============  ====  ============  ===================================================
namespace      ids   kind          what
=============  ====  ============  ===================================================
``agents``     1-3   sphere        agent i at p_i, red, green, blue (the plots' colours)
``labels``     1-3   text          ``1``, ``2``, ``3`` above each agent
``links``      1, 2  line strip    z1 = p1 - p2 and z2 = p2 - p3, coloured by e1 and e2
``links``      3     line strip    the uncontrolled third side p3 - p1, grey
``target``     0     line strip    the target triangle at the current position
``angle``      0     text          the inter-angle from z1 to z2 (and its target), deg
``trails``     1-3   line strip    each agent's recent path, at most ``length`` points
``headings``   1-3   arrow         each agent's heading, once ground truth carries one
=============  ====  ============  ===================================================

Every message has the same ids (``headings`` join once an orientation other than the
identity has been seen and stay), so a viewer replaces each marker in place.

Colours follow the error (:func:`error_colour`): green at ``|e| = 0``, yellow at half
of ``error_full_m``, red from ``error_full_m`` on.  The target triangle has sides
``d1`` along the current z1 and ``d2`` at the target angle from it (the current
inter-angle when the run has none: the flexible laws keep any angle), with its
centroid on the formation's centroid.  Sizes scale with ``(d1 + d2) / 40``: 1 m
spheres for the paper's d1 = 30 m, d2 = 10 m.

A formation of any size, ``n`` agents on the chain or ring of a
:class:`triflex_core.formation.Graph`, has :func:`build_formation_scene` instead (its ids in
:func:`marker_ids`):

=============  ======  ============  =================================================
namespace      ids     kind          what
=============  ======  ============  =================================================
``agents``     1-n     sphere        agent j at p_j in its colour (:func:`triflex_sim.viz.
                                     style.agent_rgba`)
``labels``     1-n     text          ``j`` above each agent
``links``      1-L     line strip    z_k = p_k - p_{k+1} (z_n = p_n - p_1 closes a ring),
                                     coloured by e_k against the desired shape; grey
                                     without one
``target``     0       line strip    the desired shape placed best on the formation
                                     (turned and moved, :func:`placed_shape`), if given
``angle``      j       text          the angle from z_{j-1} to z_j at each agent j that
                                     joins two links, deg (and its target)
``trails``     1-n     line strip    each agent's recent path
``headings``   1-n     arrow         each agent's heading, once ground truth carries one
=============  ======  ============  =================================================

Its sizes scale with the mean desired link length (the current one without a desired
shape) over 20, as the paper's do.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Deque, List, Optional, Sequence, Tuple

import numpy as np

from triflex_core.formation import Graph
from triflex_core.metrics import as_complex, inter_angle_deg
from triflex_sim.viz.style import (AGENT_RGBA, RGBA, TARGET_RGBA, TEXT_RGBA, THIRD_SIDE_RGBA,
                                   agent_rgba)

__all__ = ['MARKERS_TOPIC', 'MARKERS_TYPE', 'Shape', 'Trail',
           'error_colour', 'target_triangle', 'yaw_of', 'is_identity', 'build_scene',
           'MARKER_IDS', 'PAPER_GRAPH', 'desired_shape', 'placed_shape', 'marker_ids',
           'build_formation_scene']

#: The markers node's topic (relative) and its type.
MARKERS_TOPIC = 'markers'
MARKERS_TYPE = 'visualization_msgs/msg/MarkerArray'


#: (namespace, id) of every marker but the headings, in the order of build_scene.
MARKER_IDS = (tuple(('agents', i) for i in (1, 2, 3)) + tuple(('labels', i) for i in (1, 2, 3))
              + (('links', 1), ('links', 2), ('links', 3), ('target', 0), ('angle', 0))
              + tuple(('trails', i) for i in (1, 2, 3)))
#: The paper's graph: three agents on a chain (:func:`build_scene`).
PAPER_GRAPH = Graph(3, 'chain')


@dataclass(frozen=True)
class Shape:
    """One marker, as plain data.

    Attributes
    ----------
    ns, id : str, int
        The marker's namespace and id (together its identity in a viewer).
    kind : str
        ``sphere``, ``text``, ``line_strip`` or ``arrow``.
    points : tuple of (x, y)
        World points, m: the line's vertices, an arrow's tail and head, or the one
        position of a sphere or text.
    colour : RGBA
        Red, green, blue, alpha in [0, 1].
    size : float
        Sphere diameter, line width, arrow shaft diameter or text height, m.
    text : str
        The text of a ``text`` shape.
    """

    ns: str
    id: int
    kind: str
    points: Tuple[Tuple[float, float], ...]
    colour: RGBA
    size: float
    text: str = ''


class Trail:
    """An agent's recent path: at most ``length`` points, one per ``period``.

    Parameters
    ----------
    length : int
        Points kept (the oldest go first), >= 2.
    period : float
        Simulated seconds between two kept points, >= 0 (0: every sample).
    """

    def __init__(self, length: int, period: float):
        if length < 2 or not period >= 0.0:
            raise ValueError(f'a trail needs length >= 2 and period >= 0, got {length}, {period}')
        self.period = float(period)
        self.points: Deque[Tuple[float, float]] = deque(maxlen=int(length))
        self._last: Optional[float] = None

    def add(self, t: float, xy: Tuple[float, float]) -> None:
        """Offer the position at simulated time ``t`` (s); kept if ``period`` has passed.

        A time before the last kept one (a replay started again) clears the trail.
        """
        if self._last is not None and t < self._last:
            self.points.clear()
            self._last = None
        # (a relative 1e-9 of slack: 0.01 s steps add up to 0.1 s only to rounding)
        if self._last is None or t - self._last >= self.period * (1.0 - 1e-9):
            self.points.append((float(xy[0]), float(xy[1])))
            self._last = t


def error_colour(error: float, full: float) -> RGBA:
    """Colour of a distance error, m: green at 0, yellow at ``full / 2``, red from ``full``.

    NaN (no error defined) is grey.
    """
    if not math.isfinite(error):
        return THIRD_SIDE_RGBA
    h = min(abs(error) / full, 1.0) if full > 0 else 1.0
    return (min(2.0 * h, 1.0), min(2.0 * (1.0 - h), 1.0), 0.0, 1.0)


def target_triangle(positions: Sequence[Tuple[float, float]], d1: float, d2: float,
                    theta_deg: float = math.nan) -> Tuple[Tuple[float, float], ...]:
    """Return the target formation at the current one: q1, q2, q3 (world, m).

    ``q1 - q2`` has length d1 along the current z1, ``q2 - q3`` length d2 at ``theta_deg``
    from it (the current inter-angle if NaN), and the centroid is the current one.  An
    agent 1 on agent 2 (no z1 direction) takes the world's x axis.
    """
    (x1, y1), (x2, y2), (x3, y3) = positions
    z1 = (x1 - x2, y1 - y2)
    n1 = math.hypot(*z1)
    a1 = math.atan2(z1[1], z1[0]) if n1 > 0 else 0.0
    if math.isfinite(theta_deg):
        a2 = a1 + math.radians(theta_deg)
    else:
        a2 = a1 + math.radians(inter_angle_deg(z1, (x2 - x3, y2 - y3)))
    # q2 at the origin, then shift to the centroid.
    q1 = (d1 * math.cos(a1), d1 * math.sin(a1))
    q3 = (-d2 * math.cos(a2), -d2 * math.sin(a2))
    cx, cy = (x1 + x2 + x3) / 3.0, (y1 + y2 + y3) / 3.0
    qx, qy = (q1[0] + q3[0]) / 3.0, (q1[1] + q3[1]) / 3.0
    return tuple((x + cx - qx, y + cy - qy) for x, y in (q1, (0.0, 0.0), q3))


def is_identity(quaternion: Sequence[float]) -> bool:
    """Whether ``(x, y, z, w)`` is the identity rotation (or the all-zero default)."""
    x, y, z, w = quaternion
    return x == 0.0 and y == 0.0 and z == 0.0 and w in (0.0, 1.0, -1.0)


def yaw_of(quaternion: Sequence[float]) -> float:
    """Yaw of ``(x, y, z, w)`` about the world's z axis, rad."""
    x, y, z, w = quaternion
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def build_scene(positions: Sequence[Tuple[float, float]], d1: float, d2: float,
                theta_deg: float = math.nan, trails: Sequence[Trail] = (),
                error_full_m: float = 5.0,
                headings: Optional[Sequence[float]] = None) -> List[Shape]:
    """Return the markers of one formation (see the module docstring).

    Parameters
    ----------
    positions : three (x, y)
        p1, p2, p3 in the world frame, m.
    d1, d2 : float
        Desired lengths of z1 and z2, m.
    theta_deg : float
        Target inter-angle, deg; NaN when the run has none.
    trails : three Trail, optional
        The agents' trails (none drawn without).
    error_full_m : float
        Error from which a link is drawn red, m.
    headings : three float, optional
        Yaw of each agent, rad; arrows drawn when given.
    """
    p = [(float(x), float(y)) for x, y in positions]
    s = (d1 + d2) / 40.0
    e1 = math.dist(p[0], p[1]) - d1
    e2 = math.dist(p[1], p[2]) - d2
    angle = inter_angle_deg((p[0][0] - p[1][0], p[0][1] - p[1][1]),
                            (p[1][0] - p[2][0], p[1][1] - p[2][1]))
    out = [Shape('agents', i, 'sphere', (p[i - 1],), AGENT_RGBA[i - 1], s) for i in (1, 2, 3)]
    out += [Shape('labels', i, 'text', ((p[i - 1][0], p[i - 1][1] + 1.5 * s),),
                  AGENT_RGBA[i - 1], 1.5 * s, str(i)) for i in (1, 2, 3)]
    out += [Shape('links', 1, 'line_strip', (p[0], p[1]), error_colour(e1, error_full_m),
                  0.3 * s, f'e1 = {e1:+.3f} m'),
            Shape('links', 2, 'line_strip', (p[1], p[2]), error_colour(e2, error_full_m),
                  0.3 * s, f'e2 = {e2:+.3f} m'),
            Shape('links', 3, 'line_strip', (p[2], p[0]), THIRD_SIDE_RGBA, 0.15 * s)]
    q = target_triangle(p, d1, d2, theta_deg)
    out.append(Shape('target', 0, 'line_strip', q + (q[0],), TARGET_RGBA, 0.1 * s))
    label = f'{angle:+.1f} deg' + (f' (target {theta_deg:g})' if math.isfinite(theta_deg)
                                   else '')
    out.append(Shape('angle', 0, 'text', ((p[1][0], p[1][1] - 2.5 * s),), TEXT_RGBA,
                     1.5 * s, label))
    out += _trails_and_headings(p, trails, headings, s)
    return out


# -- a formation of any size ------------------------------------------------------------------

def desired_shape(vertices: Sequence[float], n: int) -> Optional[np.ndarray]:
    """Return the desired shape ``x1 y1 .. xn yn`` (m) as (n, 2), or None for ``[nan]``.

    Raises
    ------
    ValueError
        Unless it is ``[nan]`` or ``2 n`` finite numbers.
    """
    flat = [float(v) for v in vertices]
    if len(flat) == 1 and math.isnan(flat[0]):
        return None
    if len(flat) != 2 * n or not all(math.isfinite(v) for v in flat):
        raise ValueError(f'the desired shape of {n} agents is x1 y1 .. x{n} y{n}: '
                         f'{2 * n} finite numbers (m), got {len(flat)} values')
    return np.array(flat).reshape(n, 2)


def placed_shape(positions, shape) -> Tuple[Tuple[float, float], ...]:
    """Return the desired ``shape`` (n, 2) turned and moved to fit ``positions`` best, m.

    The least-squares fit of :func:`triflex_core.metrics.shape_error` (no scaling, no
    mirroring): the shape's centroid on the formation's, turned by the best angle (none
    when the formation has no extent).
    """
    q = as_complex(positions)
    d = as_complex(shape)
    q0, d0 = q.mean(), d.mean()
    turn = np.sum((q - q0) * np.conj(d - d0))
    unit = turn / abs(turn) if abs(turn) > 0.0 else 1.0
    placed = unit * (d - d0) + q0
    return tuple((float(z.real), float(z.imag)) for z in placed)


def marker_ids(graph: Graph, shape: bool) -> Tuple[Tuple[str, int], ...]:
    """Return the (namespace, id) of every marker of :func:`build_formation_scene`.

    In its order, headings left out; ``shape`` tells whether a desired shape is drawn.
    """
    agents = graph.agents
    return (tuple(('agents', j) for j in agents) + tuple(('labels', j) for j in agents)
            + tuple(('links', k) for k in range(1, graph.link_count + 1))
            + ((('target', 0),) if shape else ())
            + tuple(('angle', j) for j in agents if graph.inner(j))
            + tuple(('trails', j) for j in agents))


def _corner_angle(p, graph: Graph, j: int) -> float:
    """Return the angle from z_{j-1} to z_j at agent ``j``, deg."""
    (bx, by), (x, y), (ax, ay) = p[graph.before(j) - 1], p[j - 1], p[graph.after(j) - 1]
    return inter_angle_deg((bx - x, by - y), (x - ax, y - ay))


def _links(p, graph: Graph, shape, s: float, error_full_m: float) -> List[Shape]:
    """Return the link markers: each coloured by its error against ``shape`` (grey without)."""
    out = []
    for k, (a, b) in enumerate(graph.links, start=1):
        e = (math.dist(p[a - 1], p[b - 1]) - math.dist(shape[a - 1], shape[b - 1])
             if shape is not None else math.nan)
        out.append(Shape('links', k, 'line_strip', (p[a - 1], p[b - 1]),
                         error_colour(e, error_full_m), 0.3 * s,
                         f'e{k} = {e:+.3f} m' if shape is not None else ''))
    return out


def _angles(p, graph: Graph, shape, s: float) -> List[Shape]:
    """Return the corner markers: each inner agent's angle (and its target), deg."""
    out = []
    for j in (j for j in graph.agents if graph.inner(j)):
        label = f'{_corner_angle(p, graph, j):+.1f} deg'
        if shape is not None:
            label += f' (target {_corner_angle(shape, graph, j):+.1f})'
        out.append(Shape('angle', j, 'text', ((p[j - 1][0], p[j - 1][1] - 2.5 * s),),
                         TEXT_RGBA, s, label))
    return out


def _size(p, graph: Graph, shape) -> float:
    """Return the scene's scale, m: the mean desired (else current) link length over 20."""
    ref = p if shape is None else shape
    mean = sum(math.dist(ref[a - 1], ref[b - 1]) for a, b in graph.links) / graph.link_count
    return mean / 20.0 if mean > 0.0 else 1.0


def build_formation_scene(positions: Sequence[Tuple[float, float]], graph: Graph,
                          shape=None, trails: Sequence[Trail] = (),
                          error_full_m: float = 5.0,
                          headings: Optional[Sequence[float]] = None) -> List[Shape]:
    """Return the markers of a formation of any size (see the module docstring).

    Parameters
    ----------
    positions : n (x, y)
        p1 .. pn in the world frame, m.
    graph : triflex_core.formation.Graph
        Its agents and links (a chain, or a ring closed by z_n = p_n - p_1).
    shape : array (n, 2), optional
        The desired shape, m (:func:`desired_shape`): the link errors and the target
        drawn from it; without, the links are grey and no target is drawn.
    trails : n Trail, optional
        The agents' trails (none drawn without).
    error_full_m : float
        Error from which a link is drawn red, m.
    headings : n float, optional
        Yaw of each agent, rad; arrows drawn when given.

    Raises
    ------
    ValueError
        If the positions are not one per agent of ``graph``.
    """
    p = [(float(x), float(y)) for x, y in positions]
    if len(p) != graph.n:
        raise ValueError(f'{len(p)} positions for the {graph.n} agents of the {graph.topology}')
    s = _size(p, graph, shape)
    out = [Shape('agents', j, 'sphere', (p[j - 1],), agent_rgba(j), s) for j in graph.agents]
    out += [Shape('labels', j, 'text', ((p[j - 1][0], p[j - 1][1] + 1.5 * s),),
                  agent_rgba(j), 1.5 * s, str(j)) for j in graph.agents]
    out += _links(p, graph, shape, s, error_full_m)
    if shape is not None:
        q = placed_shape(p, shape)
        order = q + ((q[0],) if graph.topology == 'ring' else ())
        out.append(Shape('target', 0, 'line_strip', order, TARGET_RGBA, 0.1 * s))
    out += _angles(p, graph, shape, s)
    out += _trails_and_headings(p, trails, headings, s)
    return out


def _trails_and_headings(p, trails: Sequence[Trail], headings: Optional[Sequence[float]],
                         s: float) -> List[Shape]:
    """Return each agent's trail and, when given, its heading arrow."""
    out = []
    for j, trail in enumerate(trails, start=1):
        pts = tuple(trail.points) or (p[j - 1],)
        if len(pts) == 1:
            pts = pts + pts          # a line strip needs two points
        out.append(Shape('trails', j, 'line_strip', pts, agent_rgba(j)[:3] + (0.6,), 0.1 * s))
    for j, yaw in enumerate(headings if headings is not None else (), start=1):
        x, y = p[j - 1]
        tip = (x + 3.0 * s * math.cos(yaw), y + 3.0 * s * math.sin(yaw))
        out.append(Shape('headings', j, 'arrow', ((x, y), tip), agent_rgba(j), 0.3 * s))
    return out
