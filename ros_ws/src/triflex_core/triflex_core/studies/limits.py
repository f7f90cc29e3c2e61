r"""Speed limits and unicycles in the batch studies (pure NumPy).

The paper (Garcia de Marina, Sun, Cao, Anderson, IFAC 2017) has points with
``p_i' = u_i`` (eq. pdyn1) and no speed limit.  This module runs many
formations at once with the robots of ``triflex_core.kinematics``:

* ``holonomic`` with ``max_speed``: each agent moves at ``sat(u_i)``, the law's
  velocity scaled down to ``max_speed`` when longer, its direction kept;
* ``unicycle`` with look-ahead ``l``: axle centre ``a_i``, heading ``psi_i``;
  the law (evaluated on the controlled points ``q_i = a_i + l h(psi_i)``,
  ``h(psi) = [cos psi, sin psi]``, or on the axle centres with
  ``sensing='axle'``) gives the point's velocity ``u_i``; the robot takes
  ``v = u . h``, ``omega = u . h_perp / l`` (the body frame's x and y over
  ``l``), scaled by ``s = min(1, vmax/|v|, wmax/|omega|)``, and moves by the
  simulator's explicit Euler step ``a += dt v h(psi)``, ``psi += dt omega``.

:class:`_LimitedKernel` is the batch twin of those scalar functions (the tests
hold them equal); :func:`integrate_limited` runs it with the band bookkeeping
of :func:`triflex_core.reference.integrate_batch`, retiring samples that have
held the band (so that slow settings cost only what their slow samples do).

The closed forms of the travelling mode under a speed limit (Fig. 3 of the
paper with ``max_speed`` below ``2|c|/3``, and the collinear travelling states
a limit makes stable for Fig. 4's law) are :func:`saturated_travelling_set`,
:func:`travelling_angle_rate` and :func:`stable_travelling_speed`;
``docs/limits.md`` derives them.

Units: m, s, rad (angles in the results in degrees where named ``_deg``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import numpy as np

from triflex_core.control import FormationGains
from triflex_core.metrics import batch_metrics, wrap_deg
from triflex_core.reference import EulerKernel, in_band

__all__ = [
    'LimitsError', 'Robot', 'LimitedResult', 'integrate_limited', 'trajectory',
    'travelling_gain', 'saturated_travelling_set', 'travelling_angle_rate',
    'stable_travelling_speed', 'random_headings',
    'limits_study', 'travelling_study', 'STUDY_SPEEDS', 'STUDY_LOOKAHEADS', 'STUDY_EXTRA',
    'TRAVELLING_SPEEDS',
]


class LimitsError(ValueError):
    """A robot setting outside its domain."""


@dataclass(frozen=True)
class Robot:
    """The robot every agent of a batch is.

    Parameters
    ----------
    model : str
        ``holonomic`` (a point) or ``unicycle``.
    lookahead : float
        ``l``, m, ``> 0`` for a unicycle (ignored for a point).
    max_speed : float
        m/s, ``>= 0``, 0 for none: on ``|u|`` (holonomic) or ``|v|`` (unicycle).
    max_turn_rate : float
        rad/s, ``>= 0``, 0 for none (unicycle only).
    sensing : str
        ``point`` (the law sees the controlled points, exact) or ``axle`` (it
        sees the axle centres); unicycle only.
    """

    model: str = 'holonomic'
    lookahead: float = 0.0
    max_speed: float = 0.0
    max_turn_rate: float = 0.0
    sensing: str = 'point'

    def __post_init__(self):
        if self.model not in ('holonomic', 'unicycle'):
            raise LimitsError(f'model must be holonomic or unicycle, got {self.model!r}')
        for name in ('lookahead', 'max_speed', 'max_turn_rate'):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0.0):
                raise LimitsError(f'{name} must be finite and >= 0, got {v!r}')
            object.__setattr__(self, name, v)
        if self.model == 'unicycle' and not self.lookahead > 0.0:
            raise LimitsError(f'a unicycle needs a look-ahead > 0 m, got {self.lookahead!r}')
        if self.model == 'holonomic' and self.max_turn_rate:
            raise LimitsError('max_turn_rate is for unicycles')
        if self.sensing not in ('point', 'axle'):
            raise LimitsError(f'sensing must be point or axle, got {self.sensing!r}')

    @property
    def unicycle(self) -> bool:
        """Whether the robot has a heading."""
        return self.model == 'unicycle'

    def label(self) -> str:
        """Describe the robot for tables, e.g. ``unicycle l = 0.2 m, no limit``."""
        lim = []
        if self.max_speed:
            lim.append(f'max_speed {self.max_speed:g} m/s')
        if self.max_turn_rate:
            lim.append(f'max_turn_rate {self.max_turn_rate:g} rad/s')
        head = (f'unicycle l = {self.lookahead:g} m' if self.unicycle else 'holonomic')
        if self.unicycle and self.sensing == 'axle':
            head += ', axle-centre sensing'
        return head + (', ' + ', '.join(lim) if lim else ', no limit')


#: ``max_speed`` of the Fig. 4 study, m/s (0: no limit).
STUDY_SPEEDS = (0.0, 1.0, 0.5, 0.2, 0.1)
#: Look-ahead distances of the unicycle study, m.
STUDY_LOOKAHEADS = (0.05, 0.2, 0.5)
#: Beyond the study's first settings: the smallest look-ahead with a turn-rate limit (without
#: one, the Euler step can turn the heading by half a turn per step: docs/limits.md).
STUDY_EXTRA = (Robot(model='unicycle', lookahead=0.05, max_turn_rate=20.0),)
#: ``max_speed`` of the Fig. 3 study, m/s (0: no limit).
TRAVELLING_SPEEDS = (0.0, 0.5, 0.3)


class _LimitedKernel(EulerKernel):
    """One Euler step of N formations of limited robots, in place.

    The state of the base kernel (``self.state``, rows x1 y1 x2 y2 x3 y3) is
    the controlled points; a unicycle batch also keeps its axle centres
    (``self.axle``, same layout) and headings (``self.psi``, (3, N)).  The
    law's displacements ``dt u_i`` come from
    :meth:`~triflex_core.reference.EulerKernel.law_steps`, then are limited:

    * holonomic: ``d_i *= min(1, dt vmax / |d_i|)``;
    * unicycle: ``dt v = d . h``, ``dt omega = d . h_perp / l``, both times
      ``s = min(1, dt vmax / |dt v|, dt wmax / |dt omega|)``; then
      ``a += dt v h``, ``psi += dt omega`` and ``q = a + l h``.

    Norms are clamped at 1e-300 (a zero command stays zero).
    """

    def __init__(self, points0: np.ndarray, gains: FormationGains, dt: float, robot: Robot,
                 headings: Optional[np.ndarray] = None):
        super().__init__(points0, gains, dt)
        n = points0.shape[0]
        self.robot = robot
        self.d = np.empty((6, n))          # dt u_i, rows x1 y1 x2 y2 x3 y3
        self.a = np.empty((3, n))
        self.b = np.empty((3, n))
        self.s = np.empty((3, n))
        self.vdt = robot.max_speed * self.dt
        self.wdt = robot.max_turn_rate * self.dt
        if robot.unicycle:
            if headings is None:
                raise LimitsError('a unicycle batch needs initial headings (N, 3), rad')
            psi = np.asarray(headings, dtype=float)
            if psi.shape != (n, 3):
                raise LimitsError(f'headings must have shape ({n}, 3), got {psi.shape}')
            self.psi = np.ascontiguousarray(psi.T)             # (3, N)
            self.cos = np.cos(self.psi)
            self.sin = np.sin(self.psi)
            self.axle = self.state.copy()
            self.axle[0::2] -= robot.lookahead * self.cos
            self.axle[1::2] -= robot.lookahead * self.sin

    def headings(self) -> np.ndarray:
        """Headings, (N, 3), rad (unwrapped)."""
        return self.psi.T.copy()

    def axles(self) -> np.ndarray:
        """Axle centres, (N, 3, 2), m."""
        return self.axle.T.reshape(-1, 3, 2).copy()

    def _displacements(self, pts) -> None:
        self.law_steps(pts)
        d = self.d
        np.negative(self.w[0], out=d[0:2])
        np.copyto(d[2:4], self.mid)
        np.copyto(d[4:6], self.w[1])

    def step(self) -> None:
        if not self.robot.unicycle:
            if not self.vdt:
                super().step()
                return
            self._saturated_displacements()
            np.add(self.state, self.d, out=self.state)
            return
        self._unicycle_step()

    def _saturated_displacements(self) -> None:
        d, nrm, s = self.d, self.a, self.s
        self._displacements(self.state)
        if not self.vdt:
            return
        np.hypot(d[0::2], d[1::2], out=nrm)
        np.maximum(nrm, self.TINY, out=nrm)
        np.divide(self.vdt, nrm, out=s)
        np.minimum(s, 1.0, out=s)
        np.multiply(d[0::2], s, out=d[0::2])
        np.multiply(d[1::2], s, out=d[1::2])

    def _unicycle_step(self) -> None:
        r = self.robot
        d, v, w, s, cos, sin = self.d, self.a, self.b, self.s, self.cos, self.sin
        self._displacements(self.axle if r.sensing == 'axle' else self.state)
        dx, dy = d[0::2], d[1::2]
        # dt v = d . h, dt omega = d . h_perp / l (the body frame's x, and y over l)
        np.multiply(dx, cos, out=v)
        np.multiply(dy, sin, out=s)
        np.add(v, s, out=v)
        np.multiply(dy, cos, out=w)
        np.multiply(dx, sin, out=s)
        np.subtract(w, s, out=w)
        np.divide(w, r.lookahead, out=w)
        if self.vdt or self.wdt:
            scale = np.ones_like(v)
            for lim, x in ((self.vdt, v), (self.wdt, w)):
                if lim:
                    np.abs(x, out=s)
                    np.maximum(s, self.TINY, out=s)
                    np.divide(lim, s, out=s)
                    np.minimum(scale, s, out=scale)
            np.multiply(v, scale, out=v)
            np.multiply(w, scale, out=w)
        np.multiply(v, cos, out=s)
        np.add(self.axle[0::2], s, out=self.axle[0::2])
        np.multiply(v, sin, out=s)
        np.add(self.axle[1::2], s, out=self.axle[1::2])
        np.add(self.psi, w, out=self.psi)
        np.cos(self.psi, out=cos)
        np.sin(self.psi, out=sin)
        np.multiply(cos, r.lookahead, out=s)
        np.add(self.axle[0::2], s, out=self.state[0::2])
        np.multiply(sin, r.lookahead, out=s)
        np.add(self.axle[1::2], s, out=self.state[1::2])

    def velocities(self) -> np.ndarray:
        """Return the limited velocities ``sat(u_i)`` of points now, (N, 3, 2), m/s."""
        if self.robot.unicycle:
            raise LimitsError('velocities() is for holonomic batches')
        self._saturated_displacements()
        return (self.d / self.dt).T.reshape(-1, 3, 2)


@dataclass
class LimitedResult:
    """What :func:`integrate_limited` keeps.

    Attributes
    ----------
    final : ndarray, shape (N, 3, 2)
        Controlled points at the end (or when retired), m.
    final_velocity : ndarray, shape (N, 3, 2)
        Holonomic: the limited velocities at the end, m/s; unicycle: NaN.
    headings : ndarray, shape (N, 3) or None
        Unicycle headings at the end, rad.
    converge_time : ndarray, shape (N,)
        Start of the stretch in band that held ``hold`` s or lasted to the
        end, s; NaN if none did.
    t_end : float
        Horizon, s.
    steps_run : int
        Formation-steps actually integrated (retired samples stop).
    """

    final: np.ndarray
    final_velocity: np.ndarray
    headings: Optional[np.ndarray]
    converge_time: np.ndarray
    t_end: float
    steps_run: int


def integrate_limited(points0, gains: FormationGains, dt: float, steps: int, robot: Robot,
                      headings=None, target=None, tol_m: float = 0.01, tol_deg: float = 0.1,
                      check_every: int = 10, hold: Optional[float] = None) -> LimitedResult:
    """Advance N formations of limited robots together, with the simulator's Euler step.

    Parameters
    ----------
    points0 : array_like, shape (N, 3, 2)
        Controlled points at t = 0, m (for a point, its position).
    gains : FormationGains
        The law (every sample the same).
    dt : float
        Step, s.
    steps : int
        Number of steps (the horizon is ``steps dt``).
    robot : Robot
        Kinematics and limits.
    headings : array_like, shape (N, 3), optional
        Initial headings, rad; required for unicycles.
    target : tuple (e1, e2, angle_deg), optional
        End state of the band, the angle NaN for any; without it nothing is
        tracked and nothing retired.
    tol_m, tol_deg : float
        The band, m and deg (the monitor's: 1 cm, 0.1 deg).
    check_every : int
        Steps between checks of the band.
    hold : float, optional
        A sample that has stayed in band this long, s, is retired: it has
        reached the target at the start of that stretch and is not advanced
        any more.  None: never retired (the reference integrator's rule,
        in band from then to the end).

    Returns
    -------
    LimitedResult
    """
    p0 = np.array(points0, dtype=float)
    if p0.ndim != 3 or p0.shape[1:] != (3, 2):
        raise LimitsError(f'points0 must have shape (N, 3, 2), got {p0.shape}')
    psi0 = None if headings is None else np.array(headings, dtype=float)
    if robot.unicycle and psi0 is None:
        raise LimitsError('a unicycle batch needs initial headings (N, 3), rad')
    batch = _LimitedBatch(p0, psi0, gains, dt, robot, target, tol_m, tol_deg, hold)
    work = _advance(batch, steps, check_every)
    return batch.result(steps, work)


def _advance(batch: _LimitedBatch, steps: int, check_every: int) -> int:
    """Step the live samples of ``batch`` up to ``steps`` times, checking the band.

    Returns the formation-steps integrated.  The loop keeps the kernel and the live
    indices in locals, refreshed only after a check (the only place they change).
    """
    tracking = batch.target is not None
    if tracking:
        batch.check(0)
    kernel, alive = batch.kernel, batch.alive
    work = 0
    for k in range(1, steps + 1):
        if alive.size == 0:
            break
        kernel.step()
        work += alive.size
        if tracking and (k % check_every == 0 or k == steps):
            batch.check(k)
            kernel, alive = batch.kernel, batch.alive
    return work


class _LimitedBatch:
    """The samples of :func:`integrate_limited`: the live ones' kernel and the retired's ends.

    ``alive`` are the indices (into the N samples) the kernel still advances; ``final``
    and ``psi_final`` hold each sample's end (points and unicycle headings), ``since``
    the start of its current stretch in band (s, NaN out of band) and ``done`` whether
    it was retired.
    """

    def __init__(self, p0: np.ndarray, psi0: Optional[np.ndarray], gains: FormationGains,
                 dt: float, robot: Robot, target, tol_m: float, tol_deg: float,
                 hold: Optional[float]):
        n = p0.shape[0]
        self.gains, self.dt, self.robot = gains, dt, robot
        self.target, self.tol_m, self.tol_deg = target, tol_m, tol_deg
        self.final = p0.copy()
        self.psi_final = psi0.copy() if robot.unicycle else None
        self.since = np.full(n, np.nan)
        self.done = np.zeros(n, bool)
        self.alive = np.arange(n)
        self.kernel = _LimitedKernel(p0, gains, dt, robot, psi0 if robot.unicycle else None)
        self.hold_steps = None if hold is None else int(math.ceil(hold / dt - 1e-9))

    def store(self, idx, sel=slice(None)) -> None:
        """Keep the kernel's samples ``sel`` as the ends of samples ``idx``."""
        self.final[idx] = self.kernel.positions()[sel]
        if self.robot.unicycle:
            self.psi_final[idx] = self.kernel.headings()[sel]

    def check(self, k: int) -> None:
        """Update the stretches in band at step ``k``; retire the samples that held it."""
        dt, alive = self.dt, self.alive
        ok = in_band(self.kernel.positions(), self.gains, self.target, self.tol_m,
                     self.tol_deg)
        s = self.since[alive]
        s[ok & np.isnan(s)] = k * dt
        s[~ok] = np.nan
        self.since[alive] = s
        if self.hold_steps is None:
            return
        held = ok & (k * dt - s >= self.hold_steps * dt - 1e-9)
        if held.any():
            self.retire(held)

    def retire(self, held: np.ndarray) -> None:
        """Store and stop the live samples ``held``; the others go on in a new kernel."""
        alive, robot = self.alive, self.robot
        self.store(alive[held], held)
        self.done[alive[held]] = True
        keep = ~held
        if keep.sum() == 0:
            self.alive = alive[keep]
            return
        pts = self.kernel.positions()[keep]
        psi = self.kernel.headings()[keep] if robot.unicycle else None
        if robot.unicycle:
            # restart from the axle centres exactly (q - l h would round differently)
            axle = self.kernel.axle[:, keep]
        self.kernel = _LimitedKernel(pts, self.gains, self.dt, robot, psi)
        if robot.unicycle:
            self.kernel.axle[...] = axle
        self.alive = alive[keep]

    def result(self, steps: int, work: int) -> LimitedResult:
        """Store the live samples and return the :class:`LimitedResult` of the batch."""
        if self.alive.size:
            self.store(self.alive)
        self.since[~self.done & np.isnan(self.since)] = np.nan
        vel = np.full_like(self.final, np.nan)
        if not self.robot.unicycle:
            vk = _LimitedKernel(self.final, self.gains, self.dt, self.robot)
            vel = vk.velocities()
        return LimitedResult(self.final, vel, self.psi_final, self.since, steps * self.dt, work)


def trajectory(points0, gains: FormationGains, dt: float, steps: int, robot: Robot,
               headings=None, record_every: int = 1) -> Tuple[np.ndarray, np.ndarray]:
    """Record the controlled points of N formations every ``record_every`` steps.

    Returns
    -------
    t : ndarray, shape (K,)
        Times, s.
    points : ndarray, shape (K, N, 3, 2)
        Controlled points, m.
    """
    p0 = np.array(points0, dtype=float)
    kernel = _LimitedKernel(p0, gains, dt, robot,
                            None if headings is None else np.asarray(headings, float))
    ts, out = [0.0], [kernel.positions()]
    for k in range(1, steps + 1):
        kernel.step()
        if k % record_every == 0:
            ts.append(k * dt)
            out.append(kernel.positions())
    return np.array(ts), np.stack(out)


def travelling_gain(gains: FormationGains) -> float:
    """Return ``k``, agent 2's gain on a collinear shape with agents 1 and 3 on one side.

    With ``zh1 = n`` and ``zh2 = -W(phi) n`` (the angle ``180 deg + phi``), agent 2's
    extra term is ``2 k cos((theta - phi)/2) W(phi/2) n``: for the biased law with
    ``mu1 = -mu2`` (eq. muc) ``k = mu1`` and ``theta = 0``; for the triangle law
    (eq. 3flexW3) ``k = c cos(theta/2)``; for the flexible law ``k = 0``.
    """
    if gains.law == 'biased':
        if gains.mu1 != -gains.mu2:
            raise LimitsError('the closed forms need mu1 = -mu2 (eq. muc)')
        return gains.mu1
    if gains.law == 'triangle':
        return gains.c * math.cos(gains.theta / 2.0)
    return 0.0


def saturated_travelling_set(k: float, max_speed: float) -> Dict:
    """Return the collinear travelling equilibria (angle 180 deg) under a speed limit.

    Collinear with agents 1 and 3 on one side of agent 2 (``zh1 = -zh2 = n``), the
    laws give ``u1 = -e1 n``, ``u3 = -e2 n`` and ``u2 = (e1 + e2 + 2k) n``
    (:func:`travelling_gain`; Fig. 3's law has ``k = mu1 = -1``, Fig. 4's
    ``k = cos(30 deg)``).  Without a limit they are equal only at
    ``e1 = e2 = -2k/3`` (``U_u``, speed ``2|k|/3``).  With ``max_speed``
    ``vmax < 2|k|/3`` a common velocity shorter than ``vmax`` is unsaturated and
    so impossible: all three move at exactly ``vmax``, their commands at least
    that long and the same way: ``-sign(k) e_k >= vmax`` and
    ``|e1 + e2| <= 2|k| - vmax``.  That is a triangle of ``(e1, e2)``, not
    empty exactly when ``vmax <= 2|k|/3``; every point of it travels at ``vmax``
    with its shape frozen (the velocities are equal).

    Parameters
    ----------
    k : float
        m/s, non-zero.
    max_speed : float
        ``vmax``, m/s; 0 for no limit.

    Returns
    -------
    dict
        ``speed`` (m/s), ``saturated`` (bool), ``vertices`` (list of
        ``(e1, e2)``, m: the one point ``(-2k/3, -2k/3)`` when not saturated).
    """
    free = 2.0 * abs(k) / 3.0
    if k == 0.0:
        raise LimitsError('k = 0 has no travelling mode')
    if max_speed <= 0.0 or max_speed >= free:
        e = -2.0 * k / 3.0
        return {'speed': free, 'saturated': False, 'vertices': [(e, e)]}
    sg = 1.0 if k < 0 else -1.0            # e has the sign of -k
    lo, hi = max_speed, 2.0 * abs(k) - 2.0 * max_speed
    return {'speed': max_speed, 'saturated': True,
            'vertices': [(sg * lo, sg * lo), (sg * lo, sg * hi), (sg * hi, sg * lo)]}


def travelling_angle_rate(d1: float, d2: float, k: float, max_speed: float,
                          e1: float, e2: float) -> float:
    """Rate, 1/s, at which a collinear travelling shape returns to 180 deg (negative: leaves).

    At a travelling point ``(e1, e2)`` (the unsaturated ``U_u`` or a point of
    :func:`saturated_travelling_set`) agents 1 and 3 move along their links, so
    only agent 2's sideways velocity turns them: a small angle ``phi`` from
    180 deg obeys ``phi' = -lambda phi`` with

        lambda = -sigma2 ((e1 + k) / L2 + (e2 + k) / L1),
        sigma2 = min(1, vmax / |e1 + e2 + 2k|),   L_k = d_k + e_k

    (derivation in ``docs/limits.md``).  The errors change only at second order in
    ``phi``.  Unsaturated at ``U_u`` it is ``(k/3)(1/L1 + 1/L2)`` (stable for
    ``k < 0``, Proposition 2); saturated at ``e1 = e2`` it is ``3 vmax / (2|k|)``
    times that.  For ``k > 0`` (the triangle law) part of the saturated set is
    stable when ``vmax`` is small enough (:func:`stable_travelling_speed`).
    """
    sigma = 1.0
    a = abs(e1 + e2 + 2.0 * k)
    if max_speed > 0.0 and a > max_speed:
        sigma = max_speed / a
    return -sigma * ((e1 + k) / (d2 + e2) + (e2 + k) / (d1 + e1))


def stable_travelling_speed(d1: float, d2: float, k: float) -> float:
    """Return the largest ``max_speed`` at which a saturated travelling state is stable, m/s.

    For ``k > 0`` the most stable point of :func:`saturated_travelling_set` is its
    vertex ``(e1, e2) = (-(2k - 2 vmax), -vmax)``; :func:`travelling_angle_rate` is
    positive there exactly below the speed returned (bisection to 1e-9 m/s).  For
    ``k < 0`` the vertex ``(vmax, vmax)`` is stable at every ``vmax < 2|k|/3``
    (``e_k + k < 0`` there; the far vertices need not be): ``2|k|/3`` is returned.
    """
    if k < 0:
        return 2.0 * abs(k) / 3.0

    def rate(v):
        return travelling_angle_rate(d1, d2, k, v, -(2.0 * k - 2.0 * v), -v)

    lo, hi = 1e-12, 2.0 * k / 3.0
    if rate(lo) <= 0.0:
        return 0.0
    while hi - lo > 1e-9:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if rate(mid) > 0.0 else (lo, mid)
    return lo


def random_headings(n: int, seed: int) -> np.ndarray:
    """Draw the initial headings of n formations, (n, 3), uniform in [-pi, pi) rad."""
    return np.random.default_rng(seed).uniform(-math.pi, math.pi, (n, 3))


def _triangle_gains(d1, d2):
    return FormationGains(d1=d1, d2=d2, law='triangle', c=1.0, theta=math.radians(60.0))


def _fig3_gains(d1, d2):
    return FormationGains(d1=d1, d2=d2, law='biased', mu1=-1.0, mu2=1.0)


def limits_study(n: int = 1000, seed: int = 0, heading_seed: int = 1, box: float = 50.0,
                 dt: float = 0.01, t_end: float = 3000.0, hold: float = 10.0,
                 speeds=STUDY_SPEEDS, lookaheads=STUDY_LOOKAHEADS, extra=STUDY_EXTRA,
                 d1: float = 30.0, d2: float = 10.0) -> List[Dict]:
    """Fig. 4's law with speed limits and with unicycles, from the same random starts.

    The starts are :func:`triflex_core.studies.analysis.random_initial_positions` (each
    agent uniform in ``[-box, box]^2``, the same as the basin study), the controlled
    points of the unicycles included; headings :func:`random_headings`.  A start
    *reaches* the target when the controlled points are in the monitor's band
    (``|e1|, |e2| <= 1 cm``, angle within 0.1 deg of 60 deg) and stay there for
    ``hold`` s or to the horizon; its time is the start of that stretch.

    Returns
    -------
    list of dict
        Per setting: ``name``, ``robot`` (:class:`Robot`), ``fraction``,
        ``median_time``, ``p95_time``, ``max_time`` (s), ``times`` (ndarray),
        ``end_states`` (label to count), ``wall_steps`` (formation-steps run),
        and the settings.
    """
    from triflex_core.studies.analysis import random_initial_positions
    gains = _triangle_gains(d1, d2)
    p0 = random_initial_positions(n, box, seed)
    psi0 = random_headings(n, heading_seed)
    steps = int(round(t_end / dt))
    robots = ([Robot(max_speed=v) for v in speeds]
              + [Robot(model='unicycle', lookahead=lh) for lh in lookaheads] + list(extra))
    out = []
    for robot in robots:
        res = integrate_limited(p0, gains, dt, steps, robot,
                                headings=psi0 if robot.unicycle else None,
                                target=(0.0, 0.0, 60.0), hold=hold)
        ok = ~np.isnan(res.converge_time)
        times = res.converge_time[ok]
        out.append({
            'name': robot.label(), 'robot': robot, 'n': n, 'seed': seed,
            'heading_seed': heading_seed, 'box_m': box, 'dt': dt, 't_end': t_end,
            'hold_s': hold, 'fraction': float(ok.mean()), 'times': times,
            'median_time': float(np.median(times)) if times.size else math.nan,
            'p95_time': float(np.percentile(times, 95)) if times.size else math.nan,
            'max_time': float(times.max()) if times.size else math.nan,
            'end_states': _end_states(res, gains, ok, t_end, robot),
            'steps_run': res.steps_run,
        })
    return out


def _end_states(res: LimitedResult, gains, ok, t_end, robot: Robot) -> Dict[str, int]:
    e1, e2, ang = batch_metrics(res.final, gains.d1, gains.d2)
    counts: Dict[str, int] = {}
    for i in range(ok.size):
        if ok[i]:
            lab = 'target'
        else:
            a = float(wrap_deg(ang[i]))
            sp = np.linalg.norm(res.final_velocity[i], axis=-1)
            if (180.0 - abs(a) < 0.5 and robot.max_speed
                    and np.all(np.abs(sp - robot.max_speed) < 1e-6)):
                lab = (f'travelling collinear at max_speed (angle 180 deg, '
                       f'e2 = {e2[i]:+.1f} m)')
            elif abs(e1[i]) < 0.1 and abs(e2[i]) < 0.1 and abs(a - 60.0) < 5.0:
                lab = f'approaching, not yet in band at t = {t_end:g} s'
            else:
                lab = (f'elsewhere at t = {t_end:g} s: e1 {e1[i]:+.1f} m, '
                       f'e2 {e2[i]:+.1f} m')
        counts[lab] = counts.get(lab, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: -kv[1]))


