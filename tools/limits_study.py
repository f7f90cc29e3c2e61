"""What speed limits and unicycles do to the paper's results (docs/limits.md).

``python -m tools.limits_study [--out docs] [--n 1000] [--travel-n 200]`` (also run by
``scripts/reproduce.sh``) measures, with the batch kernel of :mod:`triflex_core.studies.limits`:

* Fig. 4's triangle law from ``n`` random starts per setting (the basin study's starts):
  ``max_speed`` none, 1, 0.5, 0.2, 0.1 m/s, and unicycles with look-ahead 0.05, 0.2,
  0.5 m (random headings, controlled-point sensing), plus one with a turn-rate limit;
* Fig. 3's travelling mode with ``max_speed`` none, 0.5 and 0.3 m/s: the run from the
  scenarios' start and the end states of ``travel_n`` random starts, against the closed
  forms;

and writes ``<out>/limits.md`` (tables, derivations, sources) and
``<out>/figures/limits.png``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

from tools.analysis_cli import START
from tools.paths import ROOT
from triflex_core.studies import limits as lim
from triflex_core.metrics import wrap_deg

__all__ = ['compute', 'plot', 'markdown', 'main']

D1, D2 = 30.0, 10.0
#: Fig. 4's law: c = 1 m/s, theta = 60 deg; k = c cos(theta / 2) on the collinear shape.
K_FIG4 = math.cos(math.radians(30.0))


def compute(n: int = 1000, travel_n: int = 200, t_end: float = 3000.0,
            travel_t_end: float = 1500.0):
    """Run both studies; returns ``(rows, travel, walls)`` (walls in s)."""
    t0 = time.monotonic()
    rows = lim.limits_study(n=n, t_end=t_end)
    t1 = time.monotonic()
    travel = lim.travelling_study(START, n=travel_n, t_end=travel_t_end)
    t2 = time.monotonic()
    return rows, travel, {'fig4': t1 - t0, 'fig3': t2 - t1}


def plot(rows, travel, png_path: str) -> str:
    """The picture: times to the triangle, Fig. 3's speed, errors and angle under limits."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(12, 9), layout='constrained')
    _plot_times(axes[0, 0], rows)
    _plot_travelling_speed(axes[0, 1], travel)
    _plot_travelling_errors(axes[1, 0], travel)
    _plot_travelling_angle(axes[1, 1], travel)
    os.makedirs(os.path.dirname(os.path.abspath(png_path)), exist_ok=True)
    fig.savefig(png_path, dpi=100)
    plt.close(fig)
    return png_path


#: Colours of the Fig. 3 runs, one per ``max_speed``.
_TRAVEL_COLOURS = ('k', 'tab:orange', 'tab:purple')


def _speed_label(r) -> str:
    """Name a Fig. 3 run by its limit: ``no limit`` or ``max_speed 0.5 m/s``."""
    return 'no limit' if not r['max_speed'] else f"max_speed {r['max_speed']:g} m/s"


def _plot_times(ax, rows) -> None:
    """Fig. 4's law: the fraction of starts in the band against time, one line a setting."""
    for r in rows:
        t = np.sort(r['times'])
        frac = np.arange(1, t.size + 1) / r['n']
        ls = '--' if r['robot'].unicycle else '-'
        ax.step(t, frac, ls, where='post', label=f"{r['name']} ({r['fraction'] * 100:.1f} %)")
    ax.set_xscale('log')
    ax.set_xlabel('time to reach the triangle (band 1 cm, 0.1 deg) [s]')
    ax.set_ylabel('fraction of the random starts')
    ax.set_title(f"Fig. 4's law (eq. 3flexW3, c = 1 m/s, 60 deg), {rows[0]['n']} starts",
                 fontsize=10)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=7, loc='upper left')


def _plot_travelling_speed(ax, travel) -> None:
    """Fig. 3's law: the formation's speed against time, and the predicted speed."""
    for r, col in zip(travel, _TRAVEL_COLOURS):
        ax.plot(r['t'][1:], r['speed'], color=col, label=_speed_label(r))
        ax.axhline(r['predicted']['speed'], color=col, ls=':', lw=1)
    ax.set_xlabel('t [s]')
    ax.set_ylabel('formation speed [m/s]')
    ax.set_ylim(0, 1.0)
    ax.set_title("Fig. 3's law (eq. 3flexmu, mu2 = -mu1 = 1 m/s) from the scenarios' start;\n"
                 'dotted: predicted travelling speed min(2|c|/3, max_speed)', fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)


