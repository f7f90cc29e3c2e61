"""Centralised reference model and vectorised batch integrator (pure NumPy).

The same dynamics as the distributed system, written once in world
coordinates: ``p_i' = u_i`` with the laws of eqs. 3flex, 3flexmu, 3flexW3
(Garcia de Marina, Sun, Cao, Anderson, IFAC 2017) evaluated by
:func:`triflex_core.control.formation_velocity` on the true positions, and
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

from triflex_core import kinematics as kin
from triflex_core.control import FormationGains, formation_velocity
from triflex_core.metrics import batch_metrics, wrap_deg

__all__ = ['simulate', 'simulate_robots', 'BatchResult', 'integrate_batch', 'in_band',
           'EulerKernel', 'velocity_of']


def velocity_of(law):
    """Return ``(n, f)``: the size and the world-frame law ``f(positions, range_bias)``.

    ``law`` is the paper's :class:`~triflex_core.control.FormationGains` (three agents,
    :func:`~triflex_core.control.formation_velocity`) or a controller of
    :mod:`triflex_core.laws` (its ``velocity``; range biases in the order of its graph's
    measured pairs).
    """
    if isinstance(law, FormationGains):
        return 3, lambda p, bias=None: formation_velocity(p, law, bias)
    return law.n, law.velocity


def simulate(initial_positions, gains, dt: float, steps: int,
             range_bias: Optional[Sequence[float]] = None, delay_steps: int = 0) -> np.ndarray:
    """Positions of one formation at every step.

    Parameters
    ----------
    initial_positions : array_like, shape (n, 2) or (2n,)
        World positions at t = 0, m.
    gains : FormationGains or a controller of :mod:`triflex_core.laws`
        The law (:func:`velocity_of`).
    dt : float
        Euler step, s.
    steps : int
        Number of steps.
    range_bias : sequence of 4 float, optional
        Constant range biases, m, as in
        :func:`~triflex_core.control.formation_velocity`.  (The simulator
        clips a biased range at 0 m; with biases smaller than the distances
        that never happens.)
    delay_steps : int
        Every agent acts on measurements this many steps old, and stays still
        until the first one arrives (the simulator's ``delay_steps``).

    Returns
    -------
    ndarray, shape (steps + 1, n, 2)
        Row k is the state at t = k dt, m.
    """
    n, velocity = velocity_of(gains)
    p = np.array(initial_positions, dtype=float).reshape(n, 2)
    out = np.empty((steps + 1, n, 2))
    out[0] = p
    for k in range(steps):
        if k >= delay_steps:
            p = p + dt * velocity(out[k - delay_steps], range_bias)
        out[k + 1] = p
    return out


def simulate_robots(initial_positions, gains, dt: float, steps: int,
                    robots, headings, sense: str = 'controlled'):
    """Return the controlled points and headings of one formation of robots at every step.

    The simulator's robots (:class:`triflex_core.world.RobotModel`) in world coordinates:
    each agent's law is :func:`~triflex_core.control.formation_velocity` on the sensed
    points (the controlled points, or the axle centres with ``sense='axle'``), which by
    the Lemma of eq. 3flexW is the world form of the law each robot evaluates in its own
    frame.  A holonomic robot moves with that velocity within its ``max_speed``; a
    unicycle turns it into its body frame, ``u_b = R(-psi) u``, commands
    ``(v, omega) = (u_b,x, u_b,y / l)`` (:func:`~triflex_core.kinematics.unicycle_command`),
    limited by :func:`~triflex_core.kinematics.saturate_twist`, and takes the unicycle's
    Euler step (:func:`~triflex_core.kinematics.unicycle_step`).

    Parameters
    ----------
    initial_positions : array_like, shape (n, 2) or (2n,)
        Controlled points at t = 0 (a holonomic robot's position), m.
    gains : FormationGains or a controller of :mod:`triflex_core.laws`
        The law (:func:`velocity_of`).
    dt : float
        Euler step, s.
    steps : int
        Number of steps.
    robots : sequence of n RobotModel
        Each agent's robot.
    headings : sequence of n float
        Initial headings, rad (used for unicycles).
    sense : str
        ``controlled`` or ``axle``.

    Returns
    -------
    positions : ndarray, shape (steps + 1, n, 2)
        Controlled points at t = k dt, m.
    headings : ndarray, shape (steps + 1, n)
        Headings, rad (0 for holonomic robots).
    """
    uni = np.array([r.unicycle for r in robots])
    ell = np.array([r.lookahead for r in robots])
    vmax = np.array([r.max_speed for r in robots])
    wmax = np.array([r.max_turn_rate for r in robots])
    n, velocity = velocity_of(gains)
    q = np.array(initial_positions, dtype=float).reshape(n, 2)
    psi = np.where(uni, np.asarray(headings, dtype=float), 0.0)
    axle = np.where(uni[:, None], kin.axle_centre(q, psi, ell), q)
    out, out_psi = np.empty((steps + 1, n, 2)), np.empty((steps + 1, n))
    out[0], out_psi[0] = q, psi
    for k in range(steps):
        u = velocity(axle if sense == 'axle' else q)                       # world frame
        q_next = q + dt * kin.saturate_velocity(u, vmax)
        c, s = np.cos(psi), np.sin(psi)
        v, omega = kin.unicycle_command(np.stack([c * u[:, 0] + s * u[:, 1],
                                                  -s * u[:, 0] + c * u[:, 1]], -1), ell)
        v, omega = kin.saturate_twist(v, omega, vmax, wmax)
        axle_next, psi_next = kin.unicycle_step(axle, psi, v, omega, dt)
        psi = np.where(uni, psi_next, 0.0)
        axle = np.where(uni[:, None], axle_next, q_next)
        q = np.where(uni[:, None], kin.controlled_point(axle, psi, ell), q_next)
        out[k + 1], out_psi[k + 1] = q, psi
    return out, out_psi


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
    p0 = np.array(initial_positions, dtype=float)
    if p0.ndim != 3 or p0.shape[1:] != (3, 2):
        raise ValueError(f'initial_positions must have shape (N, 3, 2), got {p0.shape}')
    since = np.full(p0.shape[0], np.nan)   # start of each sample's current stretch in band
    final = np.empty_like(p0)
    # The samples are independent: advance them in blocks, so that the
    # buffers of a huge batch stay bounded (on the benchmark machine a block
    # of 10,000 was as fast per sample as any smaller one).
    for lo in range(0, p0.shape[0], BLOCK):
        hi = min(lo + BLOCK, p0.shape[0])
        final[lo:hi] = _integrate_block(p0[lo:hi], gains, dt, steps, target, tol_m, tol_deg,
                                        check_every, range_bias, since[lo:hi])
    return BatchResult(final, formation_velocity(final, gains, range_bias), since, steps * dt)


BLOCK = 16384
"""Samples advanced together by :func:`integrate_batch`."""


def in_band(positions, gains: FormationGains, target, tol_m: float,
            tol_deg: float) -> np.ndarray:
    """Tell which of N formations are in the band of ``target``, (N,) bool.

    ``target`` is ``(e1, e2, angle_deg)``, the angle NaN for any; in band is
    ``|e_k - target_k| <= tol_m`` (m) for both links and the inter-angle within
    ``tol_deg`` (deg) of the target's.  ``positions``: (N, 3, 2), m.
    """
    e1, e2, ang = batch_metrics(positions, gains.d1, gains.d2)
    ok = (np.abs(e1 - target[0]) <= tol_m) & (np.abs(e2 - target[1]) <= tol_m)
    if not math.isnan(target[2]):
        ok &= np.abs(wrap_deg(ang - target[2])) <= tol_deg
    return ok


def _integrate_block(p0, gains, dt, steps, target, tol_m, tol_deg, check_every, range_bias, since):
    kernel = EulerKernel(p0, gains, dt, range_bias)

    def check(t):
        ok = in_band(kernel.positions(), gains, target, tol_m, tol_deg)
        since[ok & np.isnan(since)] = t
        since[~ok] = np.nan

    if target is not None:
        check(0.0)
    for k in range(1, steps + 1):
        kernel.step()
        if target is not None and (k % check_every == 0 or k == steps):
            check(k * dt)
    return kernel.positions()


class EulerKernel:
    """One explicit Euler step of N formations, in place.

    The same law as :func:`~triflex_core.control.formation_velocity`
    (the tests hold them equal to rounding), written for speed: the state is
    six contiguous rows (x1, y1, x2, y2, x3, y3) of N values, so both links
    are formed, normalised and scaled by single NumPy operations on (2, 2, N)
    blocks; every intermediate has a preallocated buffer, and ``dt`` is
    folded into the unit vectors.  A step is about twenty operations and
    allocates nothing.  A zero-length link gives a zero unit
    vector (the norm is clamped at 1e-300 m and 0 / 1e-300 is 0), as in the
    agents.
    """

    TINY = 1e-300

    def __init__(self, p0: np.ndarray, gains: FormationGains, dt: float, range_bias=None):
        n = p0.shape[0]
        self.state = np.ascontiguousarray(p0.reshape(n, 6).T)      # (6, N)
        self.dt = float(dt)
        b12, b21, b23, b32 = ((0.0,) * 4 if range_bias is None
                              else tuple(float(v) for v in range_bias))
        d = np.array([gains.d1, gains.d2])
        # |z_k| + bias - d_k = |z_k| - offset; agents 1 and 3 use (b12, b32), agent 2 (b21, b23)
        self.off_ends = (d - [b12, b32])[:, None]
        self.off_mid = None if (b21, b23) == (b12, b32) else (d - [b21, b23])[:, None]
        self.z = np.empty((2, 2, n))       # [link][x, y]
        self.norm = np.empty((2, n))
        self.inv = np.empty((2, n))
        self.h = np.empty((2, 2, n))       # unit vectors times dt
        self.f = np.empty((2, n))
        self.w = np.empty((2, 2, n))       # displacements along the links
        self.w2 = np.empty((2, 2, n)) if self.off_mid is not None else self.w
        self.f2 = np.empty((2, n)) if self.off_mid is not None else self.f
        self.mid = np.empty((2, n))        # agent 2's displacement
        self.tmp = np.empty((2, n))
        # agent 2's extra term (the unit vectors carry dt): biased
        # mu1 zh1 + mu2 zh2; triangle c (W(theta/2) zh1 - W(theta/2)^T zh2)
        self.law = gains.law
        self.mu = (gains.mu1, gains.mu2)
        ch, sh = gains.half_angle
        self.cw = (gains.c * ch, gains.c * sh)

    def positions(self) -> np.ndarray:
        return self.state.T.reshape(-1, 3, 2).copy()

    def step(self) -> None:
        st = self.state
        self.law_steps(st)
        np.subtract(st[0:2], self.w[0], out=st[0:2])     # agent 1: -zh1 e1
        np.add(st[4:6], self.w[1], out=st[4:6])          # agent 3: zh2 e2
        np.add(st[2:4], self.mid, out=st[2:4])

    def law_steps(self, st: np.ndarray) -> None:
        """``dt u_i`` of the law at the points ``st`` (6, N), into the buffers.

        Agent 1's is ``-w[0]``, agent 2's ``mid``, agent 3's ``w[1]`` (the
        saturated and unicycle kernels of :mod:`triflex_core.studies.limits` use them
        on other points than the state).
        """
        z, h, w, mid, tmp = self.z, self.h, self.w, self.mid, self.tmp
        np.subtract(st[0:4], st[2:6], out=z.reshape(4, -1))   # z1 = p1 - p2, z2 = p2 - p3
        np.einsum('kxn,kxn->kn', z, z, out=self.norm)          # |z_k|^2
        np.sqrt(self.norm, out=self.norm)
        np.maximum(self.norm, self.TINY, out=self.norm)
        np.divide(self.dt, self.norm, out=self.inv)
        np.multiply(z, self.inv[:, None, :], out=h)             # dt zh_k
        np.subtract(self.norm, self.off_ends, out=self.f)      # |z_k| + bias - d_k
        np.multiply(h, self.f[:, None, :], out=w)
        if self.off_mid is not None:
            np.subtract(self.norm, self.off_mid, out=self.f2)
            np.multiply(h, self.f2[:, None, :], out=self.w2)
        # agent 2: zh1 e1 - zh2 e2 + extra
        np.subtract(self.w2[0], self.w2[1], out=mid)
        if self.law == 'biased':
            for k in (0, 1):
                if self.mu[k]:
                    np.multiply(h[k], self.mu[k], out=tmp)
                    np.add(mid, tmp, out=mid)
        elif self.law == 'triangle' and any(self.cw):
            a, b = self.cw
            # x: a (h1x - h2x) - b (h1y + h2y);  y: b (h1x + h2x) + a (h1y - h2y)
            np.subtract(h[0], h[1], out=tmp)
            np.multiply(tmp, a, out=tmp)
            np.add(mid, tmp, out=mid)
            np.add(h[0], h[1], out=tmp)
            np.multiply(tmp, b, out=tmp)
            np.subtract(mid[0], tmp[1], out=mid[0])
            np.add(mid[1], tmp[0], out=mid[1])
