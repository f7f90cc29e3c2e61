"""Speed limits and unicycles in the batch studies (triflex_core.studies.limits), pure NumPy.

The batch kernel is held equal to the scalar functions of triflex_core.kinematics (the
ones the agents and the simulator run) composed with the world law formation_velocity; the
closed forms of the travelling mode under a speed limit (docs/limits.md) are checked on the
law and on runs; the studies run on a few samples (the 1000-start study is
``scripts/reproduce.sh``'s, never the suite's).
"""

import math

import numpy as np
import pytest

from triflex_core import kinematics as kin
from triflex_core.control import FormationGains, formation_velocity
from triflex_core.studies import limits as lim
from triflex_core.studies.analysis import random_initial_positions
from triflex_core.metrics import batch_metrics, wrap_deg
from triflex_core.reference import integrate_batch, simulate_robots
from triflex_core.world import RobotModel

pytestmark = pytest.mark.pure

FIG4 = FormationGains(law='triangle', c=1.0, theta=math.radians(60.0))
FIG3 = FormationGains(law='biased', mu1=-1.0, mu2=1.0)
LAWS = {'fig4': FIG4, 'fig3': FIG3, 'flexible': FormationGains(law='flexible'),
        'triangle-120': FormationGains(law='triangle', c=2.0, theta=math.radians(-120.0))}


def scalar_holonomic_step(p, gains, dt, vmax):
    """One step of points, agent by agent, with kinematics' scalar saturation."""
    u = formation_velocity(p, gains)
    out = p.copy()
    for i in range(3):
        ux, uy = kin.saturate_velocity_scalar(float(u[i, 0]), float(u[i, 1]), vmax)
        out[i] += dt * np.array([ux, uy])
    return out


def scalar_unicycle_step(axle, psi, gains, dt, robot):
    """One step of unicycles, agent by agent: the law on the controlled points (or the
    axle centres), the body-frame command, kinematics' scalar map, saturation and
    Euler step."""
    q = kin.controlled_point(axle, psi, robot.lookahead)
    u = formation_velocity(axle if robot.sensing == 'axle' else q, gains)
    new_a, new_psi = axle.copy(), psi.copy()
    for i in range(3):
        c, s = math.cos(psi[i]), math.sin(psi[i])
        ux, uy = c * u[i, 0] + s * u[i, 1], -s * u[i, 0] + c * u[i, 1]   # body frame
        v, w = kin.unicycle_command_scalar(ux, uy, robot.lookahead)
        v, w = kin.saturate_twist_scalar(v, w, robot.max_speed, robot.max_turn_rate)
        new_a[i], new_psi[i] = kin.unicycle_step(axle[i], psi[i], v, w, dt)
    return new_a, new_psi


@pytest.mark.parametrize('law', sorted(LAWS))
@pytest.mark.parametrize('vmax', [0.0, 0.1, 1.0, 5.0])
def test_saturated_batch_step_equals_the_scalar_saturation(law, vmax):
    """One step of the holonomic batch kernel with max_speed equals each agent's
    saturate_velocity_scalar of the world law, to 1e-12 m (a coincident pair included)."""
    gains = LAWS[law]
    p0 = random_initial_positions(30, 40.0, seed=21)
    p0[0, 1] = p0[0, 0]
    got = lim.integrate_limited(p0, gains, 0.01, 1, lim.Robot(max_speed=vmax)).final
    for k in range(p0.shape[0]):
        np.testing.assert_allclose(got[k], scalar_holonomic_step(p0[k], gains, 0.01, vmax),
                                   rtol=0, atol=1e-12)


ROBOTS = [lim.Robot(model='unicycle', lookahead=0.5),
          lim.Robot(model='unicycle', lookahead=0.05, max_speed=0.5),
          lim.Robot(model='unicycle', lookahead=0.2, max_turn_rate=1.0),
          lim.Robot(model='unicycle', lookahead=0.2, max_speed=1.0, max_turn_rate=2.0),
          lim.Robot(model='unicycle', lookahead=0.3, sensing='axle', max_speed=0.7)]