def travelling_study(start, n: int = 1000, seed: int = 0, box: float = 50.0,
                     dt: float = 0.01, t_end: float = 1500.0, speeds=TRAVELLING_SPEEDS,
                     d1: float = 30.0, d2: float = 10.0, record_every: int = 100) -> List[Dict]:
    """Fig. 3's law (biased, ``mu2 = -mu1 = 1``) under speed limits.

    For each ``max_speed``: the run from ``start`` (the scenarios' start),
    recorded every ``record_every`` steps, and the end states of ``n`` random
    starts (the basin study's), each against :func:`saturated_travelling_set`.

    Returns
    -------
    list of dict
        Per speed: ``max_speed``, ``predicted`` (the set), ``t`` and ``points``
        (the run), ``final`` (e1, e2, angle_deg, speed of the run's end),
        ``angle_rate`` (fitted while the angle is 0.1 to 1e-6 deg from 180, 1/s) and
        ``predicted_rate`` (:func:`travelling_angle_rate` at the run's end
        errors), and
        over the random starts: ``fraction_travelling`` (collinear within
        0.5 deg, every agent at the predicted speed within 1e-3 m/s),
        ``fraction_in_set`` (their errors inside the predicted set, 1 mm
        margin), ``fraction_corner`` (within 1 mm of its first vertex, where agents
        1 and 3 are just at the limit), ``e_min``, ``e_max`` (m, over both links of
        those travelling).
    """
    from triflex_core.studies.analysis import random_initial_positions
    gains = _fig3_gains(d1, d2)
    c = travelling_gain(gains)
    steps = int(round(t_end / dt))
    p0 = random_initial_positions(n, box, seed) if n else None
    out = []
    for vmax in speeds:
        robot = Robot(max_speed=vmax)
        pred = saturated_travelling_set(c, vmax)
        row = {'max_speed': vmax, 'predicted': pred}
        row.update(_travelling_run(start, gains, c, dt, steps, robot, record_every))
        if n:
            row['n'] = n
            row.update(_travelling_starts(p0, gains, c, dt, steps, robot, pred))
        out.append(row)
    return out


