"""Pictures of runs and analyses, in the style of the paper's Figs. 2-4.

``python -m triflex_sim.viz.plotting RUN/metrics.csv [-o PNG]`` draws a run's
CSV: the agents' trajectories in the world frame (agents 1, 2, 3 in red, green, blue, any
further agent in its colour of :func:`triflex_sim.viz.style.agent_colour`; open circle at
the start, filled at the end; a black arrow for a travelling formation) beside the angles
and the distance errors against time.  A CSV with headings (``psi1_deg``..., unicycles)
also gets each robot's heading as small arrows along its path, at the start and at the end.

Which formation it is comes from the CSV's columns (:func:`triflex_sim.io.runs.layout_of`):

* the paper's three agents: the first shape dotted, the final one in black with its third
  side dashed, the inter-angle (and its target) and e1, e2 against time;
* ``n`` agents on a chain or a ring: the graph's links (the ring closed) at the start
  (dotted) and at the end (black), the angle at each corner against time (agent ``j``'s
  colour), every link error ``e_k`` (the colour of the link's tail, agent ``k``; the legend
  in columns of five), and the shape error and its mirror's, m, on a log scale.

Uses matplotlib's Agg backend: no display needed.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from triflex_sim.io.runs import Layout, is_bag_path, layout_of, load_run, run_folder
from triflex_sim.viz.style import agent_colour, pyplot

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
    for i, path in enumerate(xy, start=1):
        colour = agent_colour(i)
        ax.plot(path[:, 0], path[:, 1], color=colour, lw=1.6, label=f'agent {i}')
        ax.plot(*path[0], 'o', ms=8, mfc='white', mec=colour, mew=2)
        ax.plot(*path[-1], 'o', ms=8, color=colour)


def _draw_headings(ax, d: dict, t: np.ndarray, xy: List[np.ndarray]) -> None:
    """Draw each robot's heading as small arrows at 12 samples along its path and the last."""
    span = max(float(np.ptp(np.concatenate(xy), axis=0).max()), 1e-9)
    marks = np.unique(np.r_[np.linspace(0, t.size - 1, 12).astype(int), t.size - 1])
    for i, path in enumerate(xy, start=1):
        psi = np.radians(d[f'psi{i}_deg'][marks])
        ax.quiver(path[marks, 0], path[marks, 1], np.cos(psi), np.sin(psi),
                  color=agent_colour(i),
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


def _draw_links(ax, xy: List[np.ndarray], layout: Layout) -> np.ndarray:
    """Draw the graph's links at the start (dotted) and at the end (black), a ring closed.

    Returns the final positions, one row per agent.
    """
    start = np.array([p[0] for p in xy])
    end = np.array([p[-1] for p in xy])
    order = list(range(layout.n)) + ([0] if layout.topology == 'ring' else [])
    ax.plot(start[order, 0], start[order, 1], color='0.6', lw=0.8, ls=':')
    ax.plot(end[order, 0], end[order, 1], color='k', lw=1.4)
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


def _legend_columns(count: int, per_column: int = 5) -> int:
    """Return the columns of a legend of ``count`` entries, ``per_column`` in each."""
    return max(1, -(-count // per_column))


def _draw_world(ax, d: dict, t: np.ndarray, xy: List[np.ndarray], title: str,
                layout: Layout) -> None:
    """Draw the run in the world frame: paths, headings, first and final shapes, travel."""
    _draw_paths(ax, xy)
    if 'psi1_deg' in d:
        _draw_headings(ax, d, t, xy)
    end = _draw_shapes(ax, xy) if layout.paper else _draw_links(ax, xy, layout)
    if t.size > 1:
        _draw_travel(ax, t, xy, end)
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x [m] (world frame)')
    ax.set_ylabel('y [m]')
    ax.grid(True, alpha=0.3)
    if layout.n <= 6:
        ax.legend(loc='best', fontsize=9)
    else:
        ax.legend(loc='best', fontsize=7, ncol=_legend_columns(layout.n, 6))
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


def _draw_corner_angles(ax, t: np.ndarray, d: dict, layout: Layout,
                        targets: Dict[str, float]) -> None:
    """Draw the angle at each corner against time in its agent's colour, targets dashed."""
    for j, name in zip(layout.corners, layout.angles):
        ax.plot(t, d[name], color=agent_colour(j), lw=1.3, label=f'agent {j}')
        target = targets.get(name)
        if target is not None and math.isfinite(target):
            ax.axhline(target, color=agent_colour(j), ls='--', lw=0.8)
    ax.set_ylabel(r'angle from $z_{j-1}$ to $z_j$ [deg]')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7 if len(layout.corners) > 5 else 9,
              ncol=_legend_columns(len(layout.corners)), loc='best')


def _draw_link_errors(ax, t: np.ndarray, d: dict, layout: Layout,
                      targets: Dict[str, float]) -> None:
    """Draw every link error e_k against time, in the colour of the link's tail agent."""
    for name, (tail, head) in zip(layout.errors, layout.links):
        ax.plot(t, d[name], color=agent_colour(tail), lw=1.3,
                label=f'{name} (p{tail} - p{head})')
    ax.axhline(0.0, color='0.5', lw=0.8)
    ax.set_ylabel('distance error [m]')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7 if len(layout.errors) > 5 else 9,
              ncol=_legend_columns(len(layout.errors)), loc='best')


def _draw_shape_error(ax, t: np.ndarray, d: dict, layout: Layout,
                      targets: Dict[str, float]) -> None:
    """Draw the shape error and its mirror's, m, on a log scale (0 drawn at 1e-12 m)."""
    for name, style in (('shape_error', dict(color='k', lw=1.4)),
                        ('mirror_error', dict(color='0.5', lw=1.0, ls='--'))):
        if name in d:
            ax.semilogy(t, np.maximum(d[name], 1e-12), label=name.replace('_', ' '), **style)
    ax.set_ylabel('RMS from the shape [m]')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=9, loc='best')


