"""Formation metrics from ground truth, and convergence bookkeeping.

Pure NumPy, no ROS.  With ``z1 = p1 - p2``, ``z2 = p2 - p3`` and
``z3 = p3 - p1`` (Garcia de Marina et al., IFAC 2017, Section 2 and the
augmented system of eq. eaug):

* ``e_k = |z_k| - d_k`` (eq. ek), m;
* the signed inter-angle from ``z1`` to ``z2``, degrees in (-180, 180]:
  0 is collinear with agent 2 between the others (set ``U_d``), +-180
  collinear with agents 1 and 3 on the same side (set ``U_u``), and the
  triangle law drives it to ``theta`` (eq. 3flexW3);
* the third side ``|z3|`` and, where the target angle defines it, its error
  against ``d3 = sqrt(d1^2 + d2^2 + 2 d1 d2 cos(theta))``;
* the formation's speed, the norm of the centroid's velocity, m/s.

A formation of any size (:class:`Target`, :func:`formation_metrics_n`) has instead an error
``e_k`` per link, a signed angle ``angle<j>_deg`` from ``z_{j-1}`` to ``z_j`` at each agent
that holds one, and the **shape error**: the RMS distance, m, of the agents from the desired
shape moved and turned to fit them best (orthogonal Procrustes in the plane), and the same
against the desired shape's mirror image, which is how the monitor tells a formation that
ended flipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

from triflex_core.control import wrap_angle

__all__ = [
    'COLUMNS', 'HEADING_COLUMNS', 'METRIC_NAMES', 'heading_deg', 'third_side',
    'inter_angle_deg', 'formation_metrics',
    'batch_metrics', 'wrap_deg', 'angle_difference_deg', 'ConvergenceTracker',
    'as_complex', 'shape_error', 'Target', 'target_of', 'formation_metrics_n', 'position_columns',
]

#: Named metrics in the order the monitor publishes them.
METRIC_NAMES = ('e1', 'e2', 'd3', 'e3', 'angle_deg', 'speed')
#: Columns of the monitor's CSV file.
COLUMNS = ('t', 'x1', 'y1', 'x2', 'y2', 'x3', 'y3') + METRIC_NAMES
#: Columns the monitor adds with ``headings``: each robot's heading, deg in (-180, 180].
HEADING_COLUMNS = ('psi1_deg', 'psi2_deg', 'psi3_deg')


def heading_deg(qz: float, qw: float) -> float:
    """Heading (deg, (-180, 180]) of a pose whose orientation is a rotation about z."""
    return wrap_angle(math.degrees(2.0 * math.atan2(qz, qw)), 180.0)


def third_side(d1: float, d2: float, theta_deg: float) -> float:
    """Desired ``|z3|`` for link lengths d1, d2 (m) and angle theta (deg).

    ``d3^2 = d1^2 + d2^2 + 2 d1 d2 cos(theta)`` (footnote to eq. edynmW): the
    angle from z1 to z2 is the exterior angle at agent 2.
    """
    th = math.radians(theta_deg)
    return math.sqrt(max(d1 * d1 + d2 * d2 + 2.0 * d1 * d2 * math.cos(th), 0.0))


def inter_angle_deg(z1, z2) -> float:
    """Signed angle from z1 to z2, degrees in (-180, 180]."""
    cross = z1[0] * z2[1] - z1[1] * z2[0]
    dot = z1[0] * z2[0] + z1[1] * z2[1]
    return math.degrees(math.atan2(cross, dot))


def wrap_deg(a):
    """Wrap degrees to (-180, 180] (:func:`triflex_core.control.wrap_angle`).

    Takes floats or arrays.
    """
    return wrap_angle(a, 180.0)


def angle_difference_deg(a: float, b: float) -> float:
    """Return ``a - b`` wrapped to (-180, 180] degrees."""
    return wrap_deg(a - b)


def formation_metrics(positions, d1: float, d2: float, d3_target: float = math.nan,
                      speed: float = math.nan) -> Dict[str, float]:
    """Return the metrics of :data:`METRIC_NAMES` for world positions, m.

    The positions are the (x, y) of agents 1, 2, 3.

    ``e3`` is NaN where ``d3_target`` is NaN; ``speed`` is passed through.
    """
    (x1, y1), (x2, y2), (x3, y3) = positions
    z1, z2 = (x1 - x2, y1 - y2), (x2 - x3, y2 - y3)
    d3 = math.hypot(x3 - x1, y3 - y1)
    return {
        'e1': math.hypot(*z1) - d1,
        'e2': math.hypot(*z2) - d2,
        'd3': d3,
        'e3': d3 - d3_target,
        'angle_deg': inter_angle_deg(z1, z2),
        'speed': speed,
    }


def position_columns(n: int) -> Tuple[str, ...]:
    """Return ``x1, y1, .., xn, yn``: the CSV's position columns."""
    return tuple(f'{c}{j}' for j in range(1, n + 1) for c in 'xy')


