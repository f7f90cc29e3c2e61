"""The paper's stability analysis as code (triflex_core.studies.analysis), checked
against its closed forms, against numerical linearisations, and against
the errata listed in docs/paper.md.  Pure NumPy: no ROS graph."""

import math

import numpy as np
import pytest

from triflex_core.control import FormationGains, formation_velocity
from triflex_core.studies import analysis as an
from triflex_core.metrics import batch_metrics
from triflex_core.reference import integrate_batch, simulate

pytestmark = pytest.mark.pure

D = [(30.0, 10.0), (10.0, 10.0), (5.0, 40.0)]


@pytest.mark.parametrize('d1,d2', D)
@pytest.mark.parametrize('c', [-2.0, -0.3, 0.1, 1.0, 4.0])
def test_characteristic_polynomial_of_Je_is_eq_Pl(d1, d2, c):
    """Eq. Pl: det(l I - J_e) = (l + 1)(l + 3)(l + 2ca), a = (d1 + d2)/(d1 d2);
    coefficients to 1e-12 (exact arithmetic up to rounding)."""
    np.testing.assert_allclose(np.poly(an.jacobian_Ud(d1, d2, c)), an.charpoly_Ud(d1, d2, c),
                               atol=1e-12)
    a = (d1 + d2) / (d1 * d2)
    np.testing.assert_allclose(an.charpoly_Ud(d1, d2, c),
                               np.polymul(np.polymul([1, 1], [1, 3]), [1, 2 * c * a]), atol=1e-12)


@pytest.mark.parametrize('d1,d2', D)
@pytest.mark.parametrize('theta_deg', [-170.0, -120.0, -60.0, -15.0, 10.0, 45.0, 60.0, 90.0,
                                       150.0, 170.0])
@pytest.mark.parametrize('c', [0.1, 1.0, 5.0])
def test_Je2_equals_the_numerical_jacobian_away_from_collinear(d1, d2, theta_deg, c):
    """Eq. Je2 (with eqs. a1-a3) against the Jacobian of the error dynamics
    computed by central differences (h = 1e-6 m) from the position dynamics
    of eq. 3flexW3, for |theta| >= 10 deg: entries to 1e-6 1/s.  Its
    eigenvalues are also the shape eigenvalues of the 6 x 6 position
    linearisation (to 1e-6 1/s)."""
    g = FormationGains(d1=d1, d2=d2, law='triangle', c=c, theta=math.radians(theta_deg))
    je2 = an.jacobian_triangle(d1, d2, c, g.theta)
    np.testing.assert_allclose(an.numerical_error_jacobian(g), je2, atol=1e-6)
    eq = [e for e in an.equilibria(d1, d2, c, g.theta) if e.name == 'U'][0]
    np.testing.assert_allclose(eq.velocity, 0.0, atol=1e-12)
    shape = an.shape_eigenvalues(an.position_jacobian(eq.positions, g))
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(je2)), shape, atol=1e-6)


@pytest.mark.parametrize('c', [0.25, 1.0, 3.0])
def test_erratum_angle_decays_at_ca_near_the_collinear_set(c):
    """Erratum (docs/paper.md, errata): J_e of eq. Je has the eigenvalue -2ca, but that is
    the decay rate of the quadratic quantity e3 - e1 - e2; the angle (and the
    positions) decay at ca.  The position linearisation at U_d has shape
    eigenvalues -1, -3, -ca (to 1e-6), and a reference run from a 2 deg
    angle decays at ca (fitted over 5 time constants, to 2 %)."""
    d1, d2 = 30.0, 10.0
    ca = c * (d1 + d2) / (d1 * d2)
    eig = sorted(np.linalg.eigvals(an.jacobian_Ud(d1, d2, c)).real)
    assert eig == pytest.approx([-3, -1, -2 * ca])
    ud = an.equilibria(d1, d2, c, 0.5)[0]
    assert ud.name == 'U_d'
    np.testing.assert_allclose(ud.velocity, 0.0, atol=1e-12)
    shape = an.shape_eigenvalues(an.position_jacobian(ud.positions, ud.gains)).real
    np.testing.assert_allclose(shape, [-3.0, -1.0, -ca], atol=1e-6)
    th = math.radians(2.0)
    p0 = np.array([[d1 * math.cos(th), d1 * math.sin(th)], [0.0, 0.0], [-d2, 0.0]])
    dt = 0.01
    steps = int(5.0 / ca / dt)
    traj = simulate(p0, ud.gains, dt, steps)
    _, _, ang = batch_metrics(traj, d1, d2)
    t = np.arange(steps + 1) * dt
    late = t > 1.0 / ca          # after the fast modes (rates 1 and 3) are gone
    rate = -np.polyfit(t[late], np.log(np.abs(ang[late])), 1)[0]
    assert rate == pytest.approx(ca, rel=0.02)


