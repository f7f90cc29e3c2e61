"""Pictures of runs and analyses, in the style of the paper's Figs. 2-4.

``python -m triflex_sim.viz.plotting RUN/metrics.csv [-o PNG]`` draws a run's
CSV: the three agents' trajectories in the world frame (agents 1, 2, 3 in
red, green, blue; open circle at the start, filled at the end; the final
shape in black, its third side dashed; a black arrow for a travelling
formation) beside the inter-angle and the distance errors against time.  A CSV with
headings (``psi1_deg``..., unicycles) also gets each robot's heading as small arrows
along its path, at the start and at the end.
Uses matplotlib's Agg backend: no display needed.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import List, Optional, Sequence, Tuple

import numpy as np

from triflex_sim.io.runs import is_bag_path, load_run, run_folder
from triflex_sim.viz.style import AGENT_COLOURS, pyplot

__all__ = ['plot_run', 'plot_stability_map', 'plot_drift', 'main']


def _summary_for(csv_path: str) -> Optional[dict]:
    path = os.path.join(run_folder(csv_path), 'summary.json')
    try:
        with open(path, encoding='utf-8') as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None


def _labels(csv_path: str, title: Optional[str],
            target_angle_deg: Optional[float]) -> Tuple[str, Optional[float]]:
    """Return the title and target angle (deg): as given, else from the run's summary."""
    summary = _summary_for(csv_path)
    if target_angle_deg is None and summary:
        target_angle_deg = summary.get('expected', {}).get('angle_deg')
    if title is None:
        title = ((summary or {}).get('scenario')
                 or os.path.basename(run_folder(csv_path)))
    return title, target_angle_deg


def _draw_paths(ax, xy: List[np.ndarray]) -> None:
    """Draw each agent's path in its colour: an open circle at the start, filled at the end."""
    for i, (path, colour) in enumerate(zip(xy, AGENT_COLOURS), start=1):
        ax.plot(path[:, 0], path[:, 1], color=colour, lw=1.6, label=f'agent {i}')
        ax.plot(*path[0], 'o', ms=8, mfc='white', mec=colour, mew=2)
        ax.plot(*path[-1], 'o', ms=8, color=colour)


def _draw_headings(ax, d: dict, t: np.ndarray, xy: List[np.ndarray]) -> None:
    """Draw each robot's heading as small arrows at 12 samples along its path and the last."""
    span = max(float(np.ptp(np.concatenate(xy), axis=0).max()), 1e-9)
    marks = np.unique(np.r_[np.linspace(0, t.size - 1, 12).astype(int), t.size - 1])
    for i, (path, colour) in enumerate(zip(xy, AGENT_COLOURS), start=1):
        psi = np.radians(d[f'psi{i}_deg'][marks])
        ax.quiver(path[marks, 0], path[marks, 1], np.cos(psi), np.sin(psi), color=colour,
                  angles='xy', scale_units='xy', scale=25.0 / span, width=0.004,
                  zorder=3)


def _draw_shapes(ax, xy: List[np.ndarray]) -> np.ndarray:
    """Draw the first shape dotted and the final one in black (third side dashed).

    Returns the final positions, one row per agent.
    """
    start = np.array([p[0] for p in xy])
    end = np.array([p[-1] for p in xy])
    ax.plot(start[[0, 1, 2, 0], 0], start[[0, 1, 2, 0], 1], color='0.6', lw=0.8, ls=':')
    ax.plot(end[:, 0], end[:, 1], color='k', lw=1.4)
    ax.plot(end[[2, 0], 0], end[[2, 0], 1], color='k', lw=1.0, ls='--')
    return end


def _draw_travel(ax, t: np.ndarray, xy: List[np.ndarray], end: np.ndarray) -> None:
    """Draw the centroid's velocity over the last second as an arrow, if it moves."""
    k0 = max(0, t.size - 1 - max(1, int(round(1.0 / max(t[-1] - t[-2], 1e-9)))))
    v = ((end.mean(axis=0) - np.array([p[k0] for p in xy]).mean(axis=0))
         / max(t[-1] - t[k0], 1e-9))
    speed = float(np.hypot(*v))
    if speed > 1e-3:
        span = np.ptp(np.concatenate(xy), axis=0).max()
        arrow = v / speed * 0.12 * span
        c = end[np.argmax(end @ v)]       # the leading agent
        ax.annotate('', xy=c + arrow, xytext=c,
                    arrowprops=dict(arrowstyle='-|>', color='k', lw=2.0))
        ax.text(*(c + arrow), f'  {speed:.3f} m/s', va='center')


