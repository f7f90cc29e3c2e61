"""triflex_core.kinematics against closed forms (no ROS graph).

The near-identity map of a unicycle, the speed limits (direction and curvature kept), the
Euler step, its error against a point's step, and the axle-centre sensing bound.
"""

import math

import numpy as np
import pytest

from triflex_core import kinematics as K

pytestmark = pytest.mark.pure


def test_controlled_point_is_l_ahead_of_the_axle_and_back():
    a = np.array([[1.0, 2.0], [-3.0, 0.5]])
    psi = np.array([0.0, math.pi / 2])
    q = K.controlled_point(a, psi, 0.2)
    np.testing.assert_allclose(q, [[1.2, 2.0], [-3.0, 0.7]], atol=1e-15)
    np.testing.assert_allclose(K.axle_centre(q, psi, 0.2), a, atol=1e-15)


def test_the_map_gives_the_point_the_commanded_velocity_in_continuous_time():
    """q' = v h + l omega h_perp = R(psi) (v, l omega): with v = u_x, omega = u_y / l
    the point moves at R(psi) u (central difference of tiny exact unicycle arcs)."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        a, psi, ell = rng.normal(size=2), rng.uniform(-4, 4), rng.uniform(0.05, 1.0)
        u = rng.normal(size=2)
        v, w = K.unicycle_command(u, ell)
        assert (v, w) == K.unicycle_command_scalar(u[0], u[1], ell)
        np.testing.assert_allclose(K.point_velocity(v, w, ell), u, atol=1e-15)
        h = 1e-6

        # exact arc of a unicycle with constant (v, w) over +-h
        def q_at(t):
            if abs(w) < 1e-12:
                at = a + v * t * np.array([math.cos(psi), math.sin(psi)])
            else:
                at = a + v / w * np.array([math.sin(psi + w * t) - math.sin(psi),
                                           -math.cos(psi + w * t) + math.cos(psi)])
            return K.controlled_point(at, psi + w * t, ell)
        qdot = (q_at(h) - q_at(-h)) / (2 * h)
        rot = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])
        np.testing.assert_allclose(qdot, rot @ u, atol=1e-6)


def test_holonomic_saturation_keeps_the_direction():
    u = np.array([[3.0, 4.0], [0.3, 0.4], [0.0, 0.0], [-6.0, 8.0]])
    got = K.saturate_velocity(u, 1.0)
    np.testing.assert_allclose(got, [[0.6, 0.8], [0.3, 0.4], [0.0, 0.0], [-0.6, 0.8]])
    assert np.array_equal(K.saturate_velocity(u, 0.0), u)          # 0: no limit
    assert K.saturate_velocity_scalar(3.0, 4.0, 1.0) == pytest.approx((0.6, 0.8))
    assert K.saturate_velocity_scalar(0.3, 0.4, 1.0) == (0.3, 0.4)     # unchanged, exactly
    assert K.saturate_velocity_scalar(3.0, 4.0, 0.0) == (3.0, 4.0)
    # per-sample limits
    np.testing.assert_allclose(K.saturate_velocity(u[:2], [2.0, 0.25]), [[1.2, 1.6], [0.15, 0.2]])


@pytest.mark.parametrize('v, w, vmax, wmax, expect', [
    (2.0, 1.0, 1.0, 0.0, (1.0, 0.5)),          # speed limit binds
    (0.5, 4.0, 1.0, 1.0, (0.125, 1.0)),        # turn-rate limit binds
    (-3.0, 3.0, 1.0, 2.0, (-1.0, 1.0)),        # both over: the smaller factor wins
    (0.5, 0.5, 1.0, 1.0, (0.5, 0.5)),          # within
    (5.0, -5.0, 0.0, 0.0, (5.0, -5.0)),        # no limits
    (0.0, 3.0, 1.0, 1.0, (0.0, 1.0)),          # turning on the spot
])
def test_unicycle_saturation_keeps_the_curvature(v, w, vmax, wmax, expect):
    got = K.saturate_twist_scalar(v, w, vmax, wmax)
    assert got == pytest.approx(expect, abs=1e-15)
    arr = K.saturate_twist(np.array([v]), np.array([w]), vmax, wmax)
    assert (float(arr[0][0]), float(arr[1][0])) == pytest.approx(expect, abs=1e-15)
    if v and w:
        assert got[1] / got[0] == pytest.approx(w / v)              # curvature kept
    assert vmax == 0 or abs(got[0]) <= vmax
    assert wmax == 0 or abs(got[1]) <= wmax


def test_unicycle_step_is_the_explicit_euler_step():
    a, psi = K.unicycle_step(np.array([[1.0, 1.0]]), np.array([math.pi / 2]), np.array([2.0]),
                             np.array([0.5]), 0.1)
    np.testing.assert_allclose(a, [[1.0, 1.2]], atol=1e-15)
    assert psi[0] == math.pi / 2 + 0.05


def test_euler_step_of_the_point_is_within_the_stated_bound():
    """One unicycle Euler step puts q within dt^2 u_y^2 / (2 l) of q + dt R(psi) u, and
    the bound is reached to second order (a circle's chord against its tangent)."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        a, psi = rng.normal(size=2), rng.uniform(-4, 4)
        ell, dt, u = rng.uniform(0.02, 1.0), 10 ** rng.uniform(-3, -1), rng.normal(size=2)
        v, w = K.unicycle_command(u, ell)
        a1, psi1 = K.unicycle_step(a, psi, v, w, dt)
        q0, q1 = K.controlled_point(a, psi, ell), K.controlled_point(a1, psi1, ell)
        rot = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])
        err = np.linalg.norm(q1 - (q0 + dt * rot @ u))
        bound = float(K.euler_point_error_bound(u[1], ell, dt))
        assert err <= bound * (1 + 1e-9) + 1e-15
        delta = dt * u[1] / ell
        if abs(delta) < 1e-2 and bound > 1e-12:
            assert err == pytest.approx(bound, rel=0.02)    # l |2 sin(d/2) - d|... ~ l d^2/2


