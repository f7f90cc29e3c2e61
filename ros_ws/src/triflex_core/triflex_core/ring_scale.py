r"""The scale-free ring: a polygon of any size whose scale one link sets.

Pure NumPy.  In the ring of :mod:`triflex_core.formation` every link holds its own distance,
so the polygon's scale is fixed everywhere at once.  Here only the link ``z_1 = p_1 - p_2``
holds a distance; every agent holds the *shape* of its corner instead: its desired side
ratio ``rho_j = d_j / d_{j-1}`` and the paper's signed angle ``theta_j`` from ``z_{j-1}`` to
``z_j``.  In complex numbers (the plane as C), with ``a_j = p_{j-1} - p_j`` and
``b_j = p_{j+1} - p_j`` the two relative positions agent ``j`` measures,

.. math::

    u_j = k \left((1 - \lambda_j)\, a_j + \lambda_j\, b_j\right), \qquad
    \lambda_j = \frac{1}{1 + \rho_j e^{i \theta_j}},

the velocity towards the point its two neighbours would put it at in the desired polygon:
zero exactly when ``z_j = rho_j e^{i theta_j} z_{j-1}``.  Multiplying by the complex
``lambda_j`` rotates and scales, which commutes with the rotation of the agent's frame, so
each agent evaluates it in its own frame from its own range/bearing measurements.  This
term alone holds every similar copy of the polygon: its equilibria are the desired shape at
any place, orientation *and scale*.  Agents 1 and 2, the ends of ``z_1``, add the distance
gradient of that link with a signed gain ``g``:

.. math::

    u_1 \mathrel{+}= -g\, h_1 e_1, \qquad u_2 \mathrel{+}= g\, h_1 e_1, \qquad
    e_1 = |z_1| - d_1,

which pins the scale; changing ``d_1`` alone rescales the whole polygon.  Every agent also
runs the paper's angle bias (eq. 3flexW3), ``c (W(theta_j/2) h_{j-1} - W(theta_j/2)^T h_j)``
with ``h_k = z_k / |z_k|``: scale-free too (unit vectors only), zero at the desired angle,
and it steadies the corners of long rings (measured: the shape term alone leaves about 2
in 100 random non-convex ten-agent polygons unstable, with ``c = 5`` m/s none of 150).  The
scale term moves the shape term's zero eigenvalue of scale by an amount whose sign depends on the
polygon (the left eigenvector of that mode), so :func:`design` tries a few gains of both
signs and keeps the one whose stability check (:func:`triflex_core.stability.check`) is
best.

Units: distances in metres, angles in radians, ``k`` and ``g`` in 1/s, ``c`` in m/s.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, replace
from typing import Mapping, Sequence, Tuple

import numpy as np

from triflex_core.control import (MAX_DISTANCE, MAX_GAIN, MeasurementError, ParameterError,
                                  link_from_range_bearing)
from triflex_core.formation import CLOSURE_TOLERANCE, Graph, ShapeError

__all__ = ['ScaleFreeRing', 'ring_of_polygon', 'design', 'SCALE_GAINS', 'ANGLE_GAINS']

#: The scale gains :func:`design` tries, 1/s, in order (the first of the best is kept).
SCALE_GAINS = (0.3, -0.3, 0.1, -0.1, 1.0, -1.0, 0.03, -0.03)
#: The angle gains :func:`design` falls back on, m/s, in order, while no scale gain holds.
ANGLE_GAINS = (20.0, 50.0)


@dataclass(frozen=True)
class ScaleFreeRing:
    """A ring of ``n`` agents holding a polygon's shape, its scale set by link ``z_1``.

    Parameters
    ----------
    n : int
        Number of agents, 3 or more.
    ratios : sequence of float
        Each agent's desired side ratio ``rho_j = d_j / d_{j-1}`` (``d_0`` is ``d_n``), > 0.
    angles : sequence of float
        Each agent's desired signed angle ``theta_j`` from ``z_{j-1}`` to ``z_j``, rad, in
        ``(-pi, pi)``.
    d1 : float
        The length of the scale link ``z_1``, m, in ``(0, 1e4]``.
    shape_gain : float
        ``k``, 1/s, > 0.
    scale_gain : float
        ``g``, 1/s (either sign; 0 leaves the scale free).
    angle_gain : float
        ``c`` of every agent's angle bias, m/s, ``|c| <= 100``.

    Raises
    ------
    ParameterError
        If a value is out of its domain, or the ratios and angles describe no closed
        polygon.
    """

    n: int
    ratios: Tuple[float, ...]
    angles: Tuple[float, ...]
    d1: float
    shape_gain: float = 1.0
    scale_gain: float = 0.3
    angle_gain: float = 5.0

    def __post_init__(self):
        if not isinstance(self.n, int) or self.n < 3:
            raise ParameterError(f'a ring has at least 3 agents, got {self.n!r}')
        if len(self.ratios) != self.n or len(self.angles) != self.n:
            raise ParameterError(f'a ring of {self.n} agents has {self.n} ratios and angles, '
                                 f'got {len(self.ratios)} and {len(self.angles)}')
        if not all(math.isfinite(r) and r > 0.0 for r in self.ratios):
            raise ParameterError(f'every side ratio must be positive, got {self.ratios!r}')
        if not all(-math.pi < a < math.pi for a in self.angles):
            raise ParameterError('every angle must be in the open interval (-180, 180) '
                                 'degrees')
        if not (math.isfinite(self.d1) and 0.0 < self.d1 <= MAX_DISTANCE):
            raise ParameterError(f'd1 must be in (0, {MAX_DISTANCE:g}] m, got {self.d1!r}')
        if not (math.isfinite(self.shape_gain) and self.shape_gain > 0.0):
            raise ParameterError(f'the shape gain must be positive, got {self.shape_gain!r}')
        if not (math.isfinite(self.angle_gain) and abs(self.angle_gain) <= MAX_GAIN):
            raise ParameterError(f'the angle gain must be in [-{MAX_GAIN:g}, {MAX_GAIN:g}] '
                                 f'm/s, got {self.angle_gain!r}')
        self.shape()                                  # refuses values that do not close

    @property
    def graph(self) -> Graph:
        """Return who measures whom: a ring of ``n`` agents."""
        return Graph(self.n, 'ring')

    @property
    def corner(self) -> np.ndarray:
        """Return each agent's ``lambda_j`` (complex, shape (n,))."""
        return 1.0 / (1.0 + np.asarray(self.ratios) * np.exp(1j * np.asarray(self.angles)))

    def with_d1(self, d1: float) -> 'ScaleFreeRing':
        """Return the same ring with another scale link length ``d1``, m."""
        return replace(self, d1=d1)

    def shape(self) -> np.ndarray:
        """Return the desired positions of agents 1 .. n, m (agent 1 at 0, ``z_1`` along +x).

        Raises
        ------
        ShapeError
            If the ratios and angles do not close the polygon.
        """
        z = [complex(self.d1)]
        for j in range(2, self.n + 1):
            z.append(z[-1] * self.ratios[j - 1] * cmath.exp(1j * self.angles[j - 1]))
        back = z[-1] * self.ratios[0] * cmath.exp(1j * self.angles[0])   # z_{n+1} = z_1
        gap = abs(sum(z))
        if gap > CLOSURE_TOLERANCE * sum(abs(x) for x in z) or abs(back - z[0]) > \
                CLOSURE_TOLERANCE * abs(z[0]):
            raise ShapeError(f'the side ratios and angles do not close the polygon (the last '
                             f'link ends {gap:.4g} m from agent 1)')
        p = np.cumsum([0j] + [-x for x in z[:-1]])
        return np.stack([p.real, p.imag], axis=1)

    def velocity(self, positions, range_bias=None) -> np.ndarray:
        """Return the world-frame velocities at ``positions`` (..., n, 2), m/s.

        ``range_bias``, (n, 2) m, is each agent's constant bias on the range it reads of
        the agent before it and of the agent after it (eqs. ukib, ukjb); none by default.
        """
        p = np.asarray(positions, dtype=float)
        q = p[..., 0] + 1j * p[..., 1]
        a = np.roll(q, 1, axis=-1) - q
        b = np.roll(q, -1, axis=-1) - q
        if range_bias is not None:
            bias = np.asarray(range_bias, dtype=float).reshape(self.n, 2)
            a = _lengthen(a, bias[:, 0])
            b = _lengthen(b, bias[:, 1])
        lam = self.corner
        u = self.shape_gain * ((1.0 - lam) * a + lam * b)
        # agent 1 reads z_1 as -b_1, agent 2 as a_2, each with its own bias
        for j, seen, sign in ((0, -b[..., 0], -1.0), (1, a[..., 1], 1.0)):
            n1 = np.abs(seen)
            u[..., j] += sign * self.scale_gain * np.where(
                n1 > 0.0, seen / np.where(n1 > 0.0, n1, 1.0), 0.0) * (n1 - self.d1)
        z = q - np.roll(q, -1, axis=-1)
        n = np.abs(z)
        h = np.where(n > 0.0, z / np.where(n > 0.0, n, 1.0), 0.0)
        half = np.exp(0.5j * np.asarray(self.angles))
        u += self.angle_gain * (half * np.roll(h, 1, axis=-1) - np.conj(half) * h)
        return np.stack([u.real, u.imag], axis=-1)

    def agent_velocity(self, j: int, measurements: Mapping[int, Tuple[float, float]]
                       ) -> Tuple[float, float]:
        """Return agent ``j``'s command in its own frame, m/s.

        ``measurements`` holds its ``(range, bearing)`` (m, rad) of the agent before it and
        of the agent after it.

        Raises
        ------
        MeasurementError
            If a neighbour is missing or unexpected, or a value is not finite.
        """
        if not (isinstance(j, int) and 1 <= j <= self.n):
            raise ParameterError(f'agent_id must be 1 .. {self.n}, got {j!r}')
        before, after = (j - 2) % self.n + 1, j % self.n + 1
        if set(measurements) != {before, after}:
            extra = set(measurements) - {before, after}
            raise MeasurementError(f'agent {j} needs measurements of {sorted({before, after})},'
                                   f' got {sorted(measurements)}',
                                   'unexpected neighbour' if extra else 'missing neighbour')
        (_, rb), (_, ra) = (link_from_range_bearing(*measurements[k]) for k in (before, after))
        sb, sa = float(measurements[before][1]), float(measurements[after][1])
        a = cmath.rect(rb, sb)
        b = cmath.rect(ra, sa)
        lam = 1.0 / (1.0 + self.ratios[j - 1] * cmath.exp(1j * self.angles[j - 1]))
        u = self.shape_gain * ((1.0 - lam) * a + lam * b)
        if j in (1, 2):
            r, bearing = (ra, sa) if j == 1 else (rb, sb)   # the other end of z_1
            toward = cmath.rect(1.0, bearing) if r > 0.0 else 0j
            u += self.scale_gain * toward * (r - self.d1)  # -g h_1 e_1 at 1, +g h_1 e_1 at 2
        h_end = cmath.rect(1.0, sb) if rb > 0.0 else 0j     # h_{j-1}: towards j - 1
        h_lead = -cmath.rect(1.0, sa) if ra > 0.0 else 0j   # h_j: away from j + 1
        half = cmath.exp(0.5j * self.angles[j - 1])
        u += self.angle_gain * (half * h_end - half.conjugate() * h_lead)
        if not (math.isfinite(u.real) and math.isfinite(u.imag)):
            raise MeasurementError(f'the command overflows: ranges {rb!r} m and {ra!r} m',
                                   'non-finite')
        return (u.real, u.imag)