@pytest.mark.parametrize('robot', ROBOTS, ids=lambda r: r.label())
@pytest.mark.parametrize('law', ['fig4', 'fig3'])
def test_unicycle_batch_steps_equal_the_scalar_kinematics(robot, law):
    """The unicycle batch kernel against the scalar unicycle of kinematics.py (body-frame
    command, v = u_x, omega = u_y / l, one saturation factor, Euler step): axle centres,
    headings and controlled points equal to 1e-12 after one step and 1e-9 after 100."""
    gains = LAWS[law]
    n = 8
    q0 = random_initial_positions(n, 30.0, seed=23)
    psi0 = lim.random_headings(n, seed=24)
    kernel = lim._LimitedKernel(q0, gains, 0.01, robot, psi0)
    axle = kin.axle_centre(q0, psi0, robot.lookahead)
    np.testing.assert_allclose(kernel.axles(), axle, rtol=0, atol=1e-12)
    psi = psi0.copy()
    for k in range(1, 101):
        kernel.step()
        for i in range(n):
            axle[i], psi[i] = scalar_unicycle_step(axle[i], psi[i], gains, 0.01, robot)
        if k in (1, 100):
            tol = 1e-12 if k == 1 else 1e-9
            np.testing.assert_allclose(kernel.axles(), axle, rtol=0, atol=tol)
            np.testing.assert_allclose(kernel.headings(), psi, rtol=0, atol=tol)
            np.testing.assert_allclose(kernel.positions(),
                                       kin.controlled_point(axle, psi, robot.lookahead),
                                       rtol=0, atol=tol)


@pytest.mark.parametrize('robot', [lim.Robot(max_speed=0.3)] + ROBOTS, ids=lambda r: r.label())
def test_batch_follows_the_centralised_robot_reference(robot):
    """The batch kernel against reference.simulate_robots (the model the distributed run is
    held to), 300 steps of Fig. 4's law from 4 starts: controlled points and headings to
    1e-9."""
    q0 = random_initial_positions(4, 30.0, seed=31)
    psi0 = lim.random_headings(4, seed=32)
    model = RobotModel(kind=robot.model, lookahead=robot.lookahead or 0.2,
                       max_speed=robot.max_speed, max_turn_rate=robot.max_turn_rate)
    kernel = lim._LimitedKernel(q0, FIG4, 0.01, robot, psi0 if robot.unicycle else None)
    for _ in range(300):
        kernel.step()
    for i in range(4):
        pts, psi = simulate_robots(q0[i], FIG4, 0.01, 300, [model] * 3, psi0[i],
                                   sense='axle' if robot.sensing == 'axle' else 'controlled')
        np.testing.assert_allclose(kernel.positions()[i], pts[-1], rtol=0, atol=1e-9)
        if robot.unicycle:
            np.testing.assert_allclose(kernel.headings()[i], psi[-1], rtol=0, atol=1e-9)


def test_no_limit_is_the_reference_batch_integrator():
    """Robot() with no limit runs the reference kernel itself: bit for bit."""
    p0 = random_initial_positions(20, 40.0, seed=25)
    a = lim.integrate_limited(p0, FIG4, 0.01, 200, lim.Robot()).final
    b = integrate_batch(p0, FIG4, 0.01, 200).final
    assert np.array_equal(a, b)


