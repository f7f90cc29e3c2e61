"""The animation of a run (triflex_sim.viz.animation, scripts/plot.sh --animate)."""

import shutil

import numpy as np
import pytest
from PIL import Image

from triflex_sim.viz.animation import animate_run, frame_indices
from triflex_core.metrics import COLUMNS, formation_metrics
from triflex_sim.viz.plotting import main as plot_main

pytestmark = pytest.mark.pure


def _csv(path, n=60):
    rows = []
    for k in range(n):
        t = 0.1 * k
        xy = [(-20.0 + 0.1 * k, 10.0), (0.0, 0.05 * k), (5.0, 12.0 - 0.02 * k)]
        m = formation_metrics(xy, 30.0, 10.0)
        rows.append([t, *xy[0], *xy[1], *xy[2], *(m[c] for c in COLUMNS[7:])])
    path.write_text(','.join(COLUMNS) + '\n'
                    + '\n'.join(','.join(repr(float(v)) for v in r) for r in rows) + '\n')
    return path


def test_frames_spread_evenly_over_the_run_ending_at_its_end():
    t = np.arange(1000) * 0.01
    idx = frame_indices(t, 11)
    assert idx[0] == 0 and idx[-1] == 999 and len(idx) == 11
    assert np.allclose(np.diff(t[idx]), 1.0, atol=0.011)
    assert list(frame_indices(t[:5], 11)) == [0, 1, 2, 3, 4]


def test_a_run_becomes_a_gif_with_the_frames_asked_for(tmp_path):
    csv = _csv(tmp_path / 'metrics.csv')
    out = animate_run(str(csv), str(tmp_path / 'run.gif'), frames=6, fps=5)
    with Image.open(out) as im:
        assert im.n_frames == 6
        im.seek(5)
        last = np.asarray(im.convert('RGB'))
    assert (last != 255).any()                     # something drawn
    # scripts/plot.sh --animate: formation.gif beside the CSV
    assert plot_main([str(csv), '--animate', '--frames', '3']) == 0
    with Image.open(tmp_path / 'formation.gif') as im:
        assert im.n_frames == 3


def test_bad_requests_are_refused(tmp_path):
    csv = _csv(tmp_path / 'metrics.csv', n=3)
    with pytest.raises(ValueError, match='frames'):
        animate_run(str(csv), str(tmp_path / 'a.gif'), frames=1)
    with pytest.raises(ValueError, match='gif or .mp4'):
        animate_run(str(csv), str(tmp_path / 'a.avi'))
    if shutil.which('ffmpeg') is None:
        with pytest.raises(ValueError, match='ffmpeg'):
            animate_run(str(csv), str(tmp_path / 'a.mp4'))