def _draw_world(ax, d: dict, t: np.ndarray, xy: List[np.ndarray], title: str) -> None:
    """Draw the run in the world frame: paths, headings, first and final shapes, travel."""
    _draw_paths(ax, xy)
    if 'psi1_deg' in d:
        _draw_headings(ax, d, t, xy)
    end = _draw_shapes(ax, xy)
    if t.size > 1:
        _draw_travel(ax, t, xy, end)
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x [m] (world frame)')
    ax.set_ylabel('y [m]')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best', fontsize=9)
    ax.set_title(f'{title}: world frame (open circle: start, filled: end)', fontsize=10)


def _draw_angle(ax_a, t: np.ndarray, angle_deg: np.ndarray,
                target_angle_deg: Optional[float]) -> None:
    """Draw the inter-angle against time, and its target (dashed) if finite."""
    ax_a.plot(t, angle_deg, color='k', lw=1.4, label='inter-angle')
    if target_angle_deg is not None and math.isfinite(target_angle_deg):
        ax_a.axhline(target_angle_deg, color='0.5', ls='--', lw=1.0,
                     label=f'{target_angle_deg:g} deg')
    ax_a.set_ylabel('angle from z1 to z2 [deg]')
    ax_a.grid(True, alpha=0.3)
    ax_a.legend(fontsize=9)


def _draw_errors(ax_e, t: np.ndarray, d: dict) -> None:
    """Draw the distance errors e1 and e2 against time."""
    ax_e.plot(t, d['e1'], color='tab:purple', lw=1.4, label='e1 = |z1| - d1')
    ax_e.plot(t, d['e2'], color='tab:orange', lw=1.4, label='e2 = |z2| - d2')
    ax_e.axhline(0.0, color='0.5', lw=0.8)
    ax_e.set_xlabel('t [s]')
    ax_e.set_ylabel('distance error [m]')
    ax_e.grid(True, alpha=0.3)
    ax_e.legend(fontsize=9)


def plot_run(csv_path: str, png_path: str, title: Optional[str] = None,
             target_angle_deg: Optional[float] = None) -> str:
    """Draw the run in ``csv_path`` (a CSV or a bag) to ``png_path``; returns ``png_path``."""
    plt = pyplot()
    d = load_run(csv_path)
    if d['t'].size == 0:
        raise ValueError(f'{csv_path} has no samples')
    title, target_angle_deg = _labels(csv_path, title, target_angle_deg)
    t = d['t']
    xy = [np.stack([d[f'x{i}'], d[f'y{i}']], axis=1) for i in (1, 2, 3)]

    fig = plt.figure(figsize=(11, 6.2), layout='constrained')
    grid = fig.add_gridspec(2, 2, width_ratios=(1.55, 1.0))
    _draw_world(fig.add_subplot(grid[:, 0]), d, t, xy, title)
    ax_a = fig.add_subplot(grid[0, 1])
    _draw_angle(ax_a, t, d['angle_deg'], target_angle_deg)
    _draw_errors(fig.add_subplot(grid[1, 1], sharex=ax_a), t, d)
    final = (f'final: e1 = {d["e1"][-1]:+.4f} m, e2 = {d["e2"][-1]:+.4f} m, '
             f'angle = {d["angle_deg"][-1]:+.3f} deg at t = {t[-1]:.1f} s')
    fig.suptitle(final, fontsize=10)
    os.makedirs(os.path.dirname(os.path.abspath(png_path)), exist_ok=True)
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
    return png_path