def test_no_step_exceeds_the_limits():
    """Every step of a limited run: |delta p| <= vmax dt for points; for unicycles the
    axle moves at most vmax dt and turns at most wmax dt."""
    p0 = random_initial_positions(20, 40.0, seed=27)
    t, pts = lim.trajectory(p0, FIG4, 0.01, 300, lim.Robot(max_speed=0.2))
    step = np.linalg.norm(np.diff(pts, axis=0), axis=-1)
    assert step.max() <= 0.2 * 0.01 + 1e-13 and step.max() > 0.2 * 0.01 - 1e-13   # rounding
    robot = lim.Robot(model='unicycle', lookahead=0.2, max_speed=0.3, max_turn_rate=0.5)
    kernel = lim._LimitedKernel(p0, FIG4, 0.01, robot, lim.random_headings(20, 28))
    moved, turned = 0.0, 0.0
    for _ in range(300):
        a, psi = kernel.axles(), kernel.headings()
        kernel.step()
        moved = max(moved, np.linalg.norm(kernel.axles() - a, axis=-1).max())
        turned = max(turned, np.abs(kernel.headings() - psi).max())
    assert moved <= 0.3 * 0.01 + 1e-13 and turned <= 0.5 * 0.01 + 1e-13
    assert turned > 0.5 * 0.01 - 1e-13 and moved > 0.3 * 0.01 - 1e-13


def _collinear_uu(e1, e2, d1=30.0, d2=10.0, phi=0.0):
    """Agents 1 and 3 on the same side of agent 2 (angle 180 + phi deg), |z_k| = d_k + e_k."""
    m = np.array([math.cos(math.radians(phi)), math.sin(math.radians(phi))])
    return np.array([[d1 + e1, 0.0], [0.0, 0.0], list((d2 + e2) * m)])


@pytest.mark.parametrize('vmax', [0.1, 0.3, 0.5, 0.6])
def test_saturated_travelling_set_is_where_every_agent_moves_at_the_limit(vmax):
    """docs/limits.md: with max_speed vmax < 2|c|/3 the travelling equilibria of Fig. 3's law
    (c = -1) are the collinear shapes with e1, e2 >= vmax and e1 + e2 <= 2|c| - vmax, all
    three moving at exactly vmax: checked on a grid of (e1, e2) inside (all velocities
    equal to 1e-12 m/s, of norm vmax) and outside (not equal)."""
    pred = lim.saturated_travelling_set(-1.0, vmax)
    assert pred['saturated'] and pred['speed'] == vmax
    np.testing.assert_allclose(pred['vertices'],
                               [(vmax, vmax), (vmax, 2 - 2 * vmax), (2 - 2 * vmax, vmax)])
    robot = lim.Robot(max_speed=vmax)
    grid = np.linspace(0.0, 2.0, 41)
    pts = [(e1, e2) for e1 in grid for e2 in grid]
    p = np.stack([_collinear_uu(e1, e2) for e1, e2 in pts])
    vel = lim._LimitedKernel(p, FIG3, 0.01, robot).velocities()
    same = np.abs(vel - vel[:, :1]).max(axis=(1, 2)) < 1e-12
    e = np.array(pts)
    inside = ((e >= vmax - 1e-12).all(axis=1) & (e.sum(axis=1) <= 2 - vmax + 1e-12))
    assert inside.sum() > 10 and (~inside).sum() > 10
    np.testing.assert_array_equal(same, inside)
    np.testing.assert_allclose(np.linalg.norm(vel[inside], axis=-1), vmax, rtol=1e-12)
    near = lim.inside_saturated_set(pred, -1.0, e[:, 0], e[:, 1], margin=1e-12)
    assert near.tolist() == inside.tolist()


def test_unsaturated_travelling_speed_is_two_thirds_of_c():
    """At or above 2|c|/3 the limit never bites at U_u: one point, e = -2c/3, speed 2|c|/3."""
    for vmax in (0.0, 2.0 / 3.0, 1.0):
        pred = lim.saturated_travelling_set(-1.0, vmax)
        assert not pred['saturated'] and pred['speed'] == pytest.approx(2.0 / 3.0)
        assert pred['vertices'] == [pytest.approx((2.0 / 3.0, 2.0 / 3.0))]
    pred = lim.saturated_travelling_set(1.5, 0.4)
    assert pred['vertices'][0] == pytest.approx((-0.4, -0.4))


