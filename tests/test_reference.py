"""The distributed run equals the centralised reference model.

Five real nodes in one process over DDS, lockstep, each agent in its own
random rotated and translated frame; the reference (triflex_core.reference)
integrates the same laws in world coordinates with the same Euler step.
Every CSV row (positions written exactly, with repr) must match the
reference's state at that step to 1e-9 m.
"""

import math

import numpy as np
import pytest

from triflex_core import scenario
from triflex_core.reference import simulate

from conftest import SCENARIOS
from test_formation import read_csv

pytestmark = [pytest.mark.graph, pytest.mark.timeout(120)]

CASES = {
    'flexible': ('flexible', {}),
    'biased_Ud': ('fig2_collinear', {}),
    'biased_Uu': ('fig3_travelling', {}),
    'biased_general': ('fig2_collinear', {'mu1': 0.4, 'mu2': 0.7}),
    'triangle': ('fig4_triangle', {}),
    'triangle_-120deg_c3': ('fig4_triangle', {'theta_deg': -120.0, 'c': 3.0}),
    'flexible_range_bias': ('bias_drift', {}),
}


@pytest.mark.parametrize('case', sorted(CASES))
def test_distributed_run_matches_the_reference_step_for_step(formation, tmp_path, case):
    name, agent2 = CASES[case]
    seed = 100 + sorted(CASES).index(case)
    f = formation(name, simulator={'frame_seed': seed}, agent2=agent2,
                  monitor={'output_dir': str(tmp_path), 'max_time': 20.0, 'hold_time': 1e6})
    assert all(abs(math.remainder(fr.angle, 2 * math.pi)) > 1e-3 for fr in f.sim.world.frames)
    s = f.run(timeout_sec=60)
    data = read_csv(s['csv'])
    sc = scenario.load(str(SCENARIOS / f'{name}.yaml'))
    gains = f.agents[1].gains            # agent 2's law, with any override of this case
    assert (gains.law, gains.d1, gains.d2) == (sc.gains.law, sc.gains.d1, sc.gains.d2)
    steps = len(data['t']) - 1
    assert steps == 2000
    ref = simulate(sc.initial_positions, gains, sc.dt, steps, range_bias=sc.range_bias)
    got = np.stack([np.stack([data[f'x{i}'], data[f'y{i}']], axis=1) for i in (1, 2, 3)], axis=1)
    np.testing.assert_allclose(data['t'], np.arange(steps + 1) * sc.dt, rtol=0, atol=1e-12)
    dev = np.max(np.abs(got - ref))
    assert dev < 1e-9, dev


def _noisy_csv(formation, path, seed):
    f = formation('noisy_triangle', simulator={'noise_seed': seed},
                  monitor={'output_dir': str(path), 'max_time': 10.0, 'hold_time': 1e6})
    return open(f.run(timeout_sec=60)['csv'], 'rb').read()


def test_noisy_lockstep_runs_are_reproducible(formation, tmp_path):
    """With noise on and the same seed two runs give identical CSVs (byte
    for byte); another seed gives another run."""
    a = _noisy_csv(formation, tmp_path / 'a', 7)
    b = _noisy_csv(formation, tmp_path / 'b', 7)
    c = _noisy_csv(formation, tmp_path / 'c', 8)
    assert a == b
    assert a != c