def test_axle_sensing_bound_closed_form():
    b = K.axle_sensing_bound(0.2, 30.0, 10.0)
    assert b.link_m == 0.4
    assert b.angle_deg == pytest.approx(math.degrees(math.asin(0.4 / 30) + math.asin(0.04)))
    assert K.axle_sensing_bound(6.0, 30.0, 10.0).angle_deg == 180.0
    assert float(K.axle_sensing_link_offset(0.3, 0.3, 0.5)) == 0.0
    assert float(K.axle_sensing_link_offset(math.pi, 0.0, 0.5)) == pytest.approx(1.0)


def test_axle_link_and_controlled_link_differ_by_at_most_the_bound():
    """For any axle triangle at the target and any headings, the controlled points'
    errors stay within axle_sensing_bound (the premise of the bound's derivation)."""
    rng = np.random.default_rng(11)
    d1, d2, theta, ell = 30.0, 10.0, math.radians(60), 0.5
    b = K.axle_sensing_bound(ell, d1, d2)
    worst = np.zeros(2)
    for _ in range(2000):
        phi = rng.uniform(-math.pi, math.pi)
        z1 = d1 * np.array([math.cos(phi), math.sin(phi)])
        z2 = d2 * np.array([math.cos(phi + theta), math.sin(phi + theta)])
        a = np.array([z1, [0.0, 0.0], -z2])
        psi = rng.uniform(-math.pi, math.pi, 3)
        q = K.controlled_point(a, psi, ell)
        zq1, zq2 = q[0] - q[1], q[1] - q[2]
        e = np.array([np.linalg.norm(zq1) - d1, np.linalg.norm(zq2) - d2])
        ang = math.degrees(math.atan2(zq1[0] * zq2[1] - zq1[1] * zq2[0], zq1 @ zq2))
        assert np.all(np.abs(e) <= b.link_m + 1e-12)
        assert abs(ang - 60.0) <= b.angle_deg + 1e-9
        worst = np.maximum(worst, [np.abs(e).max(), abs(ang - 60.0)])
    assert worst[0] > 0.9 * b.link_m          # the bound on the links is tight
