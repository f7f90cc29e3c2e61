"""Centralised reference model and vectorised batch integrator (pure NumPy).

The same dynamics as the distributed system, written once in world
coordinates: ``p_i' = u_i`` with the laws of eqs. 3flex, 3flexmu, 3flexW3
(Garcia de Marina, Sun, Cao, Anderson, IFAC 2017) evaluated by
:func:`triflex_agents.control.formation_velocity` on the true positions, and
the simulator's explicit Euler step.  In lockstep mode with noise off, the
distributed run (separate nodes, each in its own rotated and translated
frame, over DDS) must follow it step for step; any difference is rounding.

:func:`simulate` advances one formation and keeps every step;
:func:`integrate_batch` advances many initial conditions together (one NumPy
operation per step for the whole batch, no Python loop over them) and keeps
only what a study needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from triflex_agents.control import FormationGains, formation_velocity

__all__ = ['simulate', 'BatchResult', 'integrate_batch', 'batch_metrics', 'wrap_deg']


def simulate(initial_positions, gains: FormationGains, dt: float, steps: int,
             range_bias: Optional[Sequence[float]] = None, delay_steps: int = 0) -> np.ndarray:
    """Positions of one formation at every step.

    Parameters
    ----------
    initial_positions : array_like, shape (3, 2) or (6,)
        World positions at t = 0, m.
    gains : FormationGains
        Controller parameters.
    dt : float
        Euler step, s.
    steps : int
        Number of steps.
    range_bias : sequence of 4 float, optional
        Constant range biases, m, as in
        :func:`~triflex_agents.control.formation_velocity`.  (The simulator
        clips a biased range at 0 m; with biases smaller than the distances
        that never happens.)
    delay_steps : int
        Every agent acts on measurements this many steps old, and stays still
        until the first one arrives (the simulator's ``delay_steps``).

    Returns
    -------
    ndarray, shape (steps + 1, 3, 2)
        Row k is the state at t = k dt, m.
    """
    p = np.array(initial_positions, dtype=float).reshape(3, 2)
    out = np.empty((steps + 1, 3, 2))
    out[0] = p
    for k in range(steps):
        if k >= delay_steps:
            p = p + dt * formation_velocity(out[k - delay_steps], gains, range_bias)
        out[k + 1] = p
    return out


def wrap_deg(a):
    """Angles wrapped to [-180, 180) degrees."""
    return np.remainder(np.asarray(a) + 180.0, 360.0) - 180.0


def batch_metrics(p, d1: float, d2: float):
    """e1, e2 (m) and the inter-angle (deg) for positions (..., 3, 2)."""
    z1 = p[..., 0, :] - p[..., 1, :]
    z2 = p[..., 1, :] - p[..., 2, :]
    e1 = np.hypot(z1[..., 0], z1[..., 1]) - d1
    e2 = np.hypot(z2[..., 0], z2[..., 1]) - d2
    ang = np.degrees(np.arctan2(z1[..., 0] * z2[..., 1] - z1[..., 1] * z2[..., 0],
                                z1[..., 0] * z2[..., 0] + z1[..., 1] * z2[..., 1]))
    return e1, e2, ang


@dataclass
class BatchResult:
    """What :func:`integrate_batch` keeps.

    Attributes
    ----------
    final : ndarray, shape (N, 3, 2)
        Positions at the end, m.
    final_velocity : ndarray, shape (N, 3, 2)
        Velocities at the end, m/s.
    converge_time : ndarray, shape (N,)
        Time from which each sample stayed within the band of the target
        (checked every ``check_every`` steps), s; NaN if it ends outside.
    t_end : float
        Simulated time at the end, s.
    """

    final: np.ndarray
    final_velocity: np.ndarray
    converge_time: np.ndarray
    t_end: float


def integrate_batch(initial_positions, gains: FormationGains, dt: float, steps: int,
                    target=None, tol_m: float = 0.01, tol_deg: float = 0.1,
                    check_every: int = 10, range_bias=None) -> BatchResult:
    """Advance N formations together with explicit Euler steps.

    Parameters
    ----------
    initial_positions : array_like, shape (N, 3, 2)
        World positions at t = 0, m.
    gains : FormationGains
        Controller parameters (the same for every sample).
    dt : float
        Step, s.
    steps : int
        Number of steps.
    target : tuple (e1, e2, angle_deg), optional
        The end state whose band defines the convergence time; the angle may
        be NaN (any angle).  Without it no convergence time is tracked.
    tol_m, tol_deg : float
        Band around ``target``, m and degrees.
    check_every : int
        Steps between checks of the band (the time resolution).
    range_bias : sequence of 4 float, optional
        Range biases, m, as in :func:`simulate`.

    Returns
    -------
    BatchResult
    """
    p = np.array(initial_positions, dtype=float)
    if p.ndim != 3 or p.shape[1:] != (3, 2):
        raise ValueError(f'initial_positions must have shape (N, 3, 2), got {p.shape}')
    since = np.full(p.shape[0], np.nan)   # start of each sample's current stretch in band

    def check(t):
        e1, e2, ang = batch_metrics(p, gains.d1, gains.d2)
        ok = (np.abs(e1 - target[0]) <= tol_m) & (np.abs(e2 - target[1]) <= tol_m)
        if not math.isnan(target[2]):
            ok &= np.abs(wrap_deg(ang - target[2])) <= tol_deg
        since[ok & np.isnan(since)] = t
        since[~ok] = np.nan

    if target is not None:
        check(0.0)
    for k in range(1, steps + 1):
        p += dt * formation_velocity(p, gains, range_bias)
        if target is not None and (k % check_every == 0 or k == steps):
            check(k * dt)
    return BatchResult(p, formation_velocity(p, gains, range_bias), since, steps * dt)
