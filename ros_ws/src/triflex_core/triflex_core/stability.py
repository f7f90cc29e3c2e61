"""Each desired shape checked for stability before it runs.

Pure NumPy.  The closed loop of a formation, ``p' = f(p)`` with ``f`` the agents' law
(:func:`triflex_core.formation.formation_velocity_n`), has the desired shape ``p*`` as an
equilibrium, together with every rigid motion of it (the law is equivariant under
translations and rotations).  Its Jacobian ``J = df/dp`` at ``p*`` therefore sends the
three rigid motions (two translations and the rotation about the centroid) to zero; the
shape is **locally exponentially stable** (modulo those motions) when every other
eigenvalue of ``J`` has a negative real part.  Those eigenvalues are those of ``Q^T J Q``,
``Q`` an orthonormal basis of the complement of the rigid motions (in the basis ``[T, Q]``,
``J`` is block triangular because ``J T = 0``).  The slowest rate, 1/s, is minus the
largest real part: the local convergence rate of the shape.

:func:`desired_shape` builds ``p*`` from the roster's distances and angles (a chain needs an
angle at every interior agent, a ring at every agent, and the ring's values must close);
:func:`check` gives the verdict with the eigenvalue that decides it.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from triflex_core.formation import Roster, formation_velocity_n

__all__ = ['ShapeError', 'Verdict', 'desired_shape', 'jacobian', 'rigid_motions',
           'shape_eigenvalues', 'check', 'RATE_TOLERANCE', 'CLOSURE_TOLERANCE']

#: Below this rate (1/s; a time constant of 11.6 days) a shape counts as not exponentially
#: stable: the finite-difference Jacobian is good to about 1e-9 1/s at the sizes triflex
#: allows.
RATE_TOLERANCE = 1e-6
#: Largest gap, as a fraction of the ring's perimeter, between the last vertex the
#: distances and angles give and the first: a ring whose values leave a larger gap does
#: not close.
CLOSURE_TOLERANCE = 1e-6


class ShapeError(ValueError):
    """The roster describes no single shape (a free angle, or a ring that does not close)."""


@dataclass(frozen=True)
class Verdict:
    """The stability of a desired shape.

    Attributes
    ----------
    stable : bool
        Locally exponentially stable modulo translations and rotations.
    rate : float
        The slowest rate, 1/s: minus the largest real part of the shape's eigenvalues
        (negative when unstable).
    eigenvalue : complex
        That eigenvalue, 1/s.
    eigenvalues : tuple of complex
        All the shape's eigenvalues (2n - 3), 1/s, largest real part first.
    """

    stable: bool
    rate: float
    eigenvalue: complex
    eigenvalues: tuple

    def describe(self) -> str:
        """Say the verdict in one line."""
        lam = self.eigenvalue
        shown = f'{lam.real:+.3g}{lam.imag:+.3g}j 1/s' if abs(lam.imag) > 1e-12 \
            else f'{lam.real:+.3g} 1/s'
        if self.stable:
            return (f'locally exponentially stable: slowest rate {self.rate:.3g} 1/s '
                    f'(eigenvalue {shown}; time constant {1.0 / self.rate:.3g} s)')
        return (f'not locally exponentially stable: eigenvalue {shown} has real part '
                f'{"above" if lam.real > RATE_TOLERANCE else "at"} 0')


def desired_shape(roster: Roster) -> np.ndarray:
    """Return the desired positions of agents 1 .. n, m.

    Agent 1 is at the origin, ``z_1`` along +x, each next link turned by its agent's angle.

    Raises
    ------
    ShapeError
        If an agent that joins two links holds no angle (the shape is then not one shape:
        that angle is free), or a ring's values do not close.
    """
    free = [j for j in range(1, roster.n + 1)
            if roster.end_link(j) is not None and roster.lead_link(j) is not None
            and not roster.holds_angle(j)]
    if free:
        raise ShapeError('the angle at agent' + ('s ' if len(free) > 1 else ' ')
                         + ', '.join(map(str, free)) + ' is free (no angle gain): the '
                         'formation flexes there, so no single shape can be stable')
    heading = 0.0
    p = [0j]
    for k in range(1, roster.link_count + 1):
        if k > 1:
            heading += roster.angles[k - 1]       # the angle at agent k, from z_{k-1} to z_k
        z = roster.distances[k - 1] * cmath.exp(1j * heading)
        p.append(p[-1] - z)                       # z_k = p_k - p_{k+1}
    if roster.topology == 'ring':
        _check_closure(roster, p, heading)
        p = p[:-1]
    return np.array([[q.real, q.imag] for q in p])


def _check_closure(roster: Roster, p, last_heading: float) -> None:
    perimeter = sum(roster.distances)
    gap = abs(p[-1] - p[0])
    turn = cmath.phase(cmath.exp(-1j * last_heading))     # from z_n to z_1 (heading 0)
    miss = abs(cmath.phase(cmath.exp(1j * (turn - roster.angles[0]))))
    if miss > 1e-6:
        raise ShapeError(f'the angle at agent 1 is {math.degrees(roster.angles[0]):.6g} deg '
                         f'but the other values turn the ring by {math.degrees(turn):.6g} '
                         'deg there: they do not describe one polygon')
    if gap > CLOSURE_TOLERANCE * perimeter:
        raise ShapeError(f'the distances and angles do not close the ring: the last link '
                         f'ends {gap:.4g} m from agent 1 (a ring of {roster.n} agents needs '
                         'distances and angles of one polygon; give its vertices instead)')


def rigid_motions(p: np.ndarray) -> np.ndarray:
    """Return the (2n, 3) velocities of the rigid motions of positions ``p`` (n, 2).

    The columns are the two translations and the rotation about the centroid, each in the
    order x1 .. xn, y1 .. yn.
    """
    n = len(p)
    c = p - p.mean(axis=0)
    t = np.zeros((2 * n, 3))
    t[:n, 0] = 1.0
    t[n:, 1] = 1.0
    t[:n, 2], t[n:, 2] = -c[:, 1], c[:, 0]
    return t


def jacobian(roster: Roster, p: np.ndarray, step: Optional[float] = None) -> np.ndarray:
    """Return the (2n, 2n) Jacobian of the closed loop at positions ``p``, 1/s.

    By central differences of ``step`` (m; default 1e-6 of the shape's size), coordinates
    ordered x1 .. xn, y1 .. yn.
    """
    n = roster.n
    h = step if step is not None else 1e-6 * max(1.0, float(np.abs(p).max()))

    def f(x):
        u = formation_velocity_n(np.stack([x[:n], x[n:]], axis=1), roster)
        return np.concatenate([u[:, 0], u[:, 1]])

    x0 = np.concatenate([p[:, 0], p[:, 1]])
    cols = []
    for k in range(2 * n):
        dx = np.zeros(2 * n)
        dx[k] = h
        cols.append((f(x0 + dx) - f(x0 - dx)) / (2.0 * h))
    return np.stack(cols, axis=1)


def shape_eigenvalues(roster: Roster, p: Optional[np.ndarray] = None) -> np.ndarray:
    """Return the shape's 2n - 3 eigenvalues, 1/s, largest real part first.

    They are the closed loop's at the desired shape (or at ``p``), less the rigid
    motions' three zeros.
    """
    p = desired_shape(roster) if p is None else np.asarray(p, dtype=float)
    j = jacobian(roster, p)
    t = rigid_motions(p)
    q, _ = np.linalg.qr(np.concatenate([t, np.eye(len(j))], axis=1))
    q = q[:, 3:len(j)]
    ev = np.linalg.eigvals(q.T @ j @ q)
    return ev[np.argsort(-ev.real)]


def check(roster: Roster) -> Verdict:
    """Return the stability verdict of the roster's desired shape.

    Raises
    ------
    ShapeError
        If the roster describes no single shape (:func:`desired_shape`).
    """
    ev = shape_eigenvalues(roster)
    worst = complex(ev[0])
    rate = -worst.real
    return Verdict(stable=rate > RATE_TOLERANCE, rate=rate, eigenvalue=worst,
                   eigenvalues=tuple(complex(x) for x in ev))
