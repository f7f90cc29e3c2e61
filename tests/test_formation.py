"""All five nodes in one process, lockstep, over real DDS on an isolated
domain: the scenarios of Figs. 2-4 of Garcia de Marina, Sun, Cao, Anderson
(IFAC 2017) end where the paper says, with non-identity local frames.

Each scenario is the YAML file scripts/run.sh uses; the monitor writes its
CSV into the test's temporary folder and the final checks read it.
"""

import csv
import math

import numpy as np
import pytest

from triflex_core.metrics import COLUMNS

pytestmark = [pytest.mark.graph, pytest.mark.timeout(120)]


def read_csv(path):
    with open(path, newline='') as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == COLUMNS
    return {name: np.array([float(r[k]) for r in rows[1:]]) for k, name in enumerate(rows[0])}


def positions(data, row):
    return np.array([[data[f'x{i}'][row], data[f'y{i}'][row]] for i in (1, 2, 3)])


def assert_frames_not_identity(sim):
    for f in sim.world.frames:
        assert abs(math.remainder(f.angle, 2 * math.pi)) > 0.05
        assert np.linalg.norm(f.translation) > 0.5


def test_fig2_collinear_stationary_with_agent2_between(formation, tmp_path):
    """Fig. 2 / Proposition 1, set U_d (mu1 = -mu2 = 1): e1 = e2 = 0 within
    1 cm, zh1 = zh2 (inter-angle 0 within 0.1 deg), every agent stopped."""
    f = formation('fig2_collinear', monitor={'output_dir': str(tmp_path)})
    assert_frames_not_identity(f.sim)
    s = f.run(timeout_sec=60)
    assert s['converged'], s
    fin = s['final']
    assert abs(fin['e1']) < 0.01 and abs(fin['e2']) < 0.01
    assert abs(fin['angle_deg']) < 0.1
    assert fin['d3'] == pytest.approx(40.0, abs=0.02)           # d1 + d2 when collinear
    data = read_csv(s['csv'])
    p = positions(data, -1)
    z1, z2 = p[0] - p[1], p[1] - p[2]
    assert np.dot(z1, z2) > 0.999 * np.linalg.norm(z1) * np.linalg.norm(z2)   # agent 2 between
    # stopped: no agent moved more than 1 cm over the last 2 s (200 steps of 0.01 s)
    moved = np.linalg.norm(positions(data, -1) - positions(data, -201), axis=1)
    assert np.all(moved < 0.01), moved


def test_fig3_collinear_travelling_with_agent2_leading(formation, tmp_path):
    """Fig. 3 / Proposition 1, set U_u (mu2 = -mu1 = 1, c = -1): e1 = e2 =
    -2c/3 = 2/3 m, the formation travels at 2|c|/3 = 2/3 m/s (docs/paper.md,
    errata: not 3|c|/2), agents 1 and 3 behind agent 2 (angle 180 deg).
    Bands: 1 cm, 0.01 m/s; angle 0.5 deg (its last mode decays slowly)."""
    f = formation('fig3_travelling',
                  monitor={'output_dir': str(tmp_path), 'tolerance_angle_deg': 0.5})
    assert_frames_not_identity(f.sim)
    s = f.run(timeout_sec=90)
    assert s['converged'], s
    fin = s['final']
    assert fin['e1'] == pytest.approx(2.0 / 3.0, abs=0.01)
    assert fin['e2'] == pytest.approx(2.0 / 3.0, abs=0.01)
    assert fin['speed'] == pytest.approx(2.0 / 3.0, abs=0.01)
    assert abs(abs(fin['angle_deg']) - 180.0) < 0.5
    data = read_csv(s['csv'])
    p_end, p_before = positions(data, -1), positions(data, -101)
    v = (p_end - p_before) / 1.0                                  # over the last 1 s
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 2.0 / 3.0, atol=0.01)
    # agent 2 leads: the motion points from agents 1 and 3 towards agent 2
    assert np.dot(v[1], p_end[1] - p_end[0]) > 0 and np.dot(v[1], p_end[1] - p_end[2]) > 0


