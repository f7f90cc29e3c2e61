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

from dataclasses import dataclass
from typing import Optional

import numpy as np

from triflex_core.formation import ShapeError

__all__ = ['ShapeError', 'Verdict', 'desired_shape', 'jacobian', 'rigid_motions',
           'shape_eigenvalues', 'check', 'RATE_TOLERANCE']

#: Below this rate (1/s; a time constant of 11.6 days) a shape counts as not exponentially
#: stable: the finite-difference Jacobian is good to about 1e-9 1/s at the sizes triflex
#: allows.
RATE_TOLERANCE = 1e-6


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


def desired_shape(law) -> np.ndarray:
    """Return the desired positions of a law's agents, m (its ``shape()``).

    Raises
    ------
    ShapeError
        If the law describes no single shape.
    """
    return law.shape()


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


def jacobian(law, p: np.ndarray, step: Optional[float] = None) -> np.ndarray:
    """Return the (2n, 2n) Jacobian of the closed loop at positions ``p``, 1/s.

    By central differences of ``step`` (m; default 1e-6 of the shape's size), coordinates
    ordered x1 .. xn, y1 .. yn.
    """
    n = law.n
    h = step if step is not None else 1e-6 * max(1.0, float(np.abs(p).max()))

    def f(x):
        u = law.velocity(np.stack([x[:n], x[n:]], axis=1))
        return np.concatenate([u[:, 0], u[:, 1]])

    x0 = np.concatenate([p[:, 0], p[:, 1]])
    cols = []
    for k in range(2 * n):
        dx = np.zeros(2 * n)
        dx[k] = h
        cols.append((f(x0 + dx) - f(x0 - dx)) / (2.0 * h))
    return np.stack(cols, axis=1)


def shape_eigenvalues(law, p: Optional[np.ndarray] = None) -> np.ndarray:
    """Return the shape's 2n - 3 eigenvalues, 1/s, largest real part first.

    They are the closed loop's at the desired shape (or at ``p``), less the rigid
    motions' three zeros.
    """
    p = law.shape() if p is None else np.asarray(p, dtype=float)
    j = jacobian(law, p)
    t = rigid_motions(p)
    q, _ = np.linalg.qr(np.concatenate([t, np.eye(len(j))], axis=1))
    q = q[:, 3:len(j)]
    ev = np.linalg.eigvals(q.T @ j @ q)
    return ev[np.argsort(-ev.real)]


def check(law) -> Verdict:
    """Return the stability verdict of a law's desired shape.

    ``law`` is a :class:`~triflex_core.formation.Roster` or any law with ``n``,
    ``velocity(positions)`` and ``shape()`` (:mod:`triflex_core.ring_scale`).

    Raises
    ------
    ShapeError
        If the roster describes no single shape (:func:`desired_shape`).
    """
    ev = shape_eigenvalues(law)
    worst = complex(ev[0])
    rate = -worst.real
    return Verdict(stable=rate > RATE_TOLERANCE, rate=rate, eigenvalue=worst,
                   eigenvalues=tuple(complex(x) for x in ev))