@pytest.mark.parametrize('c', [-3.0, -1.0, -0.2, 0.5, 2.0])
def test_erratum_travelling_speed_is_two_thirds_of_c(c):
    """Erratum (docs/paper.md, errata): at U_u every agent moves at 2|c|/3 (the remark after
    Proposition 1 says 3|c|/2); e1 = e2 = -2c/3."""
    uu = [e for e in an.equilibria(30.0, 10.0, c, 1.0) if e.name == 'U_u'][0]
    speeds = np.linalg.norm(uu.velocity, axis=1)
    np.testing.assert_allclose(speeds, 2 * abs(c) / 3, rtol=1e-12)
    assert not np.allclose(speeds, 3 * abs(c) / 2)
    np.testing.assert_allclose(uu.velocity - uu.velocity[0], 0.0, atol=1e-12)


@pytest.mark.parametrize('c', [-2.0, -1.0, -0.3, 0.3, 1.0])
def test_U_u_is_stable_for_negative_c_with_the_rate_found_numerically(c):
    """Proposition 1: U_u is stable for c < 0, unstable for c > 0.  The
    slow shape eigenvalue is (c/3)(1/|z1| + 1/|z2|) (found by triflex; the
    paper gives no closed form) to 1e-6; the other two are -1 and -3."""
    uu = [e for e in an.equilibria(30.0, 10.0, c, 1.0) if e.name == 'U_u'][0]
    shape = an.shape_eigenvalues(an.position_jacobian(uu.positions, uu.gains)).real
    l1, l2 = 30.0 - 2 * c / 3, 10.0 - 2 * c / 3
    np.testing.assert_allclose(sorted(shape), sorted([-3.0, -1.0, c / 3 * (1 / l1 + 1 / l2)]),
                               atol=1e-6)


def test_notes_on_theorem_1_the_rate_stays_below_one_and_vanishes_near_180():
    """docs/paper.md, errata: J_e of eq. Je2 stays Hurwitz for gains far above 'small';
    the slowest rate never exceeds 1 1/s and tends to 1 as c grows, and
    tends to 0 as theta approaches +-180 deg."""
    cs = np.geomspace(0.01, 1000.0, 61)
    thetas = np.linspace(-178.0, 178.0, 90)
    rates = an.stability_map(30.0, 10.0, cs, thetas)
    assert (rates > 0).all()
    assert rates.max() < 1.0
    assert an.slowest_rate(30.0, 10.0, 1e5, math.radians(60.0)) == pytest.approx(1.0, abs=0.01)
    near = [an.slowest_rate(30.0, 10.0, 1.0, math.radians(th)) for th in (170.0, 178.0, 179.9)]
    assert near[0] > near[1] > near[2] and near[2] < 1e-3


def test_batch_integrator_matches_the_single_formation_reference():
    """integrate_batch advances all samples in one NumPy step each; every
    sample must follow simulate() to rounding (NumPy's vectorised kernels
    may round a batch differently in the last bit): 1e-12 m after 500 steps."""
    g = FormationGains(law='triangle', c=1.5, theta=math.radians(-40.0))
    p0 = an.random_initial_positions(16, 40.0, seed=3)
    res = integrate_batch(p0, g, 0.01, 500)
    for i in range(16):
        np.testing.assert_allclose(res.final[i], simulate(p0[i], g, 0.01, 500)[-1],
                                   rtol=0, atol=1e-12)