@pytest.mark.parametrize('vmax,e1,e2', [(0.5, 0.5, 0.5), (0.3, 0.3, 0.3), (0.3, 0.6, 0.9)])
def test_saturated_travelling_angle_decays_at_the_closed_form_rate(vmax, e1, e2):
    """docs/limits.md: on the saturated travelling set a small angle phi from 180 deg decays
    at vmax (a1/L2 + a2/L1)/(a1 + a2), a_k = |c| - e_k, L_k = d_k + e_k; a run from
    phi = 0.5 deg decays at it within 1 %, the errors moving by under 1e-3 m."""
    rate = lim.travelling_angle_rate(30.0, 10.0, -1.0, vmax, e1, e2)
    p0 = _collinear_uu(e1, e2, phi=0.5)
    steps = int(round(2.0 / rate / 0.02))
    t, pts = lim.trajectory(p0[None], FIG3, 0.02, steps, lim.Robot(max_speed=vmax),
                            record_every=50)
    f1, f2, ang = batch_metrics(pts[:, 0], 30.0, 10.0)
    dev = np.abs(180.0 - np.abs(wrap_deg(ang)))
    fit = -np.polyfit(t, np.log(dev), 1)[0]
    assert fit == pytest.approx(rate, rel=0.01)
    assert abs(f1[-1] - e1) < 1e-3 and abs(f2[-1] - e2) < 1e-3
    if e1 == e2:   # (3 vmax / 2|c|) times the unsaturated slow eigenvalue (docs/paper.md)
        free = 1.0 / 3.0 * (1 / (30.0 + e1) + 1 / (10.0 + e2))
        assert rate == pytest.approx(1.5 * vmax * free, rel=1e-12)


def test_a_speed_limit_makes_a_collinear_travelling_state_of_fig4s_law_stable():
    """docs/limits.md: Fig. 4's law has k = c cos(theta/2) on the collinear shape with agents 1
    and 3 on one side; unlimited, its travelling state (e = -2k/3) is unstable, but below
    stable_travelling_speed (0.346 m/s for d1 = 30 m, d2 = 10 m) the vertex
    (-(2k - 2 vmax), -vmax) of the saturated set is stable: a run from 0.05 deg off it at
    0.2 m/s, inside the set, returns at the closed-form rate (1 %); at 0.5 m/s that vertex
    is unstable."""
    k = lim.travelling_gain(FIG4)
    assert k == pytest.approx(math.cos(math.radians(30.0)))
    assert lim.travelling_angle_rate(30.0, 10.0, k, 0.0, -2 * k / 3, -2 * k / 3) < 0
    v_star = lim.stable_travelling_speed(30.0, 10.0, k)
    assert 0.3 < v_star < 0.4
    e1, e2 = -(2 * k - 2 * 0.2), -0.2
    rate = lim.travelling_angle_rate(30.0, 10.0, k, 0.2, e1, e2)
    assert rate > 0 and lim.travelling_angle_rate(30.0, 10.0, k, 0.5, -(2 * k - 1.0), -0.5) < 0
    assert lim.travelling_angle_rate(30.0, 10.0, k, v_star * 1.01, -(2 * k - 2.02 * v_star),
                                     -1.01 * v_star) < 0
    # inside the set (agent 2's command 0.26 m/s, over the limit), from 0.05 deg: a larger
    # angle changes agent 2's saturation factor at second order, by 2 % at 0.5 deg
    p0 = _collinear_uu(-1.25, -0.22, phi=0.05)
    rate = lim.travelling_angle_rate(30.0, 10.0, k, 0.2, -1.25, -0.22)
    steps = int(round(2.0 / rate / 0.02))
    t, pts = lim.trajectory(p0[None], FIG4, 0.02, steps, lim.Robot(max_speed=0.2),
                            record_every=50)
    f1, f2, ang = batch_metrics(pts[:, 0], 30.0, 10.0)
    dev = np.abs(180.0 - np.abs(wrap_deg(ang)))
    assert -np.polyfit(t, np.log(dev), 1)[0] == pytest.approx(rate, rel=0.01)
    assert abs(f1[-1] + 1.25) < 1e-3 and abs(f2[-1] + 0.22) < 1e-3


