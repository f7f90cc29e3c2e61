"""The command line of the paper's stability analysis (``scripts/analysis.sh``).

``python -m tools.analysis_cli [report|map|basin|drift] [options]`` prints what the pure
functions of :mod:`triflex_core.studies.analysis` compute:

* ``report`` (the default): the equilibria ``U_d``, ``U_u`` and ``U`` with their Jacobians
  (eqs. Je, Pl, Je2, a1-a3) and eigenvalues;
* ``map``: the stability map of the triangle law over (c, theta), as CSV and PNG;
* ``basin``: basins of attraction of the paper's three laws and two more;
* ``drift``: drift of a biased flexible formation (Section 3).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys

import numpy as np

from triflex_core.studies import analysis as an

__all__ = ['report', 'print_basin', 'main']

#: The scenarios' start, m (p1, p2, p3).
START = np.array([[-20.0, 10.0], [0.0, 0.0], [5.0, 12.0]])


def _fmt(a) -> str:
    return np.array2string(np.asarray(a), precision=6, suppress_small=True, max_line_width=100)


def _equilibrium_lines(eq, d1: float, d2: float):
    g = eq.gains
    a = an.a_collinear(d1, d2)
    law = (f'biased law, mu1 = -mu2 = {g.mu1:g}' if g.law == 'biased'
           else f'triangle law, c = {g.c:g}, theta = {math.degrees(g.theta):g} deg')
    lines = [f'== {eq.name} ({law}): {eq.note}',
             f'positions (m), p2 at the origin:\n{_fmt(eq.positions)}',
             f'velocities there (m/s):\n{_fmt(eq.velocity)}']
    jac6 = an.position_jacobian(eq.positions, g)
    shape = an.shape_eigenvalues(jac6)
    if eq.name == 'U_d':
        je = an.jacobian_Ud(d1, d2, g.mu1)
        ca = g.mu1 * a
        lines += [f'J_e (eq. Je):\n{_fmt(je)}',
                  f'eigenvalues of J_e: {_fmt(np.sort(np.linalg.eigvals(je).real))}; '
                  f'eq. Pl roots -1, -3, -2ca = {-2 * ca:.6g}',
                  f'position linearisation, shape eigenvalues: {_fmt(shape.real)} '
                  f'(the angle decays at ca = {ca:.6g}, not 2ca: e3 - e1 - e2 is quadratic '
                  'in it)']
    elif eq.name == 'U_u':
        l1, l2 = d1 - 2 * g.mu1 / 3, d2 - 2 * g.mu1 / 3
        lines += [f'position linearisation, shape eigenvalues: {_fmt(shape.real)} '
                  f'(found numerically, no closed form in the paper: the slow one is '
                  f'(c/3)(1/|z1| + 1/|z2|) = {g.mu1 / 3 * (1 / l1 + 1 / l2):.6g}, '
                  f'{"stable" if g.mu1 < 0 else "unstable"} for c '
                  f'{"<" if g.mu1 < 0 else ">"} 0)']
    else:
        je2 = an.jacobian_triangle(d1, d2, g.c, g.theta)
        coefficients = an.triangle_coefficients(d1, d2, g.theta)
        lines += [f'a1, a2, a3 (eqs. a1-a3, alpha = theta/2): {_fmt(coefficients)}',
                  f'J_e (eq. Je2):\n{_fmt(je2)}',
                  f'eigenvalues of J_e: {_fmt(np.sort_complex(np.linalg.eigvals(je2)))}',
                  f'J_e computed numerically from the position dynamics:\n'
                  f'{_fmt(an.numerical_error_jacobian(g))}',
                  f'position linearisation, shape eigenvalues: {_fmt(shape)}',
                  f'slowest local rate: {an.slowest_rate(d1, d2, g.c, g.theta):.6g} 1/s',
                  f'largest measurement delay the loop tolerates at dt = 0.01 s: '
                  f'{an.delay_margin_steps(shape, 0.01)} steps']
    return lines + [f'position linearisation (6 x 6, 1/s):\n{_fmt(jac6)}', '']


def report(d1: float, d2: float, c: float, theta_deg: float) -> str:
    """The equilibria, Jacobians and eigenvalues for these settings, as text.

    Parameters
    ----------
    d1, d2 : float
        Desired |z1| and |z2|, m.
    c : float
        Gain of the biased and triangle laws, m/s.
    theta_deg : float
        Desired angle of the triangle law, deg.
    """
    a = an.a_collinear(d1, d2)
    lines = [f'triflex analysis: d1 = {d1:g} m, d2 = {d2:g} m, c = {c:g} m/s, '
             f'theta = {theta_deg:g} deg',
             f'a = (d1 + d2)/(d1 d2) = {a:.6g} 1/m, ca = {c * a:.6g} 1/s', '']
    for eq in an.equilibria(d1, d2, c, math.radians(theta_deg)):
        lines += _equilibrium_lines(eq, d1, d2)
    return '\n'.join(lines)


def _write_map(args) -> None:
    cs = np.geomspace(args.c_min, args.c_max, args.nc)
    thetas = np.linspace(-args.theta_max, args.theta_max, args.ntheta)
    rates = an.stability_map(args.d1, args.d2, cs, thetas)
    with open(args.csv, 'w', newline='', encoding='utf-8') as fh:
        w = csv.writer(fh)
        w.writerow(['theta_deg', 'c', 'slowest_rate'])
        for i, th in enumerate(thetas):
            for j, c in enumerate(cs):
                w.writerow([f'{th:.6g}', f'{c:.6g}', f'{rates[i, j]:.6g}'])
    print(f'stability map: {len(thetas)} x {len(cs)} points, slowest rate in '
          f'[{rates.min():.4g}, {rates.max():.4g}] 1/s; '
          f'Hurwitz everywhere: {bool((rates > 0).all())}')
    print(f'CSV: {args.csv}')
    if args.png:
        from triflex_sim.viz.plotting import plot_stability_map
        plot_stability_map(cs, thetas, rates, args.d1, args.d2, args.png)
        print(f'PNG: {args.png}')


def print_basin(r) -> None:
    """Print one result of :func:`triflex_core.studies.analysis.basin_studies`."""
    print(f"{r['name']}: {r['fraction'] * 100:.1f} % of {r['n']} starts (square of half-width "
          f"{r['box_m']:g} m, seed {r['seed']}) reach the target by t = {r['t_end']:g} s; "
          f"time to converge median {r['median_time']:.1f} s, "
          f"95th percentile {r['p95_time']:.1f} s")
    for label, count in r['end_states'].items():
        print(f'    {count:6d}  {label}')


def _print_drift(biases, d1: float, d2: float) -> None:
    times, angle = an.bias_drift_times(biases, START, d1, d2)
    print('bias of agent 2\'s range to agent 1 (m) | time to collinear within 1 deg (s) | '
          'time x |bias| (m s) | final angle (deg)')
    for b, t, a in zip(biases, times, angle):
        print(f'{b:+10.4f} | {t:10.1f} | {t * abs(b):8.2f} | {a:+8.2f}')
    ok = ~np.isnan(times)
    if ok.sum() >= 2:
        slope = np.polyfit(np.log(np.abs(np.asarray(biases)[ok])), np.log(times[ok]), 1)[0]
        print(f'log-log slope of time against |bias|: {slope:.3f} (time ~ 1/|bias|)')


def parser() -> argparse.ArgumentParser:
    """The subcommands and options of ``scripts/analysis.sh``."""
    p = argparse.ArgumentParser(prog='triflex-analysis', description=__doc__.split('\n\n')[0])
    sub = p.add_subparsers(dest='cmd')
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument('--d1', type=float, default=30.0, help='desired |z1|, m (30)')
    common.add_argument('--d2', type=float, default=10.0, help='desired |z2|, m (10)')
    rep = sub.add_parser('report', parents=[common],
                         help='equilibria, Jacobians, eigenvalues (default)')
    rep.add_argument('--c', type=float, default=1.0, help='gain c, m/s (1)')
    rep.add_argument('--theta', type=float, default=60.0, help='angle theta, deg (60)')
    mp = sub.add_parser('map', parents=[common], help='stability map over c and theta')
    mp.add_argument('--c-min', type=float, default=0.01)
    mp.add_argument('--c-max', type=float, default=100.0)
    mp.add_argument('--nc', type=int, default=121)
    mp.add_argument('--theta-max', type=float, default=175.0, help='deg')
    mp.add_argument('--ntheta', type=int, default=141)
    mp.add_argument('--csv', default='stability_map.csv')
    mp.add_argument('--png', default='stability_map.png')
    bs = sub.add_parser('basin', parents=[common], help='basin of attraction of the three laws')
    bs.add_argument('--n', type=int, default=1000, help='initial conditions per law (1000)')
    bs.add_argument('--box', type=float, default=50.0, help='half-width of the start square, m')
    bs.add_argument('--seed', type=int, default=0)
    bs.add_argument('--t-end', type=float, default=300.0, help='horizon, s')
    bs.add_argument('--dt', type=float, default=0.01, help='step, s')
    dr = sub.add_parser('drift', parents=[common], help='drift of a biased flexible formation')
    dr.add_argument('--biases', type=float, nargs='+',
                    default=[0.01, 0.02, 0.05, 0.1, 0.2, 0.5])
    return p


def main(argv=None) -> int:
    """Run one subcommand; exit status 0, or 2 for settings the analysis refuses."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in ('report', 'map', 'basin', 'drift', '-h', '--help'):
        argv = ['report'] + argv
    args = parser().parse_args(argv)
    try:
        if args.cmd == 'report':
            print(report(args.d1, args.d2, args.c, args.theta))
        elif args.cmd == 'map':
            _write_map(args)
        elif args.cmd == 'basin':
            for r in an.basin_studies(args.d1, args.d2, args.n, args.box, args.seed, args.dt,
                                      args.t_end):
                print_basin(r)
        elif args.cmd == 'drift':
            _print_drift(args.biases, args.d1, args.d2)
    except (an.AnalysisError, ValueError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
