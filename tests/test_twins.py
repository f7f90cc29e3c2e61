"""Twins held equal: where a fast second implementation is kept, a test per case.

The law of eqs. 3flex, 3flexmu and 3flexW3 exists three times, each where the benchmark
showed it matters (docs/performance.md): the scalar form an agent runs on each message
(:func:`agent_command`: NumPy's per-call cost dominates on 2-vectors), the vectorised
world-frame form (:func:`formation_velocity`, the reference and the analysis), and the
in-place batch kernel (about 7x faster per formation than stacking formation_velocity).
The metrics exist twice (the monitor's scalar :func:`formation_metrics`, the vectorised
:func:`batch_metrics`).  Pure NumPy, no ROS graph.
"""

import math

import numpy as np
import pytest

from triflex_core.control import FormationGains, agent_command, formation_velocity, wrap_angle
from triflex_core.laws import PAPER_LAWS, REGISTRY, ShapeError, build
from triflex_core.studies.analysis import random_initial_positions
from triflex_core.metrics import batch_metrics, formation_metrics, wrap_deg
from triflex_core.reference import integrate_batch
from triflex_core.world import SensorModel, World, random_frames

pytestmark = pytest.mark.pure

LAWS = {
    'flexible': FormationGains(law='flexible'),
    'biased': FormationGains(law='biased', mu1=0.3, mu2=-0.7),
    'biased-zero': FormationGains(law='biased'),
    'triangle': FormationGains(law='triangle', c=2.0, theta=math.radians(120.0)),
    'triangle-c0': FormationGains(law='triangle', c=0.0, theta=math.radians(45.0)),
}
BIASES = {'none': None, 'equal': (0.2, 0.2, 0.2, 0.2), 'per-link': (0.1, 0.2, -0.3, 0.05)}
CASES = [(law, bias) for law in sorted(LAWS) for bias in sorted(BIASES)]


@pytest.mark.parametrize('law,bias', CASES)
def test_each_agents_scalar_law_in_its_own_frame_equals_the_world_law(law, bias):
    """Every agent evaluating agent_command on its own (biased) sensor readings in its own
    rotated and translated frame gives, rotated back, formation_velocity with the same
    range biases: 1e-12 m/s over 40 random formations."""
    gains, b = LAWS[law], BIASES[bias]
    sensors = SensorModel(range_bias=b or (0.0,) * 4)
    for k, p in enumerate(random_initial_positions(40, 40.0, seed=7)):
        world = World(p, random_frames(k), 0.01, sensors)
        meas = world.measure()
        local = [agent_command(i, {j: (r, br) for j, r, br in meas[i]}, gains) for i in (1, 2, 3)]
        np.testing.assert_allclose(world.world_velocities(local), formation_velocity(p, gains, b),
                                   rtol=0, atol=1e-12)


@pytest.mark.parametrize('law,bias', CASES)
def test_batch_kernel_step_equals_the_world_law(law, bias):
    """One step of the batch kernel equals p + dt formation_velocity(p) to 1e-12 m,
    a formation with two coincident agents included."""
    gains, b = LAWS[law], BIASES[bias]
    p0 = random_initial_positions(40, 40.0, seed=11)
    p0[0, 2] = p0[0, 1]                      # agents 2 and 3 coincide
    one = integrate_batch(p0, gains, 0.01, 1, range_bias=b).final
    np.testing.assert_allclose(one, p0 + 0.01 * formation_velocity(p0, gains, b),
                               rtol=0, atol=1e-12)


def test_scalar_and_batch_metrics_agree():
    p = random_initial_positions(200, 40.0, seed=13)
    e1, e2, ang = batch_metrics(p, 30.0, 10.0)
    for k in range(p.shape[0]):
        m = formation_metrics(p[k].tolist(), 30.0, 10.0)
        assert m['e1'] == pytest.approx(e1[k], abs=1e-12)
        assert m['e2'] == pytest.approx(e2[k], abs=1e-12)
        assert m['angle_deg'] == pytest.approx(ang[k], abs=1e-12)


