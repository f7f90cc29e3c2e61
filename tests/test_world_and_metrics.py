"""The simulator's world model and the monitor's metrics (pure, no ROS)."""

import math

import numpy as np
import pytest

from triflex_core.metrics import (ConvergenceTracker, formation_metrics, inter_angle_deg,
                                  third_side)
from triflex_core.world import LINKS, LocalFrame, SensorModel, World, WorldError, random_frames

pytestmark = pytest.mark.pure

P = np.array([[-20.0, 10.0], [0.0, 0.0], [5.0, 12.0]])


def test_measurements_are_range_and_bearing_in_the_measuring_agents_frame():
    """y = R_i p + tau_i (Lemma after eq. 3flexW): the neighbour's relative
    position in agent i's frame is R_i (p_j - p_i); tau_i cancels."""
    frames = random_frames(5)
    world = World(P, frames, dt=0.01)
    for i, meas in world.measure().items():
        f = frames[i - 1]
        for j, rng, bearing in meas:
            rel = f.point_to_local(P[j - 1]) - f.point_to_local(P[i - 1])
            np.testing.assert_allclose(rng, np.linalg.norm(P[j - 1] - P[i - 1]), rtol=1e-14)
            np.testing.assert_allclose([rng * math.cos(bearing), rng * math.sin(bearing)], rel,
                                       atol=1e-12)


def test_random_frames_are_seeded_and_not_the_identity():
    a, b = random_frames(3), random_frames(3)
    assert a == b
    assert all(abs(f.angle) > 1e-3 and np.linalg.norm(f.translation) > 1e-3 for f in a)
    assert random_frames(4) != a


def test_a_step_moves_each_agent_by_dt_times_its_command_rotated_to_the_world():
    """p_i' = R_i^T u_i, explicit Euler."""
    frames = [LocalFrame(math.radians(90.0)), LocalFrame(0.0), LocalFrame(math.pi)]
    world = World(P, frames, dt=0.5)
    world.step([(1.0, 0.0), (0.0, 2.0), (1.0, 1.0)])
    moved = 0.5 * np.array([[0.0, -1.0], [0.0, 2.0], [-1.0, -1.0]])
    np.testing.assert_allclose(world.positions, P + moved, atol=1e-15)


def test_range_bias_is_added_per_measuring_agent_and_link():
    """Eqs. ukib/ukjb: agent i reads |z_k| + mu_k while its neighbour reads |z_k|."""
    bias = (0.0, 0.5, 0.0, -0.25)
    world = World(P, [LocalFrame()] * 3, dt=0.01, sensors=SensorModel(range_bias=bias))
    truth = World(P, [LocalFrame()] * 3, dt=0.01).measure()
    got = world.measure()
    for link, (i, j) in enumerate(LINKS):
        (jj, r, b), = [m for m in got[i] if m[0] == j]
        (_, r0, b0), = [m for m in truth[i] if m[0] == j]
        assert r == pytest.approx(r0 + bias[link], abs=1e-12) and b == b0


def test_noise_is_seeded_and_has_the_requested_spread():
    def draws(seed):
        w = World(P, [LocalFrame()] * 3, dt=0.01,
                  sensors=SensorModel(range_noise_std=0.2, bearing_noise_std=0.01, seed=seed))
        return np.array([[m[1:] for meas in w.measure().values() for m in meas]
                         for _ in range(2000)])
    a, b, c = draws(1), draws(1), draws(2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    r_true = np.array([np.linalg.norm(P[j - 1] - P[i - 1]) for i, j in LINKS])
    # 8000 draws: the sample std is within 5 % of 0.2 m with overwhelming probability
    assert np.std(a[:, :, 0] - r_true) == pytest.approx(0.2, rel=0.05)


@pytest.mark.parametrize('kwargs', [
    {'positions': [0.0] * 5}, {'positions': [math.nan] * 6}, {'dt': 0.0}, {'dt': -1.0},
])
def test_bad_world_parameters_are_refused(kwargs):
    args = dict(positions=P, frames=[LocalFrame()] * 3, dt=0.01)
    args.update(kwargs)
    with pytest.raises(WorldError):
        World(**args)
    with pytest.raises(WorldError):
        SensorModel(range_noise_std=-1.0)
    with pytest.raises(WorldError):       # three agents on a chain measure four pairs
        World(P, [LocalFrame()] * 3, 0.01, sensors=SensorModel(range_bias=(0.0, 0.0)))


def test_inter_angle_is_signed_from_z1_to_z2():
    assert inter_angle_deg((1.0, 0.0), (0.0, 1.0)) == pytest.approx(90.0)
    assert inter_angle_deg((1.0, 0.0), (0.0, -1.0)) == pytest.approx(-90.0)
    assert inter_angle_deg((1.0, 0.0), (-1.0, 0.0)) == pytest.approx(180.0)


def test_metrics_of_the_triangle_of_fig4():
    """d3^2 = d1^2 + d2^2 + 2 d1 d2 cos(theta) (footnote to eq. edynmW)."""
    th = math.radians(60.0)
    zh1 = np.array([1.0, 0.0])
    zh2 = np.array([math.cos(th), math.sin(th)])
    p = np.stack([30.0 * zh1, [0.0, 0.0], -10.0 * zh2])
    d3 = third_side(30.0, 10.0, 60.0)
    assert d3 == pytest.approx(math.sqrt(900 + 100 + 300))
    m = formation_metrics(p, 30.0, 10.0, d3)
    assert m['e1'] == pytest.approx(0.0, abs=1e-12) and m['e2'] == pytest.approx(0.0, abs=1e-12)
    assert m['angle_deg'] == pytest.approx(60.0) and m['e3'] == pytest.approx(0.0, abs=1e-12)
    assert third_side(30.0, 10.0, 0.0) == pytest.approx(40.0)
    assert third_side(30.0, 10.0, 180.0) == pytest.approx(20.0)


def test_convergence_tracker_needs_the_band_held():
    tr = ConvergenceTracker({'e1': 0.1, 'angle_deg': 1.0}, {'e1': 0.0}, hold=1.0)
    assert not tr.update(0.0, {'e1': 0.5, 'angle_deg': 10.0})
    assert not tr.update(0.5, {'e1': 0.05, 'angle_deg': 10.0})
    assert not tr.update(1.0, {'e1': 0.05, 'angle_deg': 12.0})   # angle moved: restart the stretch
    assert not tr.update(1.5, {'e1': 0.05, 'angle_deg': 12.2})
    assert tr.update(2.0, {'e1': 0.02, 'angle_deg': 12.3})
    assert tr.in_band_since == 0.5 and tr.settled_since == 1.0
    assert not tr.update(2.5, {'e1': 0.2, 'angle_deg': 12.3})    # left the band
    # angles are compared modulo 360: 179.9 and -179.9 are 0.2 deg apart
    tr = ConvergenceTracker({'angle_deg': 0.5}, {'angle_deg': 180.0}, hold=0.0)
    assert tr.update(0.0, {'angle_deg': -179.9})
