"""An animation of a run: the formation moving in the world frame, as a GIF or an MP4.

``scripts/plot.sh RUN/metrics.csv --animate`` (or a bag) writes ``formation.gif`` beside
it (:func:`animate_run`).  Each frame shows what the markers show (triflex_sim.viz.markers):
the agents in their colours with the trail of their recent path, z1 and z2 coloured by
their distance errors (green at 0, red from ``error_full_m``), the uncontrolled third side
in grey, and the time, e1, e2 and the inter-angle.  The frames sample the run evenly in
simulated time (at most ``frames``; the last frame is the run's end).  A ``.gif`` is
written with matplotlib's PillowWriter (Pillow comes with matplotlib); ``.mp4`` needs
``ffmpeg`` on the PATH.  Agg backend: no display needed.
"""

from __future__ import annotations

import shutil
from typing import NamedTuple, Optional

import numpy as np

from triflex_sim.io.runs import load_run
from triflex_sim.viz.markers import error_colour
from triflex_sim.viz.style import AGENT_COLOURS, THIRD_SIDE_RGBA, pyplot

__all__ = ['frame_indices', 'animate_run']


def frame_indices(t: np.ndarray, frames: int) -> np.ndarray:
    """Return the indices of at most ``frames`` samples spread evenly in time, both ends in."""
    if t.size == 0:
        return np.zeros(0, dtype=int)
    if t.size <= frames:
        return np.arange(t.size)
    wanted = np.linspace(t[0], t[-1], frames)
    idx = np.unique(np.clip(np.searchsorted(t, wanted), 0, t.size - 1))
    idx[-1] = t.size - 1
    return idx


class _Series(NamedTuple):
    """A run's samples as the frames draw them; ``p`` is (sample, agent, x or y), m."""

    t: np.ndarray
    p: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    angle: np.ndarray


class _Artists(NamedTuple):
    """What a frame updates: trails and dots by agent, the three sides, the text."""

    trails: list
    dots: list
    link1: object
    link2: object
    third: object
    text: object


def _writer_suffix(out_path: str, frames: int) -> str:
    """Return ``gif`` or ``mp4``, the kind of file to write; ValueError if none can be."""
    if frames < 2:
        raise ValueError(f'an animation needs at least 2 frames, got {frames}')
    suffix = out_path.rsplit('.', 1)[-1].lower()
    if suffix not in ('gif', 'mp4'):
        raise ValueError(f'animations are .gif or .mp4, got {out_path}')
    if suffix == 'mp4' and shutil.which('ffmpeg') is None:
        raise ValueError('an .mp4 needs ffmpeg on the PATH; write a .gif instead')
    return suffix


def _series(csv_path: str, d1: Optional[float], d2: Optional[float]) -> _Series:
    """Load the run; the errors against ``d1``, ``d2`` if given, else the run's own."""
    d = load_run(csv_path)
    t = d['t']
    if t.size == 0:
        raise ValueError(f'{csv_path} has no samples')
    p = np.stack([np.stack([d[f'x{i}'], d[f'y{i}']], axis=1) for i in (1, 2, 3)], axis=1)
    z1 = np.linalg.norm(p[:, 0] - p[:, 1], axis=1)
    z2 = np.linalg.norm(p[:, 1] - p[:, 2], axis=1)
    nan = np.full(t.size, np.nan)
    e1 = z1 - d1 if d1 is not None else d.get('e1', nan)
    e2 = z2 - d2 if d2 is not None else d.get('e2', nan)
    return _Series(t, p, e1, e2, d.get('angle_deg', nan))


def _world_axes(plt, p: np.ndarray):
    """Return a figure and its axes spanning every position of ``p``, with a margin."""
    lo, hi = p.reshape(-1, 2).min(axis=0), p.reshape(-1, 2).max(axis=0)
    pad = 0.08 * max(hi - lo) + 1.0
    aspect = (hi[1] - lo[1] + 2 * pad) / (hi[0] - lo[0] + 2 * pad)
    fig, ax = plt.subplots(figsize=(6.4, min(max(6.4 * aspect, 3.2), 9.6) + 0.6),
                           layout='constrained')
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect('equal', adjustable='box')
    ax.set_xlabel('x [m] (world frame)')
    ax.set_ylabel('y [m]')
    ax.grid(True, alpha=0.3)
    return fig, ax