def test_one_angle_wrap_for_scalars_and_arrays():
    """(-half_turn, half_turn], the convention of atan2: +180 stays, -180 becomes +180;
    a value in range comes back exactly (bearings are not perturbed by the wrap)."""
    for a, want in [(180.0, 180.0), (-180.0, 180.0), (190.0, -170.0), (-190.0, 170.0),
                    (540.0, 180.0), (-0.0, -0.0), (359.0, -1.0), (0.1, 0.1)]:
        assert wrap_deg(a) == pytest.approx(want, abs=1e-12), a
    assert wrap_angle(0.1) == 0.1 and wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2, abs=1e-15)
    a = np.array([180.0, -180.0, 190.0, -190.0, 540.0, 359.0, 0.1])
    np.testing.assert_allclose(wrap_deg(a), [180.0, 180.0, -170.0, 170.0, 180.0, -1.0, 0.1],
                               atol=1e-12)
    assert wrap_deg(a)[-1] == 0.1                                    # exact in range
    x = np.random.default_rng(3).uniform(-1000.0, 1000.0, 500)
    w = wrap_deg(x)
    assert np.all((w > -180.0) & (w <= 180.0))
    np.testing.assert_allclose(np.cos(np.radians(w)), np.cos(np.radians(x)), atol=1e-9)
    np.testing.assert_allclose([wrap_deg(float(v)) for v in x], w, atol=1e-9)


def _registry_case(name):
    """Return parameter values of law ``name`` of the registry: a formation it runs."""
    from triflex_core.studies.shapes import random_nonconvex_polygon
    rng = np.random.default_rng(sorted(REGISTRY).index(name))
    base = dict(d1=30.0, d2=10.0, c=1.5, mu1=0.3, mu2=-0.7, theta_deg=120.0, shape_gain=1.0,
                scale_gain=0.3, agents=3, topology='chain', law=name)
    if name in PAPER_LAWS:
        return base
    vertices = random_nonconvex_polygon(6, rng).reshape(-1).tolist()
    base.update(agents=6, topology='ring', vertices=vertices)
    if name == 'scale_free':
        base['d1'] = float(np.hypot(vertices[0] - vertices[2], vertices[1] - vertices[3]))
    return base


@pytest.mark.parametrize('name', sorted(REGISTRY))
@pytest.mark.parametrize('bias', ['none', 'per-pair'])
def test_every_registered_law_is_the_same_law_in_each_frame_and_in_the_world(name, bias):
    """The registry's twin test, one per law: each agent's scalar form on its own (biased)
    readings in its own random frame, rotated back, equals the law's world-frame batch form
    with the same biases, to 1e-11 m/s over 30 random formations (a ten-agent chain for
    ``distance`` besides its six-agent ring).  A law added to the registry is tested here."""
    values = _registry_case(name)
    chains = [values] + ([dict(values, agents=10, topology='chain',
                               vertices=np.random.default_rng(5).uniform(-30, 30, 20).tolist())]
                         if name == 'distance' else [])
    for k, vals in enumerate(chains):
        law = build(vals)
        graph = law.graph
        rng = np.random.default_rng(k)
        b = (None if bias == 'none'
             else rng.uniform(-0.3, 0.3, len(graph.measured_pairs)).tolist())
        sensors = SensorModel(range_bias=b or (0.0,) * len(graph.measured_pairs))
        try:
            centre = law.shape()
        except ShapeError:                      # flexible, biased: a free angle
            centre = np.zeros((graph.n, 2))
        for trial in range(30):
            p = centre + rng.normal(0.0, 10.0, (graph.n, 2))
            world = World(p, random_frames(trial, n=graph.n), 0.01, sensors, graph=graph)
            meas = world.measure()
            local = [law.agent_velocity(j, {i: (r, br) for i, r, br in meas[j]})
                     for j in graph.agents]
            np.testing.assert_allclose(world.world_velocities(local), law.velocity(p, b),
                                       rtol=0, atol=1e-11)
