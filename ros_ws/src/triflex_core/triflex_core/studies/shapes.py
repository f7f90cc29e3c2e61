"""Random desired shapes for the stability studies: chains, convex and non-convex polygons.

Pure NumPy.  Every generator takes a :class:`numpy.random.Generator`, so a study is
repeatable from its seed.  Sizes are in metres.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ['random_chain', 'random_convex_polygon', 'random_nonconvex_polygon', 'is_convex']


def random_chain(n: int, rng: np.random.Generator, lengths=(5.0, 30.0),
                 max_angle: float = 0.9 * math.pi):
    """Return ``(distances, angles)`` of a random chain of ``n`` agents.

    The ``n - 1`` distances are uniform in ``lengths`` (m); each interior agent's angle is
    uniform in ``(-max_angle, max_angle)`` (rad), the two ends' are NaN.
    """
    d = rng.uniform(lengths[0], lengths[1], n - 1)
    inner = rng.uniform(-max_angle, max_angle, n - 2)
    return tuple(float(x) for x in d), (math.nan,) + tuple(float(a) for a in inner) + \
        (math.nan,)


def _on_circle(n: int, rng: np.random.Generator, min_gap: float) -> np.ndarray:
    """Return ``n`` sorted angles on the circle, rad.

    No two are closer than ``min_gap`` of an even spacing.
    """
    while True:
        ang = np.sort(rng.uniform(0.0, 2.0 * math.pi, n))
        gaps = np.diff(np.concatenate([ang, ang[:1] + 2.0 * math.pi]))
        if gaps.min() >= min_gap * 2.0 * math.pi / n:
            return ang


def random_convex_polygon(n: int, rng: np.random.Generator, size=(5.0, 30.0),
                          min_gap: float = 0.2) -> np.ndarray:
    """Return the (n, 2) vertices of a random convex polygon, counter-clockwise.

    The vertices lie on a circle of radius uniform in ``size`` (m), at sorted random
    angles with no gap below ``min_gap`` of the even spacing.
    """
    ang = _on_circle(n, rng, min_gap)
    radius = rng.uniform(size[0], size[1])
    return np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)


def random_nonconvex_polygon(n: int, rng: np.random.Generator, size=(5.0, 30.0),
                             inner: float = 0.3, min_gap: float = 0.2) -> np.ndarray:
    """Return the (n, 2) vertices of a random simple non-convex polygon, counter-clockwise.

    A star-shaped polygon: sorted random angles as for :func:`random_convex_polygon`, each
    vertex at a radius uniform in ``(inner, 1)`` of the size; drawn again until at least
    one vertex is reflex.
    """
    while True:
        ang = _on_circle(n, rng, min_gap)
        radius = rng.uniform(size[0], size[1]) * rng.uniform(inner, 1.0, n)
        p = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
        if not is_convex(p):
            return p


def is_convex(vertices) -> bool:
    """Tell whether a counter-clockwise polygon is convex.

    It is when it turns left (or goes straight) at every vertex.
    """
    p = np.asarray(vertices, dtype=float)
    a = np.roll(p, -1, axis=0) - p
    b = np.roll(a, -1, axis=0)
    return bool(np.all(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0] >= 0.0))