def as_complex(p):
    """Return points (..., 2) as complex numbers x + iy."""
    p = np.asarray(p, dtype=float)
    return p[..., 0] + 1j * p[..., 1]


def shape_error(positions, desired, mirror: bool = False) -> np.ndarray:
    """Return the RMS distance, m, of each formation from the desired shape placed best.

    The desired shape (n, 2) is moved and turned (not scaled) to fit each formation of
    ``positions`` (..., n, 2) in the least-squares sense (orthogonal Procrustes in the plane);
    with ``mirror`` its mirror image is fitted instead.
    """
    q = as_complex(positions)
    d = as_complex(desired)
    if mirror:
        d = np.conj(d)
    q = q - q.mean(axis=-1, keepdims=True)
    d = d - d.mean()
    turn = np.sum(q * np.conj(d), axis=-1)            # best rotation: the phase of <q, d>
    unit = np.where(np.abs(turn) > 0.0, turn / np.where(np.abs(turn) > 0.0, np.abs(turn),
                                                        1.0), 1.0)
    residual = q - unit[..., None] * d
    return np.sqrt(np.mean(np.abs(residual) ** 2, axis=-1))


@dataclass(frozen=True)
class Target:
    """What a formation of any size should reach: its links, corners and shape.

    Attributes
    ----------
    links : tuple of (int, int)
        ``(tail, head)`` of each link ``z_k = p_tail - p_head``.
    distances : tuple of float
        Desired ``|z_k|``, m.
    corners : tuple of int
        The agents that hold an angle, in order.
    angles_deg : tuple of float
        Their desired signed angles from ``z_{j-1}`` to ``z_j``, deg.
    shape : ndarray, shape (n, 2)
        The desired positions, m.
    """

    links: Tuple[Tuple[int, int], ...]
    distances: Tuple[float, ...]
    corners: Tuple[int, ...]
    angles_deg: Tuple[float, ...]
    shape: np.ndarray

    @property
    def n(self) -> int:
        return len(self.shape)

    @property
    def names(self) -> Tuple[str, ...]:
        """Return the metric names: ``e<k>``, ``angle<j>_deg``, shape errors, speed."""
        return (tuple(f'e{k}' for k in range(1, len(self.links) + 1))
                + tuple(f'angle{j}_deg' for j in self.corners)
                + ('shape_error', 'mirror_error', 'speed'))

    @property
    def columns(self) -> Tuple[str, ...]:
        """Return the monitor's CSV columns: ``t``, the positions, :attr:`names`."""
        return ('t',) + position_columns(self.n) + self.names


def target_of(graph, shape) -> Target:
    """Return the :class:`Target` of a formation's graph and desired shape (n, 2), m.

    Every link of the graph keeps the desired shape's length; the agents that join two
    links hold its angles (:func:`triflex_core.laws.desired_shape` gives the shape a
    law's parameters name).
    """
    p = np.asarray(shape, dtype=float)
    z = np.array([p[a - 1] - p[b - 1] for a, b in graph.links])
    corners = tuple(j for j in graph.agents if graph.inner(j))
    angles = tuple(inter_angle_deg(z[graph.end_link(j) - 1], z[graph.lead_link(j) - 1])
                   for j in corners)
    return Target(graph.links, tuple(float(math.hypot(*v)) for v in z), corners, angles, p)


