"""An animation of a run: the formation moving in the world frame, as a GIF or an MP4.

``scripts/plot.sh RUN/metrics.csv --animate`` (or a bag) writes ``formation.gif`` beside
it (:func:`animate_run`).  Each frame shows what the markers show (triflex_sim.viz.markers):
the agents in their colours (:func:`triflex_sim.viz.style.agent_colour`) with the trail of
their recent path and the formation's links coloured by their distance errors (green at 0,
red from ``error_full_m``).  The formation comes from the run's columns
(:func:`triflex_sim.io.runs.layout_of`): the paper's three agents show z1 and z2, the
uncontrolled third side in grey, and the time, e1, e2 and the inter-angle; ``n`` agents
show every link of their chain or ring (the ring closed) and the time, the largest
``|e_k|`` and the shape error.  The frames sample the run evenly in
simulated time (at most ``frames``; the last frame is the run's end).  A ``.gif`` is
written with matplotlib's PillowWriter (Pillow comes with matplotlib); ``.mp4`` needs
``ffmpeg`` on the PATH.  Agg backend: no display needed.
"""

from __future__ import annotations

import shutil
from typing import Callable, NamedTuple, Optional, Tuple

import numpy as np

from triflex_sim.io.runs import Layout, layout_of, load_run
from triflex_sim.viz.markers import error_colour
from triflex_sim.viz.style import THIRD_SIDE_RGBA, agent_colour, pyplot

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
    """A run's samples as the frames draw them.

    ``p`` is (sample, agent, x or y), m; ``links`` the ``(tail, head)`` agents of each
    coloured link and ``errors`` (sample, link) their distance errors, m; ``third`` the
    agents of the paper's uncontrolled third side, or None; ``text(k)`` the frame's text.
    """

    t: np.ndarray
    p: np.ndarray
    links: Tuple[Tuple[int, int], ...]
    errors: np.ndarray
    third: Optional[Tuple[int, int]]
    text: Callable[[int], str]


class _Artists(NamedTuple):
    """What a frame updates: trails and dots by agent, the links, the third side, the text."""

    trails: list
    dots: list
    links: list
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


def _paper_series(d: dict, p: np.ndarray, d1: Optional[float],
                  d2: Optional[float]) -> _Series:
    """Return the paper's three agents' series: z1, z2 (against ``d1``, ``d2``), the third side."""
    t = d['t']
    z1 = np.linalg.norm(p[:, 0] - p[:, 1], axis=1)
    z2 = np.linalg.norm(p[:, 1] - p[:, 2], axis=1)
    nan = np.full(t.size, np.nan)
    e1 = z1 - d1 if d1 is not None else d.get('e1', nan)
    e2 = z2 - d2 if d2 is not None else d.get('e2', nan)
    angle = d.get('angle_deg', nan)

    def text(k: int) -> str:
        return (f't = {t[k]:7.2f} s\ne1 = {e1[k]:+8.4f} m\ne2 = {e2[k]:+8.4f} m\n'
                f'angle = {angle[k]:+8.3f} deg')
    return _Series(t, p, ((1, 2), (2, 3)), np.stack([e1, e2], axis=1), (3, 1), text)


def _formation_series(d: dict, p: np.ndarray, layout: Layout) -> _Series:
    """Return the series of ``n`` agents: every link of the chain or ring, by its ``e<k>``."""
    t = d['t']
    errors = np.stack([d[name] for name in layout.errors], axis=1)
    worst = np.nanmax(np.abs(errors), axis=1) if errors.size else np.full(t.size, np.nan)
    shape = d.get('shape_error')

    def text(k: int) -> str:
        out = f't = {t[k]:7.2f} s\nmax |e| = {worst[k]:8.4f} m'
        if shape is not None:
            out += f'\nshape = {shape[k]:8.4f} m'
        return out
    return _Series(t, p, layout.links, errors, None, text)


def _series(csv_path: str, d1: Optional[float], d2: Optional[float]) -> _Series:
    """Load the run; the paper's errors against ``d1``, ``d2`` if given, else the run's own."""
    d = load_run(csv_path)
    t = d['t']
    if t.size == 0:
        raise ValueError(f'{csv_path} has no samples')
    layout = layout_of(d)
    p = np.stack([np.stack([d[f'x{i}'], d[f'y{i}']], axis=1)
                  for i in range(1, layout.n + 1)], axis=1)
    if layout.paper:
        return _paper_series(d, p, d1, d2)
    return _formation_series(d, p, layout)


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


def _artists(ax, series: _Series) -> _Artists:
    """Add the (empty) trails, links, agents and text to ``ax``, and the legend."""
    n = series.p.shape[1]
    trails = [ax.plot([], [], color=agent_colour(i), lw=1.0, alpha=0.6)[0]
              for i in range(1, n + 1)]
    links = [ax.plot([], [], lw=2.5, solid_capstyle='round')[0] for _ in series.links]
    third = None
    if series.third is not None:
        third, = ax.plot([], [], lw=1.0, ls='--', color=THIRD_SIDE_RGBA)
    dots = [ax.plot([], [], 'o', ms=9, color=agent_colour(i), label=f'agent {i}')[0]
            for i in range(1, n + 1)]
    text = ax.text(0.02, 0.98, '', transform=ax.transAxes, va='top', family='monospace',
                   fontsize=9)
    if n <= 6:
        ax.legend(loc='lower right', fontsize=8)
    else:
        ax.legend(loc='lower right', fontsize=6, ncol=-(-n // 6))
    return _Artists(trails, dots, links, third, text)


def _drawer(series: _Series, artists: _Artists, error_full_m: float, trail_s: float):
    """Return ``draw(k)``: the artists set to sample ``k``, for FuncAnimation."""
    t, p = series.t, series.p
    trails, dots, links, third, text = artists
    ends = [(a - 1, b - 1) for a, b in series.links]

    def draw(k):
        now = p[k]
        first = np.searchsorted(t, t[k] - trail_s)
        for i in range(p.shape[1]):
            trails[i].set_data(p[first:k + 1, i, 0], p[first:k + 1, i, 1])
            dots[i].set_data([now[i, 0]], [now[i, 1]])
        for line, (a, b), e in zip(links, ends, series.errors[k]):
            line.set_data(now[[a, b], 0], now[[a, b], 1])
            line.set_color(error_colour(float(e), error_full_m))
        changed = trails + dots + links + [text]
        if third is not None:
            a, b = series.third
            third.set_data(now[[a - 1, b - 1], 0], now[[a - 1, b - 1], 1])
            changed.append(third)
        text.set_text(series.text(k))
        return changed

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
        The paper's three agents: desired lengths, m, for the colours of z1 and z2; default:
        the run's ``e1``, ``e2``.  A formation of ``n`` agents takes its ``e<k>`` columns.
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
        With no samples, fewer than 2 frames, or an unknown suffix; an ``.mp4`` without ffmpeg;
        columns that are no formation's (:func:`triflex_sim.io.runs.layout_of`).
    """
    suffix = _writer_suffix(out_path, frames)
    series = _series(csv_path, d1, d2)
    idx = frame_indices(series.t, frames)

    plt = pyplot()
    from matplotlib import animation
    fig, ax = _world_axes(plt, series.p)
    draw = _drawer(series, _artists(ax, series), error_full_m, trail_s)
    anim = animation.FuncAnimation(fig, draw, frames=list(idx), blit=False)
    writer = (animation.PillowWriter(fps=fps) if suffix == 'gif'
              else animation.FFMpegWriter(fps=fps))
    try:
        anim.save(out_path, writer=writer, dpi=dpi)
    finally:
        plt.close(fig)
    return out_path