@pytest.mark.parametrize('gains, bias', [
    (FormationGains(law='flexible'), None),
    (FormationGains(law='flexible'), (0.1, 0.0, 0.0, 0.0)),
    (FormationGains(law='biased', mu1=0.3, mu2=-0.7), (0.1, 0.2, -0.3, 0.05)),
    (FormationGains(law='triangle', c=2.0, theta=math.radians(120.0)), (0.0, 0.05, 0.05, 0.0)),
])
def test_batch_kernel_equals_the_law_for_every_controller_and_bias(gains, bias):
    """The batch integrator's in-place kernel is a separate implementation of
    eqs. 3flex/3flexmu/3flexW3 with the biases of eqs. ukib/ukjb; one step
    must equal p + dt formation_velocity(p) to 1e-12 m, a coincident pair
    (zero link) included, and 300 steps must follow simulate() to 1e-11 m."""
    p0 = an.random_initial_positions(40, 40.0, seed=5)
    p0[0, 1] = p0[0, 0]                      # agents 1 and 2 coincide
    one = integrate_batch(p0, gains, 0.01, 1, range_bias=bias).final
    np.testing.assert_allclose(one, p0 + 0.01 * formation_velocity(p0, gains, bias),
                               rtol=0, atol=1e-12)
    res = integrate_batch(p0, gains, 0.01, 300, range_bias=bias)
    for i in range(1, 40):
        ref = simulate(p0[i], gains, 0.01, 300, range_bias=bias)[-1]
        np.testing.assert_allclose(res.final[i], ref, rtol=0, atol=1e-11)


def test_basin_of_the_triangle_law_and_its_end_states():
    """Fig. 4's law from 200 random starts (each agent uniform in a 100 m
    square): at least 90 % reach the 60 deg triangle within 1 cm and 0.1 deg
    by t = 300 s; every label is counted, and the times are ordered."""
    g = an.paper_settings()[2][1]
    r = an.basin_study(g, (0.0, 0.0, 60.0, 0.0), n=200, seed=1, t_end=300.0, dt=0.02)
    assert r['fraction'] >= 0.9, r
    assert sum(r['end_states'].values()) == 200
    assert 0 < r['median_time'] <= r['p95_time'] <= 300.0


def test_bias_drift_time_scales_as_one_over_the_bias():
    """Section 3: a plain flexible formation with a small range bias on one
    agent drifts to a collinear shape.  The time to collinear (1 deg) from
    the scenarios' start scales as 1/|bias|: log-log slope -1 +- 0.05."""
    biases = [0.05, 0.1, 0.2, 0.4]
    p0 = np.array([[-20.0, 10.0], [0.0, 0.0], [5.0, 12.0]])
    times, angle = an.bias_drift_times(biases, p0)
    assert np.all(np.isfinite(times))
    assert np.all(np.abs(angle) < 1.0)        # positive bias: agent 2 ends between
    slope = np.polyfit(np.log(biases), np.log(times), 1)[0]
    assert slope == pytest.approx(-1.0, abs=0.05)
    times_neg, angle_neg = an.bias_drift_times([-0.2], p0)
    assert abs(abs(angle_neg[0]) - 180.0) < 1.0   # negative bias: agents 1 and 3 on one side


def test_biased_flexible_formation_travels_at_a_third_of_the_bias():
    """The collinear end state of the flexible law with bias mu on agent 2's
    reading of link 1: e1 = -mu/3, e2 = +mu/3, every agent moving at (mu/3) zh1
    (solve -e1 = e2 = e1 + mu - e2 for equal velocities along zh1 = zh2)."""
    mu = 0.3
    g = FormationGains(law='flexible')
    p = np.array([[30.0 - mu / 3, 0.0], [0.0, 0.0], [-10.0 - mu / 3, 0.0]])
    u = formation_velocity(p, g, (0.0, mu, 0.0, 0.0))
    np.testing.assert_allclose(u, np.tile([[mu / 3, 0.0]], (3, 1)), atol=1e-12)   # (mu/3) zh1


def test_cli_report_and_map(tmp_path, capsys):
    from tools import analysis_cli as cli          # the command line, outside the package
    assert cli.main(['--c', '1', '--theta', '60']) == 0
    out = capsys.readouterr().out
    assert 'eq. Je2' in out and 'U_d' in out and 'U_u' in out and '-2.5' in out
    csv_path, png = tmp_path / 'm.csv', tmp_path / 'm.png'
    assert cli.main(['map', '--nc', '5', '--ntheta', '7', '--csv', str(csv_path),
                     '--png', str(png)]) == 0
    assert len(csv_path.read_text().splitlines()) == 1 + 35 and png.stat().st_size > 10000
    assert cli.main(['--theta', '180']) == 2
