"""Reproduce the paper's figures and the studies beyond it, in one command.

``scripts/reproduce.sh [--out docs]`` runs the scenarios of Figs. 2, 3 and 4
and the bias-drift scenario through ``scripts/run.sh`` (five processes over
DDS each), draws each run, compares every step of it with the centralised
reference model, computes the stability map, the basins of attraction and
the drift time scale, and writes ``<out>/reproduction.md`` with the figures
and numbers.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time

import numpy as np

from triflex_sim import analysis, scenario
from triflex_sim.plotting import load_run, plot_drift, plot_run, plot_stability_map
from triflex_sim.reference import simulate

FIGURES = (
    ('fig2_collinear', 'Fig. 2: biased law, mu1 = -mu2 = 1 (U_d)'),
    ('fig3_travelling', 'Fig. 3: biased law, mu2 = -mu1 = 1 (U_u)'),
    ('fig4_triangle', 'Fig. 4: triangle law, c = 1, theta = 60 deg'),
    ('bias_drift', 'Flexible law with a 0.3 m range bias on agent 2'),
)


def _root() -> str:
    return os.environ.get('TRIFLEX_ROOT') or os.path.abspath(
        os.path.join(os.path.dirname(__file__), '..', '..', '..', '..'))


def deviation_from_reference(csv_path: str, scenario_path: str) -> float:
    """Largest |distributed - reference| position difference over the run, m."""
    d = load_run(csv_path)
    sc = scenario.load(scenario_path)
    steps = d['t'].size - 1
    ref = simulate(sc.initial_positions, sc.gains, sc.dt, steps, range_bias=sc.range_bias)
    got = np.stack([np.stack([d[f'x{i}'], d[f'y{i}']], axis=1) for i in (1, 2, 3)], axis=1)
    return float(np.max(np.abs(got - ref)))


def run_scenario(name: str) -> dict:
    """One scenario through scripts/run.sh; its summary plus wall time."""
    run_dir = os.path.join(_root(), 'runs', 'reproduce', name)
    if os.path.isdir(run_dir):
        for f in os.listdir(run_dir):
            p = os.path.join(run_dir, f)
            if os.path.isfile(p):
                os.remove(p)
    t0 = time.monotonic()
    proc = subprocess.run([os.path.join(_root(), 'scripts', 'run.sh'), name, '--out', run_dir],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        raise RuntimeError(f'scripts/run.sh {name} failed:\n{proc.stdout[-3000:]}')
    with open(os.path.join(run_dir, 'summary.json'), encoding='utf-8') as fh:
        summary = json.load(fh)
    summary['wall_s'] = wall
    summary['run_dir'] = run_dir
    return summary


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='triflex-reproduce', description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', default=os.path.join(_root(), 'docs'), help='output folder (docs)')
    parser.add_argument('--basin-n', type=int, default=1000, help='initial conditions per law')
    args = parser.parse_args(argv)
    out = os.path.abspath(args.out)
    figs = os.path.join(out, 'figures')
    os.makedirs(figs, exist_ok=True)
    scen_dir = os.path.join(_root(), 'ros_ws', 'src', 'triflex_sim', 'scenarios')

    rows = []
    for name, caption in FIGURES:
        print(f'[reproduce] {name} ...', flush=True)
        s = run_scenario(name)
        yaml_path = os.path.join(scen_dir, f'{name}.yaml')
        png = plot_run(s['csv'], os.path.join(figs, f'{name}.png'), title=caption.split(':')[0])
        dev = deviation_from_reference(s['csv'], yaml_path)
        sc = scenario.load(yaml_path)
        rows.append((name, caption, s, dev, sc, png))
        f = s['final']
        print(f"  final e1 {f['e1']:+.6f} m, e2 {f['e2']:+.6f} m, angle {f['angle_deg']:+.4f} deg, "
              f"speed {f['speed']:.6f} m/s; max deviation from reference {dev:.3g} m; "
              f"{s['wall_s']:.1f} s wall", flush=True)

    print('[reproduce] stability map ...', flush=True)
    cs = np.geomspace(0.01, 100.0, 121)
    thetas = np.linspace(-175.0, 175.0, 141)
    rates = analysis.stability_map(30.0, 10.0, cs, thetas)
    plot_stability_map(cs, thetas, rates, 30.0, 10.0, os.path.join(figs, 'stability_map.png'))
    with open(os.path.join(out, 'stability_map.csv'), 'w', encoding='utf-8') as fh:
        fh.write('theta_deg,c,slowest_rate\n')
        for i, th in enumerate(thetas):
            for j, c in enumerate(cs):
                fh.write(f'{th:.6g},{c:.6g},{rates[i, j]:.6g}\n')
    at60 = {c: analysis.slowest_rate(30.0, 10.0, c, math.radians(60.0)) for c in (0.1, 1.0, 10.0, 100.0)}

    print('[reproduce] basins of attraction ...', flush=True)
    t0 = time.monotonic()
    basins = analysis.basin_studies(30.0, 10.0, args.basin_n, 50.0, 0, 0.01, 300.0)
    basin_wall = time.monotonic() - t0
    for r in basins:
        analysis.print_basin(r)

    print('[reproduce] bias drift ...', flush=True)
    biases = [0.01, 0.02, 0.05, 0.1, 0.2, 0.5]
    p0 = np.array([[-20.0, 10.0], [0.0, 0.0], [5.0, 12.0]])
    times, _ = analysis.bias_drift_times(biases, p0)
    slope = float(np.polyfit(np.log(biases), np.log(times), 1)[0])
    drift_csv = [r for r in rows if r[0] == 'bias_drift'][0][2]['csv']
    plot_drift(biases, times, os.path.join(figs, 'bias_drift_time.png'), csv_path=drift_csv)

    md = ['# Reproduction of Garcia de Marina, Sun, Cao, Anderson (IFAC 2017)', '',
          'Generated by `scripts/reproduce.sh` on '
          f'{time.strftime("%Y-%m-%d")}; every run is the real distributed system (five processes '
          'over DDS, lockstep, random non-identity local frames).  The paper gives no initial '
          'positions; all runs start from p1 = (-20, 10), p2 = (0, 0), p3 = (5, 12) m with '
          'd1 = 30 m, d2 = 10 m.', '',
          '| run | final e1 (m) | final e2 (m) | final inter-angle (deg) | final speed (m/s) | '
          'within tolerance from (s) | max deviation from reference (m) | wall (s) |',
          '|---|---|---|---|---|---|---|---|']
    for name, caption, s, dev, sc, png in rows:
        f = s['final']
        st = s['settling_time']
        md.append(f"| {caption} | {f['e1']:+.6f} | {f['e2']:+.6f} | {f['angle_deg']:+.4f} | "
                  f"{f['speed']:.6f} | {'%.2f' % st if st is not None else 'not converged'} | "
                  f"{dev:.2e} | {s['wall_s']:.1f} |")
    md.append('')
    for name, caption, s, dev, sc, png in rows:
        md += [f'## {caption}', '', f'![{name}](figures/{name}.png)', '']
    md += ['## Stability map of the triangle law', '',
           f'Slowest local convergence rate, -max Re eig of eq. Je2, for d1 = 30 m, d2 = 10 m over '
           f'c in [0.01, 100] m/s and theta in [-175, 175] deg: between {rates.min():.3g} and '
           f'{rates.max():.3g} 1/s, Hurwitz at every point '
           f'({"yes" if (rates > 0).all() else "no"}).  Theorem 1 asks for a "sufficiently small" '
           f'c; the Jacobian is Hurwitz for every gain tried, and the rate grows with c towards its '
           f'bound of 1 1/s.  At theta = 60 deg: '
           + ', '.join(f'c = {c:g}: {r:.3f} 1/s' for c, r in at60.items())
           + '.  Near theta = +-180 deg every gain is slow.  Data: `stability_map.csv`.', '', '![stability map](figures/stability_map.png)', '',
           f'## Basins of attraction ({args.basin_n} random starts per law, each agent uniform '
           f'in a 100 m square, seed 0, Euler step 0.01 s, 300 s; {basin_wall:.1f} s wall)', '',
           '| law | reach the target | median time (s) | 95th percentile (s) | other end states |',
           '|---|---|---|---|---|']
    for r in basins:
        others = '; '.join(f'{k}: {v}' for k, v in r['end_states'].items() if k != 'target') or 'none'
        md.append(f"| {r['name']} | {r['fraction'] * 100:.1f} % | {r['median_time']:.1f} | "
                  f"{r['p95_time']:.1f} | {others} |")
    md += ['', 'Targets: Fig. 2 e = 0, angle 0; Fig. 3 e = 2/3 m, angle 180 (band 0.5 deg); Fig. 4 '
           'e = 0, angle 60 deg; bands 1 cm and 0.1 deg unless stated.', '',
           '## Drift of a biased flexible formation (Section 3)', '',
           '| bias (m) | time to collinear within 1 deg (s) | time x bias (m s) |', '|---|---|---|']
    for b, t in zip(biases, times):
        md.append(f'| {b:g} | {t:.1f} | {t * b:.1f} |')
    md += ['', f'Log-log slope {slope:.3f}: the time scale is 1/bias.  End state (closed form, '
           'checked in tests/test_analysis.py): collinear with agent 2 between, e1 = -bias/3, '
           'e2 = +bias/3, travelling at bias/3.', '', '![bias drift](figures/bias_drift_time.png)', '']
    with open(os.path.join(out, 'reproduction.md'), 'w', encoding='utf-8') as fh:
        fh.write('\n'.join(md))
    print(f'[reproduce] wrote {os.path.join(out, "reproduction.md")} and {figs}/')
    return 0


if __name__ == '__main__':
    sys.exit(main())
