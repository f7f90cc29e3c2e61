"""The control laws (triflex_core.control) against the paper's claims.

Garcia de Marina, Sun, Cao, Anderson, IFAC 2017; equation names are the
paper's labels.  No ROS graph here: pure mathematics.
"""

import math

import numpy as np
import pytest

from triflex_core.control import (FormationGains, MeasurementError, ParameterError,
                                  agent_command, formation_velocity, rotation)
from triflex_core.world import LocalFrame, World

pytestmark = pytest.mark.pure

RNG = np.random.default_rng(20170709)
LAWS = [
    FormationGains(law='flexible'),
    FormationGains(law='biased', mu1=1.0, mu2=-1.0),
    FormationGains(law='biased', mu1=-1.0, mu2=1.0),
    FormationGains(law='biased', mu1=0.3, mu2=0.7),
    FormationGains(law='triangle', c=1.0, theta=math.radians(60.0)),
    FormationGains(law='triangle', c=2.5, theta=math.radians(-135.0)),
]


def _local_commands(positions, frames, gains):
    """Each agent's command from its own measurements in its own frame."""
    world = World(positions, frames, dt=0.01)
    meas = world.measure()
    return [agent_command(i, {j: (r, b) for j, r, b in meas[i]}, gains) for i in (1, 2, 3)], world


def _triangle(d1, d2, theta, z1_angle=0.3, p2=(1.0, -2.0)):
    """Positions with |z1| = d1, |z2| = d2 and angle theta from z1 to z2."""
    p2 = np.asarray(p2, float)
    zh1 = np.array([math.cos(z1_angle), math.sin(z1_angle)])
    zh2 = rotation(theta) @ zh1
    return np.stack([p2 + d1 * zh1, p2, p2 - d2 * zh2])


@pytest.mark.parametrize('gains', LAWS, ids=lambda g: f'{g.law}-{g.c}-{g.mu1}-{g.mu2}')
def test_lemma_local_frames_give_the_same_world_velocity(gains):
    """Lemma after eq. 3flexW: any rotation R_i and translation tau_i of an
    agent's frame gives the same world velocity R_i^T u_i."""
    for _ in range(50):
        p = RNG.uniform(-40.0, 40.0, (3, 2))
        frames = [LocalFrame(float(RNG.uniform(-math.pi, math.pi)),
                             tuple(RNG.uniform(-100, 100, 2))) for _ in range(3)]
        local, world = _local_commands(p, frames, gains)
        ident, _ = _local_commands(p, [LocalFrame()] * 3, gains)
        np.testing.assert_allclose(world.world_velocities(local), np.array(ident), atol=1e-12)
        # and both equal the world-frame evaluation of the same law
        np.testing.assert_allclose(np.array(ident), formation_velocity(p, gains), atol=1e-12)


def test_flexible_law_is_the_gradient_of_the_potential():
    """Eq. udyn1: u_i = -grad_{p_i} sum_k V_k with V_k = (|z_k| - d_k)^2 / 2 (eq. Vkquad);
    checked against central differences (step 1e-6 m, tolerance 1e-6 m/s)."""
    g = FormationGains(law='flexible', d1=7.0, d2=3.0)

    def potential(p):
        return (0.5 * (np.linalg.norm(p[0] - p[1]) - g.d1) ** 2
                + 0.5 * (np.linalg.norm(p[1] - p[2]) - g.d2) ** 2)

    p = RNG.uniform(-10, 10, (3, 2))
    grad = np.zeros_like(p)
    h = 1e-6
    for i in range(3):
        for k in range(2):
            dp = np.zeros_like(p)
            dp[i, k] = h
            grad[i, k] = (potential(p + dp) - potential(p - dp)) / (2 * h)
    np.testing.assert_allclose(formation_velocity(p, g), -grad, atol=1e-6)


def test_every_point_of_Z_is_an_equilibrium_of_the_flexible_law():
    """Eq. noshape: with c = 0 any angle between the links is an equilibrium."""
    g = FormationGains(law='flexible')
    for theta in np.linspace(-3.0, 3.0, 13):
        np.testing.assert_allclose(formation_velocity(_triangle(g.d1, g.d2, theta), g), 0.0,
                                   atol=1e-12)


@pytest.mark.parametrize('c', [0.5, 1.0, 3.0])
def test_Ud_is_an_equilibrium_of_the_biased_law(c):
    """Proposition 1, set U_d (eq. ud): with mu1 = -mu2 = c, e1 = e2 = 0 and
    zh1 = zh2 (collinear, agent 2 between) is a stationary equilibrium."""
    g = FormationGains(law='biased', mu1=c, mu2=-c)
    p = _triangle(g.d1, g.d2, 0.0)
    np.testing.assert_allclose(formation_velocity(p, g), 0.0, atol=1e-12)