def _plot_travelling_errors(ax, travel) -> None:
    """Fig. 3's law in the (e1, e2) plane: predicted sets, random starts' ends, the run."""
    for r, col in zip(travel, _TRAVEL_COLOURS):
        v = np.array(r['predicted']['vertices'] + r['predicted']['vertices'][:1])
        lab = _speed_label(r)
        if r['predicted']['saturated']:
            ax.fill(v[:, 0], v[:, 1], color=col, alpha=0.12)
            ax.plot(v[:, 0], v[:, 1], color=col, lw=1)
        fe = r.get('final_errors')
        if fe is not None and fe.size:
            ax.plot(fe[:, 0], fe[:, 1], '.', color=col, ms=4,
                    label=f'{lab}: end states of {r["n"]} random starts')
        ax.plot(r['e1'], r['e2'], '-', color=col, lw=0.8, alpha=0.7)
        ax.plot([r['final'][0]], [r['final'][1]], 'o', color=col, mfc='none', ms=9)
    ax.set_xlim(0.0, 1.6)
    ax.set_ylim(0.0, 1.6)
    ax.set_xlabel('e1 [m]')
    ax.set_ylabel('e2 [m]')
    ax.set_title('travelling errors: predicted sets (shaded), ends of random starts (dots),\n'
                 "the run from the scenarios' start (line, circle at its end)", fontsize=10)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc='upper right')


def _plot_travelling_angle(ax, travel) -> None:
    """Fig. 3's law: how far the inter-angle is from 180 deg, with fitted and predicted rates."""
    for r, col in zip(travel, _TRAVEL_COLOURS):
        dev = np.abs(180.0 - np.abs(wrap_deg(r['angle_deg'])))
        ax.semilogy(r['t'], np.maximum(dev, 1e-12), color=col,
                    label=f"{_speed_label(r)}: fitted {r['angle_rate']:.4f} 1/s, "
                          f"predicted {r['predicted_rate']:.4f} 1/s")
    ax.set_ylim(1e-8, 200)
    ax.set_xlabel('t [s]')
    ax.set_ylabel('|180 deg - inter-angle| [deg]')
    ax.set_title('angle of the travelling formation: decay rate', fontsize=10)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=7)


def _fmt_t(x):
    return 'n/a' if not np.isfinite(x) else f'{x:.1f}'


def markdown(rows, travel, walls, robots_page: bool = True) -> str:
    """docs/limits.md; ``robots_page``: link the robots' page (robots.md beside it)."""
    v_star = lim.stable_travelling_speed(D1, D2, K_FIG4)
    md = _md_models(rows[0], robots_page)
    md += _md_fig4_limits(rows, walls, v_star)
    md += _md_fig3_derivation()
    md += _md_fig3_runs(travel, walls)
    md += _md_fig4_travelling(v_star)
    md += _md_reproducing(walls)
    return '\n'.join(md)


def _md_models(r0, robots_page: bool) -> list:
    """The title, where the page comes from, and the models, starts and target."""
    robots_link = ('  The robots, their parameters and how a unicycle runs the laws are in '
                   '[robots.md](robots.md).' if robots_page else '')
    return [
        '# What speed limits and unicycles do to the formation', '',
        f'Generated by `scripts/reproduce.sh` (`python -m tools.limits_study`) on '
        f'{time.strftime("%Y-%m-%d")}, with the batch kernel of '
        '`triflex_core/studies/limits.py` (pure NumPy; `tests/test_limits_batch.py` holds it '
        'equal '
        'to the scalar robot functions of `triflex_core/kinematics.py` and to '
        '`reference.simulate_robots`, which the distributed run follows).  Paper: '
        'Garcia de Marina, Sun, Cao, Anderson, IFAC 2017 ([paper.md](paper.md)); equation '
        'names are its labels.' + robots_link, '',
        '## The models', '',
        '* **Speed limit** (`max_speed`, m/s): a point moves at `sat(u_i)`, the law\'s '
        'velocity (eqs. 3flex, 3flexmu, 3flexW3) scaled down to `max_speed` when longer, '
        'its direction kept.',
        '* **Unicycle** with look-ahead `l` (m): axle centre `a_i`, heading `psi_i`; the '
        'law, evaluated on the controlled points `q_i = a_i + l [cos psi_i, sin psi_i]`, '
        'gives the point\'s velocity `u_i`; in the body frame the robot takes `v = u_x` '
        '(m/s) and `omega = u_y / l` (rad/s), both scaled by one factor '
        '`s = min(1, vmax/|v|, wmax/|omega|)` when limited, and moves by the simulator\'s '
        'Euler step `a += dt v [cos psi, sin psi]`, `psi += dt omega`.',
        f'* **Starts**: {r0["n"]} random formations, each agent uniform in a '
        f'{2 * r0["box_m"]:g} m square (seed {r0["seed"]}: the starts of the basin study in '
        '[reproduction.md](reproduction.md)), the same for every setting; unicycles start '
        f'with their controlled points there and headings uniform in [-180, 180) deg (seed '
        f'{r0["heading_seed"]}).  Euler step {r0["dt"]:g} s (the simulator\'s), horizon '
        f'{r0["t_end"]:g} s.',
        '* **Reaches the target**: the controlled points in the monitor\'s band, '
        '`|e1|, |e2| <= 1 cm` (eq. ek) and the inter-angle within 0.1 deg of 60 deg, '
        f'held for {r0["hold_s"]:g} s (or to the horizon); the time is the start of that '
        'stretch.  Without a limit this gives the basin study\'s figures.', '']