def test_fig4_triangle_of_sixty_degrees(formation, tmp_path):
    """Fig. 4 / Theorem 1 (eq. 3flexW3, c = 1, theta = 60 deg): e1 = e2 = 0
    within 1 cm, inter-angle 60 within 0.1 deg, third side
    sqrt(30^2 + 10^2 + 2 30 10 cos 60) = 36.06 m, agents stopped."""
    f = formation('fig4_triangle', monitor={'output_dir': str(tmp_path)})
    assert_frames_not_identity(f.sim)
    s = f.run(timeout_sec=60)
    assert s['converged'], s
    fin = s['final']
    assert abs(fin['e1']) < 0.01 and abs(fin['e2']) < 0.01
    assert fin['angle_deg'] == pytest.approx(60.0, abs=0.1)
    assert fin['d3'] == pytest.approx(math.sqrt(1300.0), abs=0.1)
    assert fin['speed'] < 0.01


def test_noisy_triangle_stays_in_a_band(formation, tmp_path):
    """Range noise sigma_r = 0.1 m and bearing noise 1 deg on every reading
    (noisy_triangle.yaml).  The band, from the linearised error system of
    eq. Je2 at c = 1, theta = 60 deg: e1, e2 low-pass the per-step noise with
    rates 2 -+ cos(theta) = 1.5 and 2.5 /s, each link receiving about three
    range readings' worth (its two ends, and agent 2's other link through
    cos(theta)), so their stationary std is about
    sigma_r sqrt(dt (2 + cos^2 theta) / (2 * 1.5)) = 0.1 sqrt(0.0075) = 9 mm.
    Agent 2's range noise also swings the angle, whose mode decays at only
    0.075 /s: about 0.1 m * dt * sin(theta) / d2 per step over
    sqrt(2 * 0.075 * dt), i.e. 0.13 deg std; bearing noise adds less
    (c sigma_b (1/d1 + 1/d2) sqrt(dt / 0.15) = 0.03 deg).  (A 450 s numpy
    run of the same noise model gives 8 mm and 0.10 deg.)  The run goes to
    t = 150 s and the band is checked over t >= 110 s, where the noise-free
    transient is below 0.04 deg.  Allowed: RMS e < 0.03 m and RMS angle
    error < 0.4 deg (3x the estimates); the mean angle error over the 40 s
    window, whose slow mode (time constant 13 s) averages only ~1.5
    independent stretches, < 0.35 deg (3.5 x 0.13 sqrt(26/40)); and the
    noise must show (RMS e > 1 mm)."""
    f = formation('noisy_triangle', monitor={'output_dir': str(tmp_path), 'max_time': 150.0,
                                             'hold_time': 1e6})
    assert f.sim.world.sensors.noisy
    s = f.run(timeout_sec=90)
    data = read_csv(s['csv'])
    assert data['t'][-1] == pytest.approx(150.0)
    window = data['t'] >= 110.0
    for k in ('e1', 'e2'):
        rms = math.sqrt(np.mean(data[k][window] ** 2))
        assert 0.001 < rms < 0.03, (k, rms)
    err = data['angle_deg'][window] - 60.0
    assert abs(np.mean(err)) < 0.35, np.mean(err)
    assert math.sqrt(np.mean(err ** 2)) < 0.4, math.sqrt(np.mean(err ** 2))


def test_biased_flexible_formation_drifts_to_collinear(formation, tmp_path):
    """Section 3, first remark: the plain flexible formation (eq. 3flex)
    with an unintended range bias (eqs. ukib/ukjb; here agent 2 reads its
    range to agent 1 0.5 m long) does not stay flexible: it drifts to the
    collinear shape with agent 2 between (angle 0 within 1 deg), e1 = -mu/3,
    e2 = +mu/3, travelling at mu/3 (closed form, tests/test_analysis.py),
    after about 74 m s / mu = 150 s."""
    mu = 0.5
    f = formation('bias_drift', simulator={'range_bias': [0.0, mu, 0.0, 0.0]},
                  monitor={'output_dir': str(tmp_path), 'expect_e1': -mu / 3, 'expect_e2': mu / 3,
                           'expect_speed': mu / 3})
    s = f.run(timeout_sec=90)
    assert s['converged'], s
    fin = s['final']
    assert abs(fin['angle_deg']) < 1.0
    assert fin['e1'] == pytest.approx(-mu / 3, abs=0.005)
    assert fin['e2'] == pytest.approx(mu / 3, abs=0.005)
    assert fin['speed'] == pytest.approx(mu / 3, abs=0.005)
    data = read_csv(s['csv'])
    assert abs(data['angle_deg'][0]) > 45.0          # it started far from collinear
    assert 100.0 < s['settling_time'] < 250.0
