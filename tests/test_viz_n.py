"""Pictures and views of a formation of any size: the colours of n agents, the layout read
from a CSV's columns, the picture and the animation of n agents on a chain or a ring, and
the markers scene of their graph.  Synthetic runs in the monitor's n-agent layout
(triflex_core.metrics.Target.columns): no ROS graph."""

import csv

import numpy as np
import pytest

from triflex_core import laws
from triflex_core.metrics import COLUMNS, HEADING_COLUMNS, formation_metrics_n, target_of
from triflex_core.specs.agent import MAX_AGENTS
from triflex_sim.io.runs import layout_of, load_run
from triflex_sim.viz.style import AGENT_COLOURS, AGENT_RGBA, agent_colour, agent_rgba

pytestmark = pytest.mark.pure


def polygon(n, radius=10.0):
    """The regular polygon of ``n`` vertices on a circle of ``radius`` m, (n, 2)."""
    k = np.arange(n)
    return radius * np.stack([np.cos(2 * np.pi * k / n), np.sin(2 * np.pi * k / n)], axis=1)


def target(n, topology):
    """The Target of the distance law holding the regular polygon on ``topology``."""
    return target_of(laws.build({'law': 'distance', 'agents': n, 'topology': topology,
                                 'vertices': list(polygon(n).ravel()), 'c': 1.0}))


def forming(n, samples=40, seed=1):
    """Positions (sample, agent, 2), m: from a perturbed start onto the polygon, turned."""
    rng = np.random.default_rng(seed)
    start = polygon(n) + rng.normal(0.0, 2.0, (n, 2))
    turn = np.exp(0.3j)
    end = polygon(n) @ np.array([[turn.real, turn.imag], [-turn.imag, turn.real]]) + (5.0, -3.0)
    w = (1.0 - np.exp(-np.linspace(0.0, 6.0, samples)))[:, None, None]
    return start + w * (end - start)


def write_run(path, n, topology, samples=40, headings=False):
    """Write the monitor's CSV of ``n`` agents forming their polygon; return ``path``.

    Rows are written by column name from :attr:`Target.columns` (+ ``psi<j>_deg``).
    """
    goal = target(n, topology)
    columns = goal.columns + (tuple(f'psi{j}_deg' for j in range(1, n + 1)) if headings
                              else ())
    with open(path, 'w', newline='', encoding='utf-8') as fh:
        w = csv.DictWriter(fh, columns)
        w.writeheader()
        for k, p in enumerate(forming(n, samples)):
            row = {'t': 0.1 * k, **formation_metrics_n(p, goal, speed=0.0)}
            for j, (x, y) in enumerate(p, start=1):
                row[f'x{j}'], row[f'y{j}'] = x, y
                if headings:
                    row[f'psi{j}_deg'] = 15.0 * j
            w.writerow(row)
    return path


# -- colours ---------------------------------------------------------------------------------

def test_every_agent_has_its_own_colour_and_the_first_three_keep_theirs():
    assert [agent_rgba(i) for i in (1, 2, 3)] == list(AGENT_RGBA)
    assert [agent_colour(i) for i in (1, 2, 3)] == list(AGENT_COLOURS)
    rgba = [agent_rgba(i) for i in range(1, MAX_AGENTS + 1)]
    assert len(set(rgba)) == MAX_AGENTS
    assert all(len(c) == 4 and all(0.0 <= v <= 1.0 for v in c) for c in rgba)
    hexes = [agent_colour(i) for i in range(4, MAX_AGENTS + 1)]
    assert len(set(hexes)) == len(hexes) and all(h.startswith('#') for h in hexes)
    for i in (4, 10, 19, 60):           # the plots' colour is the markers' colour
        rgb = tuple(int(agent_colour(i)[k:k + 2], 16) / 255 for k in (1, 3, 5))
        assert rgb == pytest.approx(agent_rgba(i)[:3], abs=0.003)
    with pytest.raises(ValueError):
        agent_rgba(0)


# -- the layout, from the columns alone ------------------------------------------------------

def test_the_layout_of_the_papers_columns_is_three_agents_and_the_third_side():
    layout = layout_of(COLUMNS + HEADING_COLUMNS)
    assert (layout.n, layout.topology, layout.paper) == (3, 'chain', True)
    assert layout.errors == ('e1', 'e2') and layout.links == ((1, 2), (2, 3))
    assert layout.angles == ('angle_deg',) and layout.headings
    assert not layout_of(COLUMNS).headings


@pytest.mark.parametrize('n, topology, corners', [
    (6, 'ring', (1, 2, 3, 4, 5, 6)), (5, 'chain', (2, 3, 4)), (3, 'ring', (1, 2, 3)),
    (3, 'chain', (2,)), (2, 'chain', ())])
def test_a_reader_derives_n_and_the_topology_from_the_columns(tmp_path, n, topology, corners):
    path = write_run(tmp_path / 'metrics.csv', n, topology, samples=3)
    layout = layout_of(load_run(str(path)))
    assert (layout.n, layout.topology, layout.paper) == (n, topology, False)
    assert layout.corners == corners
    assert layout.links == target(n, topology).links
    assert layout.errors == tuple(f'e{k}' for k in range(1, len(layout.links) + 1))


def test_columns_of_no_formation_are_refused():
    with pytest.raises(ValueError, match='x1, y1'):
        layout_of(['t', 'x1', 'y1', 'e1'])
    with pytest.raises(ValueError, match='x1, y1'):
        layout_of(['t', 'x1', 'y1', 'x3', 'y3', 'e1'])
    with pytest.raises(ValueError, match='link errors'):
        layout_of(['t', 'x1', 'y1', 'x2', 'y2', 'x3', 'y3', 'x4', 'y4', 'e1', 'e2'])


# -- the picture and the animation ------------------------------------------------------------

def colour_fraction(img, rgba, tol=0.08):
    return np.mean(np.all(np.abs(img[..., :3] - np.array(rgba[:3])) < tol, axis=-1))


@pytest.mark.parametrize('n, topology, headings', [
    (6, 'ring', False), (10, 'chain', True), (2, 'chain', False)])
def test_a_run_of_n_agents_is_drawn_with_every_agents_colour(tmp_path, n, topology, headings):
    import matplotlib.image

    from triflex_sim.viz.plotting import main, plot_run
    path = write_run(tmp_path / 'metrics.csv', n, topology, headings=headings)
    png = plot_run(str(path), str(tmp_path / 'run.png'), title='n agents')
    img = matplotlib.image.imread(png)
    assert img.shape[0] > 500 and img.shape[1] > 900
    for i in range(1, n + 1):
        assert colour_fraction(img, agent_rgba(i), tol=0.03) > 1e-5, i
    assert main([str(path)]) == 0                 # formation.png beside the CSV
    assert (tmp_path / 'formation.png').stat().st_size > 10000


def test_a_run_of_n_agents_becomes_an_animation_of_its_links(tmp_path):
    from PIL import Image

    from triflex_sim.viz.animation import animate_run
    path = write_run(tmp_path / 'metrics.csv', 6, 'ring')
    out = animate_run(str(path), str(tmp_path / 'ring.gif'), frames=5, fps=5)
    with Image.open(out) as im:
        assert im.n_frames == 5
        im.seek(4)
        last = np.asarray(im.convert('RGB')) / 255.0
    green = np.all(np.abs(last - (0.0, 1.0, 0.0)) < 0.1, axis=-1)   # links on target
    assert green.mean() > 1e-3
    for i in range(1, 7):
        assert colour_fraction(last, agent_rgba(i), tol=0.05) > 1e-5, i