def _md_fig4_limits(rows, walls, v_star: float) -> list:
    """Fig. 4's law under each limit: the table of times and end states, and what it shows."""
    md = [
        '## Fig. 4 (triangle law, c = 1 m/s, theta = 60 deg) with limits', '',
        f'Wall time {walls["fig4"]:.0f} s on a shared 2-core machine (samples that held '
        'the band stop being integrated).', '',
        '| robots | reach the target | median time (s) | 95th percentile (s) | '
        'slowest (s) | the others at the horizon |',
        '|---|---|---|---|---|---|']
    for r in rows:
        others = '; '.join(f'{v}: {k}' for k, v in r['end_states'].items()
                           if k != 'target') or 'none'
        md.append(f"| {r['name']} | {r['fraction'] * 100:.1f} % | {_fmt_t(r['median_time'])} | "
                  f"{_fmt_t(r['p95_time'])} | {_fmt_t(r['max_time'])} | {others} |")
    md += [
        '', 'What the table shows:', '',
        '* **The equilibria are the same** (`u = 0` there, below any limit), and so is '
        'the last approach: near the triangle the commands are small, no limit is active, '
        'and the slow angle mode (0.075 1/s, eq. Je2) sets the end of every run.  A speed '
        'limit stretches the transient: the agents cross the square at `max_speed`.',
        f'* **A limit creates a new attractor.**  Below {v_star:.3f} m/s some starts end '
        'collinear, agents 1 and 3 on one side of agent 2, all three travelling at '
        '`max_speed` for ever (the rows at 0.2 and 0.1 m/s).  Fig. 4\'s law has the same '
        'collinear travelling state as Fig. 3\'s, unstable without a limit; a limit makes '
        'part of it stable (derivation below, checked in '
        '`tests/test_limits_batch.py::'
        'test_a_speed_limit_makes_a_collinear_travelling_state_of_fig4s_law_stable`).',
        '* **Unicycles with controlled-point sensing** follow the points: the law sees '
        'exact single integrators (the near-identity map), and only the Euler step '
        'differs (it moves the point by `dt R(psi) u` up to `dt^2 u_y^2 / (2 l)` per step).  '
        'That error grows as `l` shrinks: with `l = 0.05 m` and the simulator\'s 0.01 s '
        'step, `dt omega = dt u_y / l` is 0.2 rad per m/s of sideways command, and the '
        'starts that stay out are caught where the heading turns by half a turn per step '
        '(`|u_y| = pi l / dt` = 15.7 m/s: the robot flips back and forth, its point '
        'jumping by `2 l` and back) or by a whole turn (31.4 m/s: it does not move at all).  '
        'These are fixed points of the discrete map, not of the robot: a turn-rate limit '
        'removes them (the last row, 20 rad/s, i.e. 0.2 rad per step).', '']
    return md