def test_hold_retires_samples_without_changing_their_times():
    """Retiring the samples that held the band (hold) gives the same times as running
    every sample to the horizon, and runs fewer formation-steps."""
    p0 = random_initial_positions(12, 20.0, seed=29)
    robot = lim.Robot(max_speed=1.0)
    a = lim.integrate_limited(p0, FIG4, 0.02, 10000, robot, target=(0.0, 0.0, 60.0))
    b = lim.integrate_limited(p0, FIG4, 0.02, 10000, robot, target=(0.0, 0.0, 60.0), hold=5.0)
    assert np.isfinite(a.converge_time).sum() >= 10
    np.testing.assert_array_equal(a.converge_time, b.converge_time)
    assert b.steps_run < a.steps_run


def test_study_on_a_few_starts():
    """limits_study on 12 starts: every start reaches Fig. 4's triangle without a limit,
    with max_speed 0.5 m/s and as unicycles with l = 0.5 m; the limited ones are slower
    (median), and each setting counts every start once."""
    rows = lim.limits_study(n=12, box=20.0, dt=0.02, t_end=400.0, hold=5.0, speeds=(0.0, 0.5),
                            lookaheads=(0.5,), extra=())
    assert [r['name'] for r in rows] == ['holonomic, no limit', 'holonomic, max_speed 0.5 m/s',
                                         'unicycle l = 0.5 m, no limit']
    for r in rows:
        assert r['fraction'] == 1.0, r
        assert sum(r['end_states'].values()) == 12
        assert 0 < r['median_time'] <= r['p95_time'] <= r['max_time'] <= 400.0
    assert rows[1]['median_time'] > rows[0]['median_time']


def test_travelling_study_ends_at_the_corner_of_the_set():
    """Fig. 3's law with max_speed 0.5 m/s from the scenarios' start ends collinear,
    travelling at 0.5 m/s with e1 = e2 = 0.5 m (the corner where agents 1 and 3 are just at
    the limit, docs/limits.md), not at the unlimited 2/3 m."""
    start = np.array([[-20.0, 10.0], [0.0, 0.0], [5.0, 12.0]])
    (row,) = lim.travelling_study(start, n=0, dt=0.02, t_end=500.0, speeds=(0.5,))
    e1, e2, ang, speed = row['final']
    assert abs(e1 - 0.5) < 1e-3 and abs(e2 - 0.5) < 1e-3
    assert abs(180.0 - abs(ang)) < 0.05 and speed == pytest.approx(0.5, abs=1e-4)


@pytest.mark.parametrize('bad', [dict(model='car'), dict(model='unicycle'),
                                 dict(model='unicycle', lookahead=-1.0),
                                 dict(max_speed=-0.1), dict(max_speed=math.inf),
                                 dict(max_turn_rate=1.0), dict(model='unicycle', lookahead=0.1,
                                                               sensing='lidar')])
def test_bad_robot_settings_are_refused(bad):
    with pytest.raises(lim.LimitsError):
        lim.Robot(**bad)


def test_the_limits_page_and_picture_are_written(tmp_path):
    """tools/limits_study.py (scripts/reproduce.sh --only limits) on 3 starts and short
    horizons writes limits.md with both tables and figures/limits.png."""
    from tools import limits_study
    res = limits_study.write(str(tmp_path), n=3, travel_n=2, t_end=10.0, travel_t_end=10.0)
    text = (tmp_path / 'limits.md').read_text()
    assert len(res['rows']) == 9 and len(res['travel']) == 3
    for name in ('holonomic, max_speed 0.1 m/s', 'unicycle l = 0.05 m, no limit',
                 'max_turn_rate 20 rad/s', 'triangle (0.3, 0.3), (0.3, 1.4), (1.4, 0.3)'):
        assert name in text, name
    assert '](robots.md)' not in text                  # no robots.md beside it here
    assert (tmp_path / 'figures' / 'limits.png').stat().st_size > 20000
