"""The paper's stability analysis as code, and studies beyond it (pure NumPy).

For Garcia de Marina, Sun, Cao, Anderson (IFAC 2017), equation names being
the paper's labels:

* equilibria: ``U_d`` and ``U_u`` of the biased law with ``mu1 = -mu2 = c``
  (Proposition on equilibria and Proposition 1) and ``U`` of the triangle law
  (Theorem 1);
* the Jacobian of the augmented error system ``(e1, e2, e3)`` at ``U_d``
  (eq. Je, characteristic polynomial eq. Pl) and at ``U`` (eq. Je2 with the
  coefficients of eqs. a1-a3), and the same Jacobian computed numerically
  from the position dynamics through the error coordinates;
* the numerical linearisation of the position dynamics (6 x 6), whose three
  zero eigenvalues are the rigid motions and whose other three are the
  shape's rates;
* a stability map over (c, theta), a basin-of-attraction study with the
  vectorised batch integrator, and the drift of a biased flexible formation.

Its command line is ``scripts/analysis.sh`` (``tools/analysis_cli.py``, outside the package).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence

import numpy as np

from triflex_core.control import FormationGains, formation_velocity, rotation
from triflex_core.metrics import batch_metrics, third_side, wrap_deg
from triflex_core.reference import integrate_batch

__all__ = [
    'AnalysisError', 'a_collinear', 'jacobian_Ud', 'charpoly_Ud', 'triangle_coefficients',
    'jacobian_triangle', 'error_dynamics', 'numerical_error_jacobian', 'position_jacobian',
    'shape_eigenvalues', 'Equilibrium', 'equilibria', 'delay_margin_steps', 'slowest_rate',
    'stability_map', 'random_initial_positions', 'basin_study', 'bias_drift_times',
    'paper_settings', 'extra_settings', 'basin_studies',
]


class AnalysisError(ValueError):
    """Arguments outside the domain of an analysis."""


def _check_lengths(d1, d2):
    if not (d1 > 0 and d2 > 0 and math.isfinite(d1) and math.isfinite(d2)):
        raise AnalysisError(f'd1 and d2 must be finite and > 0 m, got {d1!r}, {d2!r}')


def a_collinear(d1: float, d2: float) -> float:
    """Return ``a = (d1 + d2) / (d1 d2)`` of eq. Je, 1/m."""
    _check_lengths(d1, d2)
    return (d1 + d2) / (d1 * d2)


def jacobian_Ud(d1: float, d2: float, c: float) -> np.ndarray:
    """Return eq. Je, the Jacobian of the augmented error system (eq. eaug) at U_d, 1/s.

    U_d is ``e = 0`` with ``d3 = d1 + d2``; the law has ``mu1 = -mu2 = c``.
    """
    ca = c * a_collinear(d1, d2)
    return np.array([[-2.0 - ca, 1.0 - ca, ca],
                     [1.0 - ca, -2.0 - ca, ca],
                     [-1.0, -1.0, 0.0]])


def charpoly_Ud(d1: float, d2: float, c: float) -> np.ndarray:
    """Coefficients of eq. Pl, ``(l + 1)(l + 3)(l + 2ca)``, highest first."""
    return np.poly([-1.0, -3.0, -2.0 * c * a_collinear(d1, d2)])


def triangle_coefficients(d1: float, d2: float, theta: float, alpha: Optional[float] = None):
    """Return ``(a1, a2, a3)`` of eqs. a1, a2, a3a, 1/m.

    For angle theta (rad) and the constant angle alpha (default ``theta / 2``,
    as in eq. 3flexW2).

    ``sin(theta - alpha) / sin(theta)`` is evaluated as ``1 / (2 cos(theta/2))``
    when ``alpha = theta / 2``, which removes the removable singularity at
    ``theta = 0``.
    """
    _check_lengths(d1, d2)
    if not -math.pi < theta < math.pi:
        raise AnalysisError(f'theta must be in (-pi, pi) rad, got {theta!r}')
    if alpha is None:
        k = 1.0 / (2.0 * math.cos(theta / 2.0))
    else:
        if math.sin(theta) == 0.0:
            raise AnalysisError('theta = 0 needs alpha = theta / 2 (default)')
        k = math.sin(theta - alpha) / math.sin(theta)
    d3 = third_side(d1, d2, math.degrees(theta))
    cos = math.cos(theta)
    return (-k * (d1 + d2 * cos) / (d1 * d2), -k * (d2 + d1 * cos) / (d1 * d2), k * d3 / (d1 * d2))


def jacobian_triangle(d1: float, d2: float, c: float, theta: float) -> np.ndarray:
    """Return eq. Je2, the Jacobian of the triangle law's augmented error system, 1/s.

    The error system is eq. edynmW with gain c (eq. 3flexW3), taken at ``e = 0``.
    """
    a1, a2, a3 = triangle_coefficients(d1, d2, theta)
    d3 = third_side(d1, d2, math.degrees(theta))
    cos = math.cos(theta)
    return np.array([[-2.0 + c * a1, cos + c * a2, c * a3],
                     [cos + c * a1, -2.0 + c * a2, c * a3],
                     [-(d1 + d2 * cos) / d3, -(d2 + d1 * cos) / d3, 0.0]])


def _positions_from_errors(e, d1, d2, d3, sign):
    """Return positions with |z1| = d1 + e1, |z2| = d2 + e2, |z3| = d3 + e3.

    The angle from z1 to z2 has the given sign (law of cosines, eq. zz).
    """
    l1, l2, l3 = d1 + e[0], d2 + e[1], d3 + e[2]
    cos = (l3 * l3 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    if not -1.0 <= cos <= 1.0:
        raise AnalysisError('no triangle with these errors')
    g = sign * math.acos(cos)
    z1 = np.array([l1, 0.0])
    z2 = l2 * np.array([math.cos(g), math.sin(g)])
    return np.stack([z1, np.zeros(2), -z2])


def error_dynamics(e, gains: FormationGains, d3: float, sign: float = 1.0) -> np.ndarray:
    """Return ``(e1', e2', e3')`` of the augmented system at errors e, 1/s times m.

    Computed from the position dynamics: ``e_k' = zh_k . z_k'``.
    """
    p = _positions_from_errors(e, gains.d1, gains.d2, d3, sign)
    u = formation_velocity(p, gains)
    z = (p[0] - p[1], p[1] - p[2], p[2] - p[0])
    zd = (u[0] - u[1], u[1] - u[2], u[2] - u[0])
    return np.array([zz @ dd / np.linalg.norm(zz) for zz, dd in zip(z, zd)])


def numerical_error_jacobian(gains: FormationGains, h: float = 1e-6) -> np.ndarray:
    """Return the Jacobian of :func:`error_dynamics` at ``e = 0``, by central differences.

    At the triangle law's target (``d3`` from theta), with a step h (m).
    """
    d3 = third_side(gains.d1, gains.d2, math.degrees(gains.theta))
    sign = 1.0 if gains.theta >= 0 else -1.0
    jac = np.zeros((3, 3))
    for k in range(3):
        step = np.zeros(3)
        step[k] = h
        jac[:, k] = (error_dynamics(step, gains, d3, sign)
                     - error_dynamics(-step, gains, d3, sign)) / (2 * h)
    return jac


def position_jacobian(positions, gains: FormationGains, h: float = 1e-6,
                      range_bias=None) -> np.ndarray:
    """Return the numerical linearisation of ``p' = u(p)``, 1/s.

    6 x 6, order x1 y1 x2 y2 x3 y3, by central differences of step h (m).
    """
    p = np.asarray(positions, dtype=float).reshape(6)
    jac = np.zeros((6, 6))
    for k in range(6):
        step = np.zeros(6)
        step[k] = h
        fp = formation_velocity((p + step).reshape(3, 2), gains, range_bias).reshape(6)
        fm = formation_velocity((p - step).reshape(3, 2), gains, range_bias).reshape(6)
        jac[:, k] = (fp - fm) / (2 * h)
    return jac


def shape_eigenvalues(jac6: np.ndarray) -> np.ndarray:
    """Return the shape eigenvalues of a 6 x 6 position Jacobian, sorted by real part.

    These are the three eigenvalues that are not the rigid motions' (the three
    closest to zero are dropped).
    """
    ev = np.linalg.eigvals(jac6)
    keep = np.argsort(np.abs(ev))[3:]
    return np.sort_complex(ev[keep])


@dataclass
class Equilibrium:
    """An equilibrium of one of the laws.

    Attributes
    ----------
    name : str
        ``U_d``, ``U_u`` or ``U``.
    gains : FormationGains
        The law it belongs to.
    positions : ndarray, shape (3, 2)
        A representative (p2 at the origin, z1 along x), m.
    velocity : ndarray, shape (3, 2)
        The agents' velocities there, m/s (equal for a travelling one).
    note : str
        What the paper says of it.
    """

    name: str
    gains: FormationGains
    positions: np.ndarray
    velocity: np.ndarray
    note: str


def equilibria(d1: float, d2: float, c: float, theta: float) -> List[Equilibrium]:
    """Return U_d and U_u of the biased law and U of the triangle law.

    The biased law has ``mu1 = -mu2 = c``; the triangle law has gain |c| and
    angle theta (rad).
    """
    _check_lengths(d1, d2)
    out = []
    if c != 0.0:
        biased = FormationGains(d1=d1, d2=d2, law='biased', mu1=c, mu2=-c)
        p = np.array([[d1, 0.0], [0.0, 0.0], [-d2, 0.0]])
        out.append(Equilibrium('U_d', biased, p, formation_velocity(p, biased),
                               'collinear, agent 2 between, e = 0, stationary; stable for c > 0 '
                               '(Proposition 1)'))
        e = -2.0 * c / 3.0
        if d1 + e > 0 and d2 + e > 0:
            p = np.array([[d1 + e, 0.0], [0.0, 0.0], [d2 + e, 0.0]])
            out.append(Equilibrium('U_u', biased, p, formation_velocity(p, biased),
                                   f'collinear, agents 1 and 3 on one side, '
                                   f'e1 = e2 = -2c/3 = {e:g} m, '
                                   f'travelling at 2|c|/3 = {2 * abs(c) / 3:g} m/s; '
                                   'stable for c < 0'))
    tri = FormationGains(d1=d1, d2=d2, law='triangle', c=abs(c) if c else 1.0, theta=theta)
    zh1 = np.array([1.0, 0.0])
    p = np.stack([d1 * zh1, np.zeros(2), -d2 * (rotation(theta) @ zh1)])
    out.append(Equilibrium('U', tri, p, formation_velocity(p, tri),
                           f'triangle, angle {math.degrees(theta):g} deg from z1 to z2, e = 0, '
                           'stationary; locally exponentially stable for small c > 0 (Theorem 1)'))
    return out


def delay_margin_steps(eigenvalues, dt: float, max_steps: int = 100000) -> int:
    """Return the largest measurement delay d (steps) keeping the linearised Euler loop stable.

    The loop is ``x_{k+1} = x_k + dt J x_{k-d}``.

    Each eigenvalue l of J gives the characteristic equation
    ``z^(d+1) - z^d - dt l = 0``; the loop is stable while all its roots lie
    inside the unit circle.  Zero eigenvalues (rigid motions) are ignored.
    For a real l < 0 the continuous-time limit is ``d dt < pi / (2 |l|)``.
    """
    lams = [complex(ev) for ev in np.atleast_1d(eigenvalues) if abs(ev) > 1e-9]
    if not lams:
        return max_steps

    def stable(d):
        for lam in lams:
            coef = np.zeros(d + 2, dtype=complex)
            coef[0], coef[1] = 1.0, -1.0
            coef[-1] -= dt * lam
            if np.max(np.abs(np.roots(coef))) >= 1.0:
                return False
        return True

    if not stable(0):
        return -1
    lo, hi = 0, 1
    while hi <= max_steps and stable(hi):
        lo, hi = hi, hi * 2
    if hi > max_steps:
        return max_steps
    while hi - lo > 1:               # stable(lo), not stable(hi)
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def slowest_rate(d1: float, d2: float, c: float, theta: float) -> float:
    """Return the slowest local convergence rate of the triangle law, 1/s.

    That is ``-max Re eig(J_e)`` of eq. Je2 (negative: unstable).
    """
    return float(-np.max(np.linalg.eigvals(jacobian_triangle(d1, d2, c, theta)).real))


def stability_map(d1: float, d2: float, cs: Sequence[float],
                  thetas_deg: Sequence[float]) -> np.ndarray:
    """:func:`slowest_rate` on a grid: shape (len(thetas), len(cs)), 1/s."""
    return np.array([[slowest_rate(d1, d2, c, math.radians(th)) for c in cs] for th in thetas_deg])


def random_initial_positions(n: int, box: float, seed: int) -> np.ndarray:
    """Draw n formations with each agent uniform in the square ``[-box, box]^2``, m."""
    return np.random.default_rng(seed).uniform(-box, box, (n, 3, 2))


def basin_study(gains: FormationGains, target, n: int = 1000, box: float = 50.0, seed: int = 0,
                dt: float = 0.01, t_end: float = 300.0, tol_m: float = 0.01,
                tol_deg: float = 0.1) -> Dict:
    """Fraction of random initial conditions that reach the target shape.

    Parameters
    ----------
    gains : FormationGains
        The law.
    target : tuple (e1, e2, angle_deg, speed)
        The desired end state (angle NaN: any).
    n, box, seed
        Initial conditions: :func:`random_initial_positions`.
    dt, t_end : float
        Euler step and horizon, s.
    tol_m, tol_deg : float
        Band of the target.

    Returns
    -------
    dict
        ``fraction`` reaching the target, ``end_states`` (label to count,
        for the others too), convergence time ``median`` and ``p95`` (s) of
        those reaching it, and the settings.
    """
    p0 = random_initial_positions(n, box, seed)
    steps = int(round(t_end / dt))
    res = integrate_batch(p0, gains, dt, steps, target=target[:3], tol_m=tol_m, tol_deg=tol_deg)
    ok = ~np.isnan(res.converge_time)
    labels = _end_state_labels(res, gains, target, ok, t_end)
    times = res.converge_time[ok]
    return {
        'law': gains.law, 'c': gains.c, 'mu1': gains.mu1, 'mu2': gains.mu2,
        'theta_deg': math.degrees(gains.theta), 'n': n, 'box_m': box, 'seed': seed, 'dt': dt,
        't_end': t_end, 'fraction': float(ok.mean()),
        'end_states': _label_counts(labels),
        'median_time': float(np.median(times)) if times.size else math.nan,
        'p95_time': float(np.percentile(times, 95)) if times.size else math.nan,
    }


def _end_state_labels(res, gains: FormationGains, target, ok, t_end: float) -> List[str]:
    """Name the end state of each formation of a batch run.

    ``ok`` marks those that reached the target band; the others are approaching the
    target, still changing shape, or settled elsewhere (collinear or triangle,
    travelling or stationary, with their errors and angle).
    """
    e1, e2, ang = batch_metrics(res.final, gains.d1, gains.d2)
    rel = np.linalg.norm(res.final_velocity - res.final_velocity.mean(axis=1, keepdims=True),
                         axis=(1, 2))
    speed = np.linalg.norm(res.final_velocity.mean(axis=1), axis=1)
    labels = []
    for i in range(len(ok)):
        a = float(wrap_deg(ang[i]))
        near = (abs(e1[i] - target[0]) < 0.1 and abs(e2[i] - target[1]) < 0.1
                and (math.isnan(target[2]) or abs(float(wrap_deg(a - target[2]))) < 5.0))
        if ok[i]:
            labels.append('target')
        elif near:
            labels.append(f'approaching the target, not yet in band at t = {t_end:g} s')
        elif rel[i] > 1e-3:
            labels.append(f'still changing shape at t = {t_end:g} s')
        else:
            kind = 'collinear' if min(abs(a), 180 - abs(a)) < 1.0 else 'triangle'
            moving = 'travelling' if speed[i] > 1e-3 else 'stationary'
            labels.append(f'{kind} {moving}: e1={e1[i]:+.2f} m e2={e2[i]:+.2f} m '
                          f'angle={round(a):+d} deg')
    return labels


def _label_counts(labels: Sequence[str]) -> Dict[str, int]:
    """Count each label; the most frequent first, ties in order of first appearance."""
    counts: Dict[str, int] = {}
    for lab in labels:
        counts[lab] = counts.get(lab, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: -kv[1]))


def bias_drift_times(biases: Sequence[float], initial_positions, d1: float = 30.0,
                     d2: float = 10.0, link: int = 1, dt: float = 0.05, t_max: float = 20000.0,
                     collinear_deg: float = 1.0):
    """Return how long a biased flexible formation takes to become collinear.

    The formation is a plain flexible one (eq. 3flex) with one biased range
    sensor (Section 3, first remark; eqs. ukib/ukjb).

    All biases are integrated together (one batch, the bias varying along
    the batch).

    Parameters
    ----------
    biases : sequence of float
        Bias of the chosen link's reading, m.
    initial_positions : array_like, shape (3, 2)
        Common start, m.
    link : int
        Which reading is biased, in the order of the simulator's
        ``range_bias`` (0: agent 1 of 2, 1: agent 2 of 1, 2: agent 2 of 3,
        3: agent 3 of 2).
    dt, t_max : float
        Step and horizon, s.
    collinear_deg : float
        Collinear when the inter-angle is within this of 0 or 180 deg.

    Returns
    -------
    times : ndarray
        Time to collinear for each bias, s (NaN if not by t_max).
    final_angle : ndarray
        Inter-angle at that time, deg.
    """
    g = FormationGains(d1=d1, d2=d2, law='flexible')
    mu = np.asarray(biases, dtype=float)
    bias = [np.zeros_like(mu) for _ in range(4)]
    bias[link] = mu
    p = np.repeat(np.asarray(initial_positions, float).reshape(1, 3, 2), mu.size, axis=0)
    times = np.full(mu.size, np.nan)
    angle = np.full(mu.size, np.nan)
    check = max(1, int(round(0.5 / dt)))
    for k in range(1, int(round(t_max / dt)) + 1):
        p += dt * formation_velocity(p, g, bias)
        if k % check == 0:
            _, _, ang = batch_metrics(p, d1, d2)
            col = (np.minimum(np.abs(ang), 180.0 - np.abs(ang)) < collinear_deg) & np.isnan(times)
            times[col] = k * dt
            angle[col] = ang[col]
            if not np.isnan(times).any():
                break
    return times, angle


def paper_settings(d1: float = 30.0, d2: float = 10.0):
    """Return the settings of Figs. 2-4 with their targets (e1, e2, angle_deg, speed)."""
    return [
        ('Fig. 2 (biased, mu1 = -mu2 = 1)',
         FormationGains(d1=d1, d2=d2, law='biased', mu1=1.0, mu2=-1.0),
         (0.0, 0.0, 0.0, 0.0)),
        ('Fig. 3 (biased, mu2 = -mu1 = 1)',
         FormationGains(d1=d1, d2=d2, law='biased', mu1=-1.0, mu2=1.0),
         (2.0 / 3.0, 2.0 / 3.0, 180.0, 2.0 / 3.0)),
        ('Fig. 4 (triangle, c = 1, 60 deg)', FormationGains(d1=d1, d2=d2, law='triangle', c=1.0,
                                                            theta=math.radians(60.0)),
         (0.0, 0.0, 60.0, 0.0)),
    ]


def extra_settings(d1: float = 30.0, d2: float = 10.0):
    """Return settings beyond the paper's figures.

    A wide angle at the default gain, and the same angle at ten times the gain.
    """
    return [
        ('triangle, c = 1, 160 deg',
         FormationGains(d1=d1, d2=d2, law='triangle', c=1.0, theta=math.radians(160.0)),
         (0.0, 0.0, 160.0, 0.0)),
        ('triangle, c = 10, 160 deg',
         FormationGains(d1=d1, d2=d2, law='triangle', c=10.0, theta=math.radians(160.0)),
         (0.0, 0.0, 160.0, 0.0)),
    ]


def basin_studies(d1, d2, n, box, seed, dt, t_end):
    """:func:`basin_study` for each of :func:`paper_settings` and :func:`extra_settings`."""
    out = []
    for name, g, target in paper_settings(d1, d2) + extra_settings(d1, d2):
        r = basin_study(g, target, n=n, box=box, seed=seed, dt=dt, t_end=t_end,
                        tol_deg=0.5 if name.startswith('Fig. 3') else 0.1)
        r['name'] = name
        out.append(r)
    return out