def _travelling_run(start, gains: FormationGains, c: float, dt: float, steps: int,
                    robot: Robot, record_every: int) -> Dict:
    """Run Fig. 3's law from ``start``: the run's part of a :func:`travelling_study` row."""
    d1, d2, vmax = gains.d1, gains.d2, robot.max_speed
    t, pts = trajectory(np.asarray(start, float)[None], gains, dt, steps, robot,
                        record_every=record_every)
    pts = pts[:, 0]
    e1, e2, ang = batch_metrics(pts, d1, d2)
    vel = np.diff(pts, axis=0) / np.diff(t)[:, None, None]
    speed = np.linalg.norm(vel.mean(axis=1), axis=1)
    pr = travelling_angle_rate(d1, d2, c, vmax, e1[-1], e2[-1])
    return {'t': t, 'points': pts, 'e1': e1, 'e2': e2, 'angle_deg': ang, 'speed': speed,
            'final': (float(e1[-1]), float(e2[-1]), float(ang[-1]), float(speed[-1])),
            'angle_rate': _fitted_angle_rate(t, ang), 'predicted_rate': pr}


def _fitted_angle_rate(t: np.ndarray, ang: np.ndarray) -> float:
    """Fit the rate, 1/s, at which the angle ``ang`` (deg) approaches 180 deg (NaN: too few)."""
    dev = np.abs(180.0 - np.abs(wrap_deg(ang)))
    # the slow mode alone: from 0.1 deg down to 1e-6 deg (above rounding)
    good = (dev < 0.1) & (dev > 1e-6) & (t >= t[np.argmax(dev < 0.1)])
    return float(-np.polyfit(t[good], np.log(dev[good]), 1)[0]) if good.sum() > 2 else math.nan