def _md_fig3_derivation() -> list:
    """Fig. 3's travelling mode under a speed limit, from the equations."""
    return [
        "## Fig. 3 (biased law, mu2 = -mu1 = 1 m/s) with a speed limit", '',
        "Without a limit the formation travels at `2|c|/3` = 0.667 m/s with "
        "`e1 = e2 = -2c/3` = 2/3 m (set `U_u`; [paper.md](paper.md), erratum 1).  "
        "The paper does not consider limits.  From the equations:", '',
        '1. **It still travels, at exactly `max_speed`.**  On a collinear shape with agents '
        '1 and 3 on one side of agent 2 (`zh1 = -zh2 = n`), eq. 3flexmu with '
        '`mu1 = -mu2 = c` gives `u1 = -e1 n`, `u3 = -e2 n`, `u2 = (e1 + e2 + 2c) n`.  A '
        'travelling state needs three equal velocities.  One shorter than `vmax` is '
        'unsaturated, and unsaturated the only solution is `U_u` with speed `2|c|/3`, too '
        'fast when `vmax < 2|c|/3`; so all three move at exactly `vmax`, each command at '
        'least that long and pointing the same way.  (A non-collinear or `U_d`-like shape '
        'cannot travel: equal saturated velocities need parallel commands, hence collinear, '
        'and with agent 2 between the others the three parallel components sum to zero.)',
        '2. **The errors are not fixed any more.**  For `c < 0` the conditions are '
        '`e1 >= vmax`, `e2 >= vmax`, `e1 + e2 <= 2|c| - vmax`: a triangle in the '
        '`(e1, e2)` plane with corners `(vmax, vmax)`, `(vmax, 2|c| - 2 vmax)`, '
        '`(2|c| - 2 vmax, vmax)`, not empty exactly when `vmax <= 2|c|/3`.  Every point of '
        'it travels with its shape frozen: a two-parameter family of travelling '
        'equilibria where the paper has one.  While the angle is off 180 deg, agent 2 moves '
        'partly sideways, so `e_k\' = zh_k . (u_k - u_2) <= 0` for a saturated agent 1 or '
        '3 (second order in the angle), and an agent below its limit has '
        '`e_k\' = vmax - e_k` pulling it up to the limit: the transient carries the errors '
        'down to the edges `e_k = vmax` (agent k just at its limit), most of them to the '
        'corner `(vmax, vmax)`, and freezes them wherever the angle has settled.',
        '3. **The angle still returns to 180 deg, slower.**  Agents 1 and 3 move along '
        'their links, so only agent 2\'s sideways velocity turns them; for a small angle '
        '`phi` from 180 deg, `phi\' = -lambda phi` with '
        '`lambda = -sigma2 ((e1 + k)/L2 + (e2 + k)/L1)`, `sigma2 = min(1, vmax/|e1 + e2 + 2k|)`, '
        '`L_k = d_k + e_k` and `k = c` here.  Unsaturated at `U_u` this is the slow '
        'eigenvalue `(|c|/3)(1/L1 + 1/L2)` of [paper.md](paper.md) (0.042 1/s); saturated '
        'at `e1 = e2` it is `3 vmax / (2|c|)` times that: the angle settles as much slower '
        'as the formation travels.  Near the far corners, where one `e_k > |c|`, '
        '`lambda` can turn negative: those points are not stable.', '']


def _md_fig3_runs(travel, walls) -> list:
    """Fig. 3's runs against the closed forms: the table and how to read it."""
    md = [
        f'Checked on the run from the scenarios\' start (p1 = (-20, 10), p2 = (0, 0), '
        f'p3 = (5, 12) m, {travel[0]["t"][-1]:g} s) and on '
        f'{travel[0].get("n", 0)} random starts (the first of the basin study\'s; the '
        f'horizon {travel[0]["t"][-1]:g} s; wall time {walls["fig3"]:.0f} s):', '',
        '| max_speed (m/s) | predicted speed (m/s) | predicted set of (e1, e2) (m) | '
        'run: final e1, e2 (m) | run: final speed (m/s) | run: angle rate fitted / '
        'predicted (1/s) | random starts travelling | their e1, e2 in the set | '
        'at the corner | their e1, e2 range (m) |',
        '|---|---|---|---|---|---|---|---|---|---|']
    md += [_md_fig3_row(r) for r in travel]
    md += [
        '', 'Travelling: collinear within 0.5 deg and every agent at the predicted speed '
        'within 1 mm/s at the horizon; in the set: within 1 mm of it.  The fitted rate is '
        'taken while the angle is 0.1 to 1e-6 deg from 180.  The corner is '
        '`(vmax, vmax)` (for no limit, `U_u` itself).', '']
    return md


def _md_fig3_row(r) -> str:
    """One row of the Fig. 3 table: a ``max_speed``'s prediction, run and random starts."""
    p = r['predicted']
    vs = ', '.join(f'({a:.3g}, {b:.3g})' for a, b in p['vertices'])
    setdesc = (f'the point {vs}' if not p['saturated'] else f'triangle {vs}')
    f1, f2, _, sp = r['final']
    vm = 'none' if not r['max_speed'] else f"{r['max_speed']:g}"
    return (f"| {vm} | "
            f"{p['speed']:.3f} | {setdesc} | {f1:.4f}, {f2:.4f} | {sp:.4f} | "
            f"{r['angle_rate']:.4f} / {r['predicted_rate']:.4f} | "
            f"{r.get('fraction_travelling', math.nan) * 100:.1f} % | "
            f"{r.get('fraction_in_set', math.nan) * 100:.1f} % | "
            f"{r.get('fraction_corner', math.nan) * 100:.1f} % | "
            f"{r.get('e_min', math.nan):.3f} to {r.get('e_max', math.nan):.3f} |")