def _lengthen(v, bias):
    """Return complex vectors ``v`` made ``bias`` longer (a biased range), never below 0."""
    n = np.abs(v)
    unit = np.where(n > 0.0, v / np.where(n > 0.0, n, 1.0), 0.0)
    return unit * np.maximum(n + bias, 0.0)


def ring_of_polygon(vertices: Sequence[Sequence[float]], shape_gain: float = 1.0,
                    scale_gain: float = 0.3, angle_gain: float = 5.0) -> ScaleFreeRing:
    """Return the scale-free ring of the polygon with these vertices (agents 1 .. n), m."""
    p = np.asarray(vertices, dtype=float).reshape(-1, 2)
    q = p[:, 0] + 1j * p[:, 1]
    z = q - np.roll(q, -1)
    corner = z / np.roll(z, 1)                       # z_j / z_{j-1} = rho_j e^{i theta_j}
    return ScaleFreeRing(len(p), tuple(float(x) for x in np.abs(corner)),
                         tuple(float(x) for x in np.angle(corner)), float(abs(z[0])),
                         shape_gain, scale_gain, angle_gain)


def design(ring: ScaleFreeRing, gains: Sequence[float] = SCALE_GAINS,
           angle_gains: Sequence[float] = ANGLE_GAINS):
    """Return ``(ring, verdict)``: the ring with the gains whose stability check is best.

    With the ring's own angle gain, every scale gain of ``gains`` is tried and the one with
    the largest slowest rate kept; while none holds the shape, the same with each larger
    angle gain of ``angle_gains`` in turn (one non-convex ten-agent polygon in about a
    hundred needs ``c = 20`` or ``50`` m/s).  The verdict is that check's.
    """
    from triflex_core.stability import check
    best = None
    for c in (ring.angle_gain,) + tuple(angle_gains):
        for g in gains:
            candidate = replace(ring, scale_gain=g, angle_gain=c)
            verdict = check(candidate)
            if best is None or verdict.rate > best[1].rate:
                best = (candidate, verdict)
        if best[1].stable:
            break
    return best