def plot_stability_map(cs: Sequence[float], thetas_deg: Sequence[float], rates: np.ndarray,
                       d1: float, d2: float, png_path: str) -> str:
    """Heat map of the slowest local rate of the triangle law over (c, theta)."""
    plt = pyplot()
    from matplotlib.colors import LogNorm
    cs = np.asarray(cs)
    thetas = np.asarray(thetas_deg)
    fig, ax = plt.subplots(figsize=(9, 5.6), layout='constrained')
    positive = np.where(rates > 0, rates, np.nan)
    mesh = ax.pcolormesh(cs, thetas, positive, shading='nearest', cmap='viridis',
                         norm=LogNorm(vmin=max(np.nanmin(positive), 1e-4), vmax=1.0))
    fig.colorbar(mesh, ax=ax,
                 label='slowest local convergence rate [1/s] (-max Re eig of eq. Je2)')
    if (rates <= 0).any():
        ax.contourf(cs, thetas, (rates <= 0).astype(float), levels=[0.5, 1.5], colors='red',
                    alpha=0.6)
    cont = ax.contour(cs, thetas, rates, levels=[0.01, 0.1, 0.5, 0.9], colors='w', linewidths=0.8)
    ax.clabel(cont, fmt='%g', fontsize=8)
    ax.set_xscale('log')
    ax.set_xlabel('gain c [m/s]')
    ax.set_ylabel('theta [deg]')
    hurwitz = ('J_e Hurwitz at every point: stable for every gain shown' if (rates > 0).all()
               else 'red: J_e not Hurwitz')
    ax.set_title(f'Triangle law (eq. 3flexW3), d1 = {d1:g} m, d2 = {d2:g} m: {hurwitz}.\n'
                 "Theorem 1 asks only for a 'sufficiently small' c > 0; white: rate contours",
                 fontsize=10)
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
    return png_path


def plot_drift(biases: Sequence[float], times: Sequence[float], png_path: str,
               csv_path: Optional[str] = None) -> str:
    """Time to collinear against the bias (log-log), and a run's angle if given."""
    plt = pyplot()
    b = np.abs(np.asarray(biases, dtype=float))
    t = np.asarray(times, dtype=float)
    ncols = 2 if csv_path else 1
    fig, axes = plt.subplots(1, ncols, figsize=(5.2 * ncols, 4.4), layout='constrained',
                             squeeze=False)
    ax = axes[0, 0]
    ax.loglog(b, t, 'ko-', label='reference model')
    ok = np.isfinite(t)
    if ok.sum() >= 2:
        slope, icpt = np.polyfit(np.log(b[ok]), np.log(t[ok]), 1)
        ax.loglog(b, np.exp(icpt) * b ** slope, 'r--', lw=1, label=f'fit: t ~ |bias|^{slope:.2f}')
    ax.set_xlabel("bias of agent 2's range to agent 1 [m]")
    ax.set_ylabel('time to collinear (within 1 deg) [s]')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=9)
    ax.set_title('Plain flexible law (c = 0) with one biased sensor')
    if csv_path:
        d = load_run(csv_path)
        ax2 = axes[0, 1]
        ax2.plot(d['t'], d['angle_deg'], 'k')
        ax2.set_xlabel('t [s]')
        ax2.set_ylabel('inter-angle [deg]')
        ax2.grid(True, alpha=0.3)
        ax2.set_title('distributed run (bias_drift scenario)')
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
    return png_path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='triflex-plot',
                                     description='Draw a triflex run (CSV or bag) as a PNG.')
    parser.add_argument('csv', help='a monitor CSV (metrics.csv) or a bag (runs/<run>/bag)')
    parser.add_argument('-o', '--output', help='PNG path (default: formation.png beside the '
                        'CSV; bag.png in the run folder of a bag)')
    parser.add_argument('--title', help='title (default: the scenario name)')
    parser.add_argument('--animate', action='store_true', help='an animation instead '
                        '(-o .gif or .mp4, default formation.gif/bag.gif; '
                        'triflex_sim.viz.animation)')
    parser.add_argument('--frames', type=int, default=150, help='frames of the animation')
    args = parser.parse_args(argv)
    kind = 'gif' if args.animate else 'png'
    name = 'bag.' if is_bag_path(args.csv) else 'formation.'
    out = args.output or os.path.join(run_folder(args.csv), name + kind)
    try:
        if args.animate:
            from triflex_sim.viz.animation import animate_run
            print(animate_run(args.csv, out, frames=args.frames))
            return 0
        print(plot_run(args.csv, out, title=args.title))
    except (OSError, ValueError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
