"""Pictures: a run's CSV to a PNG like the paper's Figs. 2-4, and the maps."""

import pytest
import csv
import math

import numpy as np

from triflex_core.control import FormationGains
from triflex_sim.viz import plotting
from triflex_core.metrics import COLUMNS, formation_metrics
from triflex_core.reference import simulate

pytestmark = pytest.mark.pure


def write_csv(path, traj, dt, d1=30.0, d2=10.0):
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for k, p in enumerate(traj):
            m = formation_metrics(p, d1, d2, speed=0.0)
            w.writerow([k * dt, *p.ravel(), *[m[c] for c in COLUMNS[7:]]])


def colour_fraction(img, rgb, tol=0.08):
    return np.mean(np.all(np.abs(img[..., :3] - np.array(rgb)) < tol, axis=-1))


def test_a_run_is_drawn_with_the_agents_colours(tmp_path):
    g = FormationGains(law='triangle', c=1.0, theta=math.radians(60.0))
    traj = simulate([-20, 10, 0, 0, 5, 12], g, 0.05, 1200)
    path = tmp_path / 'metrics.csv'
    write_csv(path, traj, 0.05)
    png = plotting.plot_run(str(path), str(tmp_path / 'run.png'), title='test',
                            target_angle_deg=60.0)
    import matplotlib.image
    img = matplotlib.image.imread(png)
    assert img.shape[0] > 500 and img.shape[1] > 900
    # matplotlib's tab:red, tab:green, tab:blue (agents 1, 2, 3) are all drawn
    for rgb in ((0.839, 0.153, 0.157), (0.173, 0.627, 0.173), (0.122, 0.467, 0.706)):
        assert colour_fraction(img, rgb) > 1e-4, rgb


def test_plot_command_refuses_a_missing_or_empty_csv(tmp_path, capsys):
    assert plotting.main([str(tmp_path / 'none.csv')]) == 2
    empty = tmp_path / 'empty.csv'
    empty.write_text(','.join(COLUMNS) + '\n')
    assert plotting.main([str(empty)]) == 2
    assert 'no samples' in capsys.readouterr().err


def test_stability_map_and_drift_pictures(tmp_path):
    cs = np.geomspace(0.1, 10, 6)
    th = np.linspace(-150, 150, 7)
    rates = np.outer(np.cos(np.radians(th)) + 1.1, cs) / 30.0
    assert plotting.plot_stability_map(cs, th, rates, 30.0, 10.0, str(tmp_path / 'm.png'))
    assert (tmp_path / 'm.png').stat().st_size > 10000
    assert plotting.plot_drift([0.1, 0.2, 0.4], [740.0, 370.0, 185.0], str(tmp_path / 'd.png'))
    assert (tmp_path / 'd.png').stat().st_size > 10000
