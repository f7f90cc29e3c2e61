"""How formations of any size form from random starts: the batch integrator and the basins.

Pure NumPy.  :func:`integrate` advances a batch of formations of one law (a
:class:`~triflex_core.formation.Roster` or a :class:`~triflex_core.ring_scale.ScaleFreeRing`)
with explicit Euler steps and records, for each, when it entered the band around the desired
shape for good; :func:`shape_error` measures how far a formation is from the desired shape
modulo translation and rotation (and from its mirror image); :func:`basin_study` sorts random
starts by where they end: the desired shape, its mirror image, another resting shape, or
still moving.  Distances in metres, times in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict

import numpy as np

from triflex_core.metrics import as_complex, shape_error

__all__ = ['shape_error', 'Batch', 'integrate', 'random_starts', 'basin_study', 'perturbed_run']


@dataclass
class Batch:
    """Where a batch of formations ended.

    Attributes
    ----------
    final : ndarray, shape (B, n, 2)
        Positions at the end, m.
    speed : ndarray, shape (B,)
        The fastest agent's speed at the end, m/s.
    error : ndarray, shape (B,)
        :func:`shape_error` at the end, m.
    mirror_error : ndarray, shape (B,)
        The same against the mirror image, m.
    since : ndarray, shape (B,)
        Start of the last stretch within the band that lasted to the end, s (NaN: not in
        the band at the end).
    t_end : float
        The simulated time, s.
    """

    final: np.ndarray
    speed: np.ndarray
    error: np.ndarray
    mirror_error: np.ndarray
    since: np.ndarray
    t_end: float


def integrate(law, p0, dt: float, t_end: float, tol_m: float = 0.01,
              check_every: int = 10) -> Batch:
    """Advance formations ``p0`` (B, n, 2) under ``law`` to ``t_end`` with Euler steps ``dt``.

    Every ``check_every`` steps the band is checked: :func:`shape_error` below ``tol_m``.
    """
    p = np.array(p0, dtype=float)
    desired = law.shape()
    since = np.full(p.shape[0], np.nan)
    steps = int(round(t_end / dt))
    for k in range(1, steps + 1):
        p = p + dt * law.velocity(p)
        if k % check_every == 0 or k == steps:
            inside = shape_error(p, desired) < tol_m
            since = np.where(inside, np.where(np.isnan(since), k * dt, since), np.nan)
    u = law.velocity(p)
    return Batch(final=p, speed=np.sqrt((u ** 2).sum(axis=-1)).max(axis=-1),
                 error=shape_error(p, desired), mirror_error=shape_error(p, desired, True),
                 since=since, t_end=steps * dt)


def random_starts(desired, count: int, rng: np.random.Generator,
                  spread: float = 1.0) -> np.ndarray:
    """Return ``count`` random starts (count, n, 2), m.

    Every agent is uniform in the square of side ``2 spread R`` around the desired shape's
    centre, ``R`` its largest radius.
    """
    desired = np.asarray(desired, dtype=float)
    centre = desired.mean(axis=0)
    radius = np.abs(as_complex(desired) - complex(*centre)).max()
    half = spread * radius
    return centre + rng.uniform(-half, half, size=(count,) + desired.shape)


def basin_study(law, count: int = 200, seed: int = 0, dt: float = 0.05,
                t_end: float = 1000.0, tol_m: float = 0.01, rest: float = 1e-3,
                spread: float = 1.0) -> Dict[str, object]:
    """Sort random starts by where they end under ``law``.

    Returns
    -------
    dict
        ``count``; ``desired`` (in the band at the end), ``mirror`` (within ``tol_m`` of
        the mirror image), ``other`` (resting, every agent slower than ``rest`` m/s, in
        neither), ``moving`` (the rest); ``median_time`` and ``p95_time`` (s) of entering the
        desired band for good, over those that did.
    """
    rng = np.random.default_rng(seed)
    desired = law.shape()
    batch = integrate(law, random_starts(desired, count, rng, spread), dt, t_end, tol_m)
    desired_end = batch.error < tol_m
    mirror = ~desired_end & (batch.mirror_error < tol_m)
    other = ~desired_end & ~mirror & (batch.speed < rest)
    times = batch.since[desired_end]
    return {'count': count, 'desired': int(desired_end.sum()), 'mirror': int(mirror.sum()),
            'other': int(other.sum()), 'moving': int((~desired_end & ~mirror & ~other).sum()),
            'median_time': float(np.median(times)) if times.size else float('nan'),
            'p95_time': float(np.percentile(times, 95)) if times.size else float('nan')}


def perturbed_run(law, rate: float, fraction: float = 1e-3, seed: int = 0,
                  dt: float = 0.05, t_max: float = 1200.0):
    """Return ``(start, middle, end, t_end)``: a run of ``law`` from its desired shape perturbed.

    Every agent is moved by a random vector of RMS length ``fraction`` of the shape's
    largest radius; the law is integrated with Euler steps ``dt`` for ``t_end = 6 / |rate|``
    seconds (at most ``t_max``), ``rate`` the stability check's slowest rate (1/s): six
    time constants of the slowest mode, growing or decaying.  The three errors are the
    shape errors (:func:`shape_error`, m) at 0, ``t_end / 2`` and ``t_end``.  Once the
    faster modes have died (by the middle), a stable shape's error still falls and an
    unstable one's grows: ``end < middle`` or ``end > middle``.
    """
    desired = np.asarray(law.shape(), dtype=float)
    rng = np.random.default_rng(seed)
    radius = float(np.abs(as_complex(desired) - as_complex(desired).mean()).max())
    kick = rng.normal(0.0, 1.0, desired.shape)
    kick *= fraction * radius / np.sqrt(np.mean(np.sum(kick ** 2, axis=-1)))
    half = 0.5 * min(6.0 / max(abs(rate), 1e-9), t_max)
    first = integrate(law, (desired + kick)[None], dt, half, tol_m=0.0, check_every=10 ** 9)
    second = integrate(law, first.final, dt, half, tol_m=0.0, check_every=10 ** 9)
    return (float(shape_error(desired + kick, desired)), float(first.error[0]),
            float(second.error[0]), first.t_end + second.t_end)