def _travelling_starts(p0: np.ndarray, gains: FormationGains, c: float, dt: float, steps: int,
                       robot: Robot, pred: Dict) -> Dict:
    """End states of the random starts ``p0`` against the predicted set ``pred``."""
    res = integrate_limited(p0, gains, dt, steps, robot)
    f1, f2, fa = batch_metrics(res.final, gains.d1, gains.d2)
    sp = np.linalg.norm(res.final_velocity, axis=2)
    trav = ((np.abs(180.0 - np.abs(wrap_deg(fa))) < 0.5)
            & (np.abs(sp - pred['speed']) < 1e-3).all(axis=1))
    inside = trav & inside_saturated_set(pred, c, f1, f2)
    corner = (trav & (np.abs(f1 - pred['vertices'][0][0]) < 1e-3)
              & (np.abs(f2 - pred['vertices'][0][1]) < 1e-3))
    return {'fraction_travelling': float(trav.mean()),
            'fraction_in_set': float(inside.mean()),
            'e_min': float(min(f1[trav].min(), f2[trav].min())) if trav.any() else math.nan,
            'e_max': float(max(f1[trav].max(), f2[trav].max())) if trav.any() else math.nan,
            'fraction_corner': float(corner.mean()),
            'final_errors': np.stack([f1, f2], axis=1)[trav]}


def inside_saturated_set(pred, c, e1, e2, margin: float = 1e-3):
    """Tell, per sample, whether ``(e1, e2)`` (m) lies within ``margin`` of the predicted set."""
    if not pred['saturated']:
        e = pred['vertices'][0][0]
        return (np.abs(e1 - e) < margin) & (np.abs(e2 - e) < margin)
    a1, a2 = np.abs(e1), np.abs(e2)
    vmax = pred['speed']
    same = (np.sign(e1) == -math.copysign(1.0, c)) & (np.sign(e2) == -math.copysign(1.0, c))
    return (same & (a1 >= vmax - margin) & (a2 >= vmax - margin)
            & (a1 + a2 <= 2.0 * abs(c) - vmax + margin))