@pytest.mark.parametrize('c', [-0.5, -1.0, -3.0])
def test_Uu_is_a_travelling_equilibrium_of_the_biased_law(c):
    """Set U_u: e1 = e2 = -2c/3 with zh1 = -zh2; every agent moves with the
    same velocity (2c/3) zh1, speed 2|c|/3 (docs/paper.md, errata: not 3|c|/2)."""
    g = FormationGains(law='biased', mu1=c, mu2=-c)
    e = -2.0 * c / 3.0
    p = _triangle(g.d1 + e, g.d2 + e, math.pi, z1_angle=-1.1)
    u = formation_velocity(p, g)
    zh1 = (p[0] - p[1]) / np.linalg.norm(p[0] - p[1])
    for i in range(3):
        np.testing.assert_allclose(u[i], (2.0 * c / 3.0) * zh1, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(u[0]), 2.0 * abs(c) / 3.0, rtol=1e-12)
    # agent 2 leads: the motion points from agents 1 and 3 towards agent 2
    assert np.dot(u[1], p[1] - p[0]) > 0 and np.dot(u[1], p[1] - p[2]) > 0


def test_only_Ud_and_Uu_are_equilibria_of_the_biased_law():
    """Proposition (pro: equi): for mu1 = -mu2 = c no other shape is still:
    off U_d and U_u the relative velocities do not vanish."""
    g = FormationGains(law='biased', mu1=1.0, mu2=-1.0)
    for theta in np.linspace(0.2, 3.0, 8):
        u = formation_velocity(_triangle(g.d1, g.d2, theta), g)
        assert np.linalg.norm(u[0] - u[1]) + np.linalg.norm(u[1] - u[2]) > 1e-3


@pytest.mark.parametrize('theta_deg', [-170.0, -90.0, -30.0, 0.0, 45.0, 60.0, 120.0, 175.0])
@pytest.mark.parametrize('c', [0.1, 1.0, 5.0])
def test_U_is_an_equilibrium_of_the_triangle_law(theta_deg, c):
    """Theorem 1, set U: zh2 = W(theta) zh1, |z_k| = d_k is stationary under
    eq. 3flexW3 for every theta in (-pi, pi)."""
    g = FormationGains(law='triangle', c=c, theta=math.radians(theta_deg))
    p = _triangle(g.d1, g.d2, g.theta)
    np.testing.assert_allclose(formation_velocity(p, g), 0.0, atol=1e-12)


def test_triangle_law_at_theta_zero_is_the_biased_law_with_mu1_minus_mu2_equal_c():
    """Section 4: eq. muc is the case theta = 0 of eq. 3flexW3."""
    p = RNG.uniform(-20, 20, (3, 2))
    np.testing.assert_allclose(
        formation_velocity(p, FormationGains(law='triangle', c=0.7, theta=0.0)),
        formation_velocity(p, FormationGains(law='biased', mu1=0.7, mu2=-0.7)), atol=1e-12)


def test_batch_axes_give_the_same_velocities():
    p = RNG.uniform(-20, 20, (4, 5, 3, 2))
    g = LAWS[4]
    batch = formation_velocity(p, g)
    for idx in np.ndindex(4, 5):
        np.testing.assert_allclose(batch[idx], formation_velocity(p[idx], g), atol=0)


def test_coincident_agents_contribute_nothing_on_that_link():
    g = FormationGains(law='triangle', c=1.0)
    p = np.array([[0.0, 0.0], [0.0, 0.0], [5.0, 1.0]])
    u = formation_velocity(p, g)
    assert np.all(np.isfinite(u))
    np.testing.assert_allclose(u[0], 0.0)
    cmd = agent_command(2, {1: (0.0, 1.3), 3: (5.0, 0.2)}, g)
    assert np.all(np.isfinite(cmd))


@pytest.mark.parametrize('bad', [
    {'d1': 0.0}, {'d2': -1.0}, {'d1': math.inf}, {'c': math.nan}, {'mu1': 1e9},
    {'theta': math.pi}, {'theta': -math.pi}, {'law': 'rigid'}, {'c': 'one'},
])
def test_invalid_parameters_are_refused_with_the_reason(bad):
    name = next(iter(bad))
    with pytest.raises(ParameterError, match=name):
        FormationGains(**bad)
    assert issubclass(ParameterError, ValueError)


@pytest.mark.parametrize('agent,meas', [
    (1, {}), (1, {3: (1.0, 0.0)}), (2, {1: (1.0, 0.0)}), (3, {2: (math.nan, 0.0)}),
    (3, {2: (-1.0, 0.0)}), (2, {1: (1.0, math.inf), 3: (1.0, 0.0)}),
])
def test_unusable_measurements_are_refused(agent, meas):
    with pytest.raises(MeasurementError):
        agent_command(agent, meas, FormationGains())