def formation_metrics_n(positions: Sequence[Sequence[float]], target: Target,
                        speed: float = math.nan) -> Dict[str, float]:
    """Return the metrics of :attr:`Target.names` for world positions (n, 2), m.

    ``speed`` (m/s) is passed through.
    """
    out = {}
    for k, ((a, b), d) in enumerate(zip(target.links, target.distances), start=1):
        (xa, ya), (xb, yb) = positions[a - 1], positions[b - 1]
        out[f'e{k}'] = math.hypot(xa - xb, ya - yb) - d
    n = target.n
    for j in target.corners:
        before, after = positions[(j - 2) % n], positions[j % n]
        here = positions[j - 1]
        out[f'angle{j}_deg'] = inter_angle_deg((before[0] - here[0], before[1] - here[1]),
                                               (here[0] - after[0], here[1] - after[1]))
    p = np.asarray(positions, dtype=float)
    out['shape_error'] = float(shape_error(p, target.shape))
    out['mirror_error'] = float(shape_error(p, target.shape, mirror=True))
    out['speed'] = speed
    return out


def batch_metrics(p, d1: float, d2: float):
    """e1, e2 (m) and the inter-angle (deg, (-180, 180]) for positions (..., 3, 2).

    The vectorised twin of :func:`formation_metrics` for the batch studies (NumPy on
    arrays of formations; the monitor's per-sample scalar form is several times faster on
    one formation).  Tests hold the two equal to 1e-12.
    """
    p = np.asarray(p, dtype=float)
    z1 = p[..., 0, :] - p[..., 1, :]
    z2 = p[..., 1, :] - p[..., 2, :]
    e1 = np.hypot(z1[..., 0], z1[..., 1]) - d1
    e2 = np.hypot(z2[..., 0], z2[..., 1]) - d2
    ang = np.degrees(np.arctan2(z1[..., 0] * z2[..., 1] - z1[..., 1] * z2[..., 0],
                                z1[..., 0] * z2[..., 0] + z1[..., 1] * z2[..., 1]))
    return e1, e2, ang


@dataclass
class ConvergenceTracker:
    """Decides when a run has converged, in O(1) time and memory per sample.

    A sample is *in band* when every tracked quantity with an expected value
    is within its tolerance of it.  It is *settled* when, in addition, every
    tracked quantity without an expected value is within its tolerance of
    its value at the start of the current settled stretch.  The run has
    converged once samples have been settled for ``hold`` seconds.

    Parameters
    ----------
    tolerances : dict
        Name to tolerance (same unit as the metric; angles in degrees and
        compared modulo 360).
    expected : dict
        Name to expected value; NaN or missing means "settle on any value".
    hold : float
        How long the settled stretch must last, s.
    """

    tolerances: Dict[str, float]
    expected: Dict[str, float]
    hold: float

    def __post_init__(self):
        self._anchor: Optional[Dict[str, float]] = None
        self._since: Optional[float] = None
        self._in_band_since: Optional[float] = None

    @staticmethod
    def _diff(name, value, ref):
        if name.startswith('angle'):
            return abs(angle_difference_deg(value, ref))
        return abs(value - ref)

    def _in_band(self, sample) -> bool:
        for name, tol in self.tolerances.items():
            value = sample[name]
            exp = self.expected.get(name, math.nan)
            if not math.isfinite(value):
                return False
            if math.isfinite(exp) and self._diff(name, value, exp) > tol:
                return False
        return True

    def update(self, t: float, sample: Dict[str, float]) -> bool:
        """Feed one sample at time t (s); return whether converged."""
        if not self._in_band(sample):
            self._anchor = self._since = self._in_band_since = None
            return False
        if self._in_band_since is None:
            self._in_band_since = t
        drifted = self._anchor is None or any(
            self._diff(name, sample[name], self._anchor[name]) > tol
            for name, tol in self.tolerances.items()
            if not math.isfinite(self.expected.get(name, math.nan)))
        if drifted:
            self._anchor = {name: sample[name] for name in self.tolerances}
            self._since = t
        return t - self._since >= self.hold

    @property
    def settled_since(self) -> Optional[float]:
        """Start of the current settled stretch, s, or None."""
        return self._since

    @property
    def in_band_since(self) -> Optional[float]:
        """Start of the current stretch within tolerance of the expected values, s, or None.

        This is the settling time when the run ends in band.
        """
        return self._in_band_since