def _md_fig4_travelling(v_star: float) -> list:
    """Fig. 4's law: the collinear travelling state a speed limit makes stable."""
    return [
        "## Fig. 4's law gets a stable travelling state under a limit", '',
        'The triangle law has the same collinear shape with agents 1 and 3 on one side: '
        'with `zh2 = -W(phi) zh1`, its rotation term is '
        '`2c cos((theta - phi)/2) W(phi/2) zh1`, so on the line it acts like the biased law '
        'with `k = c cos(theta/2)` (0.866 m/s for Fig. 4; `theta = 0` is eq. muc, as in '
        '[paper.md](paper.md)).  Unlimited, `e1 = e2 = -2k/3` travels at `2k/3` = 0.577 m/s '
        'and is unstable (`lambda < 0`: the analogue of `U_u` for `c > 0`, Proposition 2).  '
        'With `vmax < 2k/3` the saturated set is the triangle `-e_k >= vmax`, '
        '`-(e1 + e2) <= 2k - vmax`, and `lambda` above is positive near its corner '
        '`(-(2k - 2 vmax), -vmax)` (link 1 short by more than `k`, agent 3 just at the '
        f'limit) when `vmax` is below {v_star:.3f} m/s (`stable_travelling_speed`, for '
        'd1 = 30 m, d2 = 10 m).  The starts of the table that do not reach the triangle at '
        '0.2 and 0.1 m/s end there: collinear, `e2 = -vmax`, `e1` close to '
        '`-(2k - 2 vmax)`, travelling at `vmax`.  At 0.5 and 1 m/s there is no such state.',
        '', '![limits](figures/limits.png)', '']


def _md_reproducing(walls) -> list:
    """How to make the page again, and what it costs."""
    return [
        '## Reproducing', '',
        '```bash',
        'scripts/reproduce.sh                     # everything, this page included',
        'scripts/reproduce.sh --only limits       # this page alone',
        'scripts/reproduce.sh --limits-n 200      # fewer random starts',
        '```', '',
        f'Cost: about {walls["fig4"] + walls["fig3"]:.0f} s of the reproduction\'s wall time '
        '(measured on a 2-core machine shared with other work).  The closed forms are '
        '`triflex_core.studies.limits.saturated_travelling_set`, `travelling_angle_rate` and '
        '`stable_travelling_speed`; `tests/test_limits_batch.py` checks them on the law '
        'and on runs, and runs both studies on a few starts.', '']


def write(out: str, n: int = 1000, travel_n: int = 200, t_end: float = 3000.0,
          travel_t_end: float = 1500.0) -> dict:
    """Compute, draw and write ``<out>/limits.md``; returns the results.

    Horizons in s: ``t_end`` of the Fig. 4 study, ``travel_t_end`` of Fig. 3's.
    """
    figs = os.path.join(out, 'figures')
    os.makedirs(figs, exist_ok=True)
    rows, travel, walls = compute(n, travel_n, t_end, travel_t_end)
    for r in rows:
        print(f"  {r['name']}: {r['fraction'] * 100:.1f} % reach, median "
              f"{_fmt_t(r['median_time'])} s, p95 {_fmt_t(r['p95_time'])} s; "
              f"{r['end_states']}", flush=True)
    for r in travel:
        print(f"  Fig. 3, max_speed {r['max_speed']:g}: final {r['final']}, rate "
              f"{r['angle_rate']:.5f} (predicted {r['predicted_rate']:.5f}) 1/s", flush=True)
    plot(rows, travel, os.path.join(figs, 'limits.png'))
    with open(os.path.join(out, 'limits.md'), 'w', encoding='utf-8') as fh:
        fh.write(markdown(rows, travel, walls,
                          os.path.exists(os.path.join(out, 'robots.md'))))
    return {'rows': rows, 'travel': travel, 'walls': walls}


def main(argv=None) -> int:
    """Write docs/limits.md and docs/figures/limits.png; exit status 0."""
    parser = argparse.ArgumentParser(prog='triflex-limits', description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', default=str(ROOT / 'docs'), help='output folder (docs)')
    parser.add_argument('--n', type=int, default=1000, help='random starts per setting')
    parser.add_argument('--travel-n', type=int, default=200,
                        help="random starts of Fig. 3's study")
    args = parser.parse_args(argv)
    write(os.path.abspath(args.out), args.n, args.travel_n)
    return 0


if __name__ == '__main__':
    sys.exit(main())