def _formation_final(d: dict, t: np.ndarray, layout: Layout) -> str:
    """Return the suptitle of an n-agent run: its largest final error and shape error."""
    worst = max(abs(float(d[name][-1])) for name in layout.errors)
    text = (f'{layout.n} agents on a {layout.topology}: final max |e_k| = {worst:.4f} m')
    if 'shape_error' in d:
        text += f', shape error = {float(d["shape_error"][-1]):.4g} m'
    if 'mirror_error' in d:
        text += f' (mirror {float(d["mirror_error"][-1]):.4g} m)'
    return text + f' at t = {t[-1]:.1f} s'


def _paper_figure(plt, d: dict, xy: List[np.ndarray], layout: Layout, title: str,
                  target_angle_deg: Optional[float]):
    """Return the figure of the paper's three agents (Figs. 2-4)."""
    t = d['t']
    fig = plt.figure(figsize=(11, 6.2), layout='constrained')
    grid = fig.add_gridspec(2, 2, width_ratios=(1.55, 1.0))
    _draw_world(fig.add_subplot(grid[:, 0]), d, t, xy, title, layout)
    ax_a = fig.add_subplot(grid[0, 1])
    _draw_angle(ax_a, t, d['angle_deg'], target_angle_deg)
    _draw_errors(fig.add_subplot(grid[1, 1], sharex=ax_a), t, d)
    final = (f'final: e1 = {d["e1"][-1]:+.4f} m, e2 = {d["e2"][-1]:+.4f} m, '
             f'angle = {d["angle_deg"][-1]:+.3f} deg at t = {t[-1]:.1f} s')
    fig.suptitle(final, fontsize=10)
    return fig


def _formation_figure(plt, d: dict, xy: List[np.ndarray], layout: Layout, title: str,
                      targets: Dict[str, float]):
    """Return the figure of n agents: the world, and the angles, errors, shape error."""
    t = d['t']
    panels = (([_draw_corner_angles] if layout.corners else []) + [_draw_link_errors]
              + ([_draw_shape_error] if 'shape_error' in d else []))
    fig = plt.figure(figsize=(11.5, max(6.2, 2.5 * len(panels) + 0.8)), layout='constrained')
    grid = fig.add_gridspec(len(panels), 2, width_ratios=(1.45, 1.0))
    _draw_world(fig.add_subplot(grid[:, 0]), d, t, xy, title, layout)
    first = None
    for row, draw in enumerate(panels):
        ax = fig.add_subplot(grid[row, 1], sharex=first)
        if first is None:
            first = ax
        draw(ax, t, d, layout, targets)
        if row < len(panels) - 1:
            ax.tick_params(labelbottom=False)
    ax.set_xlabel('t [s]')
    fig.suptitle(_formation_final(d, t, layout), fontsize=10)
    return fig


def _angle_targets(csv_path: str, layout: Layout,
                   target_angle_deg: Optional[float]) -> Dict[str, float]:
    """Return each corner's target angle, deg: ``target_angle_deg`` for all, else the summary's.

    The run's ``summary.json`` may give ``expected`` ``angle<j>_deg``; none is needed.
    """
    if target_angle_deg is not None:
        return {name: float(target_angle_deg) for name in layout.angles}
    expected = (_summary_for(csv_path) or {}).get('expected', {})
    if not isinstance(expected, dict):
        return {}
    return {name: float(expected[name]) for name in layout.angles
            if isinstance(expected.get(name), (int, float))}


def plot_run(csv_path: str, png_path: str, title: Optional[str] = None,
             target_angle_deg: Optional[float] = None) -> str:
    """Draw the run in ``csv_path`` (a CSV or a bag) to ``png_path``; returns ``png_path``.

    Either layout of the monitor's CSV (:func:`triflex_sim.io.runs.layout_of`); the
    formation's size and graph come from its columns.  ``target_angle_deg`` is the target
    of the paper's inter-angle, or of every corner of n agents (default: the summary's).

    Raises
    ------
    ValueError
        If the run has no samples or its columns are no formation's.
    """
    plt = pyplot()
    d = load_run(csv_path)
    if d['t'].size == 0:
        raise ValueError(f'{csv_path} has no samples')
    layout = layout_of(d)
    xy = [np.stack([d[f'x{i}'], d[f'y{i}']], axis=1) for i in range(1, layout.n + 1)]
    if layout.paper:
        title, target_angle_deg = _labels(csv_path, title, target_angle_deg)
        fig = _paper_figure(plt, d, xy, layout, title, target_angle_deg)
    else:
        targets = _angle_targets(csv_path, layout, target_angle_deg)
        title, _ = _labels(csv_path, title, math.nan)
        fig = _formation_figure(plt, d, xy, layout, title, targets)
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