def _artists(ax) -> _Artists:
    """Add the (empty) trails, sides, agents and text to ``ax``, and the legend."""
    trails = [ax.plot([], [], color=c, lw=1.0, alpha=0.6)[0] for c in AGENT_COLOURS]
    link1, = ax.plot([], [], lw=2.5, solid_capstyle='round')
    link2, = ax.plot([], [], lw=2.5, solid_capstyle='round')
    third, = ax.plot([], [], lw=1.0, ls='--', color=THIRD_SIDE_RGBA)
    dots = [ax.plot([], [], 'o', ms=9, color=c, label=f'agent {i}')[0]
            for i, c in enumerate(AGENT_COLOURS, start=1)]
    text = ax.text(0.02, 0.98, '', transform=ax.transAxes, va='top', family='monospace',
                   fontsize=9)
    ax.legend(loc='lower right', fontsize=8)
    return _Artists(trails, dots, link1, link2, third, text)


def _drawer(series: _Series, artists: _Artists, error_full_m: float, trail_s: float):
    """Return ``draw(k)``: the artists set to sample ``k``, for FuncAnimation."""
    t, p, e1, e2, angle = series
    trails, dots, link1, link2, third, text = artists

    def draw(k):
        now = p[k]
        first = np.searchsorted(t, t[k] - trail_s)
        for i in range(3):
            trails[i].set_data(p[first:k + 1, i, 0], p[first:k + 1, i, 1])
            dots[i].set_data([now[i, 0]], [now[i, 1]])
        link1.set_data(now[[0, 1], 0], now[[0, 1], 1])
        link1.set_color(error_colour(float(e1[k]), error_full_m))
        link2.set_data(now[[1, 2], 0], now[[1, 2], 1])
        link2.set_color(error_colour(float(e2[k]), error_full_m))
        third.set_data(now[[2, 0], 0], now[[2, 0], 1])
        text.set_text(f't = {t[k]:7.2f} s\ne1 = {e1[k]:+8.4f} m\ne2 = {e2[k]:+8.4f} m\n'
                      f'angle = {angle[k]:+8.3f} deg')
        return trails + dots + [link1, link2, third, text]

    return draw


def animate_run(csv_path: str, out_path: str, frames: int = 150, fps: int = 15,
                d1: Optional[float] = None, d2: Optional[float] = None,
                error_full_m: float = 5.0, trail_s: float = 20.0, dpi: int = 80) -> str:
    """Write the animation of the run in ``csv_path`` (a CSV or a bag) to ``out_path``.

    Parameters
    ----------
    csv_path : str
        A monitor CSV, or a bag of the run (:func:`triflex_sim.io.runs.load_run`).
    out_path : str
        ``.gif`` (PillowWriter) or ``.mp4`` (ffmpeg).
    frames : int
        At most this many frames, >= 2.
    fps : int
        Frames per second of the file.
    d1, d2 : float, optional
        Desired lengths, m, for the link colours; default: the run's ``e1``, ``e2``.
    error_full_m : float
        Error drawn red, m.
    trail_s : float
        Simulated seconds of path behind each agent.
    dpi : int
        Resolution.

    Returns
    -------
    str
        ``out_path``.

    Raises
    ------
    ValueError
        With no samples, fewer than 2 frames, or an unknown suffix; an ``.mp4`` without ffmpeg.
    """
    suffix = _writer_suffix(out_path, frames)
    series = _series(csv_path, d1, d2)
    idx = frame_indices(series.t, frames)

    plt = pyplot()
    from matplotlib import animation
    fig, ax = _world_axes(plt, series.p)
    draw = _drawer(series, _artists(ax), error_full_m, trail_s)
    anim = animation.FuncAnimation(fig, draw, frames=list(idx), blit=False)
    writer = (animation.PillowWriter(fps=fps) if suffix == 'gif'
              else animation.FFMpegWriter(fps=fps))
    try:
        anim.save(out_path, writer=writer, dpi=dpi)
    finally:
        plt.close(fig)
    return out_path
