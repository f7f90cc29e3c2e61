r"""Robots, not points: unicycle kinematics, speed limits and the Euler step (no ROS).

The paper's agents are single integrators, ``p_i' = u_i`` (eq. pdyn1).  A differential-drive
robot is a unicycle: axle centre ``a``, heading ``psi`` (rad, counter-clockwise from the
world's x axis), forward speed ``v`` (m/s) and turn rate ``omega`` (rad/s),

    a' = v [cos psi, sin psi],    psi' = omega.

It drives the point ``q = a + l [cos psi, sin psi]`` at the look-ahead distance ``l`` (m)
ahead of its axle like a single integrator (the near-identity map of differential-drive
testbeds): in the body frame (REP 103: x forward, y left) the point's velocity is
``(v, l omega)``, so a law that asks the point for the velocity ``u`` (body frame) gets it
exactly with

    v = u_x,    omega = u_y / l                                  (:func:`unicycle_command`).

Speed limits (0 means none):

* holonomic: a command longer than ``max_speed`` is scaled down to it, its direction kept
  (:func:`saturate_velocity`);
* unicycle: ``(v, omega)`` is scaled by one factor ``s = min(1, vmax/|v|, wmax/|omega|)``,
  so its curvature ``omega / v`` is kept (:func:`saturate_twist`).

The simulator and the reference integrate a unicycle with the same explicit Euler step as a
point, :func:`unicycle_step` (``a += dt v [cos psi, sin psi]``; ``psi += dt omega``; the
heading is not wrapped), so the controlled point moves by ``dt R(psi) u`` only up to
``dt^2 u_y^2 / (2 l)`` per step (:func:`euler_point_error_bound`).

When a robot's sensor sees its neighbours' axle centres instead of their controlled points,
the formation of the controlled points ends off its target by at most
:func:`axle_sensing_bound` (derivation in ``docs/robots.md``).

Every function takes floats or NumPy arrays (element-wise; vectors on the last axis) unless
it says otherwise; the ``*_scalar`` forms are what an agent runs once per message.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Tuple

import numpy as np

__all__ = [
    'KINEMATICS', 'HOLONOMIC', 'UNICYCLE', 'heading_vector', 'controlled_point',
    'axle_centre', 'unicycle_command', 'point_velocity', 'saturate_velocity',
    'saturate_twist', 'saturate_velocity_scalar', 'saturate_twist_scalar',
    'unicycle_command_scalar', 'unicycle_step', 'euler_point_error_bound',
    'AxleSensingBound', 'axle_sensing_bound', 'axle_sensing_link_offset',
]

HOLONOMIC = 'holonomic'
UNICYCLE = 'unicycle'
#: The robot models: ``holonomic`` (a point, ``p' = u``) and ``unicycle``.
KINEMATICS = (HOLONOMIC, UNICYCLE)


def heading_vector(psi):
    """``[cos psi, sin psi]`` on the last axis, for a heading (rad) or an array of them."""
    return np.stack([np.cos(psi), np.sin(psi)], -1)


def controlled_point(axle, psi, lookahead):
    """Return the point ``q = a + l [cos psi, sin psi]`` a unicycle controls, m.

    Parameters
    ----------
    axle : array_like, shape (..., 2)
        Axle centres, m.
    psi : array_like, shape (...)
        Headings, rad.
    lookahead : float or array_like, shape (...)
        ``l``, m.
    """
    return (np.asarray(axle, float)
            + np.asarray(lookahead, float)[..., None] * heading_vector(psi))


def axle_centre(point, psi, lookahead):
    """Return the axle centre ``a = q - l [cos psi, sin psi]`` of a controlled point, m."""
    return (np.asarray(point, float)
            - np.asarray(lookahead, float)[..., None] * heading_vector(psi))


def unicycle_command(u, lookahead):
    """``(v, omega)`` that gives the controlled point the body-frame velocity ``u``.

    Parameters
    ----------
    u : array_like, shape (..., 2)
        The point's velocity in the robot's body frame (x forward, y left), m/s.
    lookahead : float or array_like
        ``l``, m, ``> 0``.

    Returns
    -------
    v, omega : ndarray
        Forward speed, m/s (``u_x``), and turn rate, rad/s (``u_y / l``).
    """
    u = np.asarray(u, float)
    return u[..., 0], u[..., 1] / np.asarray(lookahead, float)


def unicycle_command_scalar(ux: float, uy: float, lookahead: float) -> Tuple[float, float]:
    """:func:`unicycle_command` for one command, in floats."""
    return ux, uy / lookahead


def point_velocity(v, omega, lookahead):
    """Body-frame velocity ``(v, l omega)`` of the controlled point, m/s, shape (..., 2)."""
    return np.stack(np.broadcast_arrays(np.asarray(v, float),
                                        np.asarray(lookahead, float) * omega), -1)


def saturate_velocity(u, max_speed):
    """Scale velocities longer than ``max_speed`` down to it, keeping their direction.

    Parameters
    ----------
    u : array_like, shape (..., 2)
        Velocities, m/s (any frame: the limit is on the norm).
    max_speed : float or array_like, shape (...)
        m/s, ``>= 0``; 0 means no limit.

    Returns
    -------
    ndarray, shape (..., 2)
        ``u`` itself where it is within the limit (or there is none), else
        ``u * max_speed / |u|``.
    """
    u = np.asarray(u, float)
    vmax = np.asarray(max_speed, float)
    norm = np.sqrt(np.sum(u * u, axis=-1))
    over = (vmax > 0.0) & (norm > vmax)
    scale = np.where(over, vmax / np.where(over, norm, 1.0), 1.0)
    return np.where(over[..., None], u * scale[..., None], u)


def saturate_velocity_scalar(ux: float, uy: float, max_speed: float) -> Tuple[float, float]:
    """:func:`saturate_velocity` for one command, in floats (unchanged if within the limit)."""
    if max_speed > 0.0:
        norm = math.hypot(ux, uy)
        if norm > max_speed:
            s = max_speed / norm
            return ux * s, uy * s
    return ux, uy


def _twist_scale(v, omega, vmax, wmax):
    v, omega = np.asarray(v, float), np.asarray(omega, float)
    vmax, wmax = np.asarray(vmax, float), np.asarray(wmax, float)
    av, aw = np.abs(v), np.abs(omega)
    sv = np.where((vmax > 0.0) & (av > vmax), vmax / np.where(av > 0.0, av, 1.0), 1.0)
    sw = np.where((wmax > 0.0) & (aw > wmax), wmax / np.where(aw > 0.0, aw, 1.0), 1.0)
    return v, omega, np.minimum(sv, sw)


def saturate_twist(v, omega, max_speed, max_turn_rate):
    """Scale ``(v, omega)`` by one factor so that both are within their limits.

    ``s = min(1, vmax/|v|, wmax/|omega|)`` (a limit of 0 is none), so the curvature
    ``omega / v`` is kept and so is the direction of the controlled point's velocity.

    Parameters
    ----------
    v : array_like
        Forward speeds, m/s.
    omega : array_like
        Turn rates, rad/s.
    max_speed : float or array_like
        ``vmax``, m/s, ``>= 0``.
    max_turn_rate : float or array_like
        ``wmax``, rad/s, ``>= 0``.

    Returns
    -------
    v, omega : ndarray
        The scaled twist (``v``, ``omega`` themselves where ``s = 1``).
    """
    v, omega, s = _twist_scale(v, omega, max_speed, max_turn_rate)
    cut = s < 1.0
    return np.where(cut, v * s, v), np.where(cut, omega * s, omega)


def saturate_twist_scalar(v: float, omega: float, max_speed: float,
                          max_turn_rate: float) -> Tuple[float, float]:
    """:func:`saturate_twist` for one twist, in floats (unchanged if within the limits)."""
    s = 1.0
    if max_speed > 0.0 and abs(v) > max_speed:
        s = max_speed / abs(v)
    if max_turn_rate > 0.0 and abs(omega) > max_turn_rate:
        s = min(s, max_turn_rate / abs(omega))
    if s < 1.0:
        return v * s, omega * s
    return v, omega


def unicycle_step(axle, psi, v, omega, dt: float):
    """One explicit Euler step of unicycles: ``a += dt v [cos psi, sin psi]``, ``psi += dt omega``.

    Parameters
    ----------
    axle : array_like, shape (..., 2)
        Axle centres, m.
    psi : array_like, shape (...)
        Headings, rad (not wrapped, here or after).
    v, omega : array_like, shape (...)
        Forward speeds (m/s) and turn rates (rad/s), already within any limits.
    dt : float
        Step, s.

    Returns
    -------
    axle, psi : ndarray
        The new axle centres and headings.
    """
    psi = np.asarray(psi, float)
    v = np.asarray(v, float)
    return (np.asarray(axle, float) + (dt * v)[..., None] * heading_vector(psi),
            psi + dt * np.asarray(omega, float))


def euler_point_error_bound(uy, lookahead, dt: float):
    """How far one Euler step of the unicycle puts the controlled point from ``q + dt R(psi) u``.

    The step moves the axle by ``dt v h(psi)`` and turns the heading by
    ``delta = dt omega = dt u_y / l``, so the point moves by
    ``dt v h + l (h(psi + delta) - h(psi))`` where a point would move by
    ``dt v h + l delta h_perp``; the difference is
    ``l |integral_0^delta (h_perp(psi + s) - h_perp(psi)) ds| <= l delta^2 / 2``.

    Returns
    -------
    ndarray
        ``dt^2 u_y^2 / (2 l)``, m (the bound per step; summed over a run it is O(dt)).
    """
    uy = np.asarray(uy, float)
    return dt * dt * uy * uy / (2.0 * np.asarray(lookahead, float))


class AxleSensingBound(NamedTuple):
    """How far the controlled points' formation ends from its target with axle-centre sensing.

    Attributes
    ----------
    link_m : float
        Bound on ``|e1|`` and ``|e2|`` of the controlled points, m: ``2 l``.
    angle_deg : float
        Bound on the inter-angle's error, deg:
        ``asin(2 l / d1) + asin(2 l / d2)`` (180 if ``2 l >= min(d1, d2)``).
    """

    link_m: float
    angle_deg: float


def axle_sensing_link_offset(psi_i, psi_j, lookahead):
    """``|l (h(psi_i) - h(psi_j))| = 2 l |sin((psi_i - psi_j) / 2)|``, m.

    How far the link between two controlled points is from the link between their axle
    centres, for robots with the same ``l`` at headings ``psi_i``, ``psi_j``.
    """
    return 2.0 * np.asarray(lookahead, float) * np.abs(
        np.sin((np.asarray(psi_i, float) - np.asarray(psi_j, float)) / 2.0))


def axle_sensing_bound(lookahead: float, d1: float, d2: float) -> AxleSensingBound:
    """Return the end-state bound of a formation sensing axle centres (``docs/robots.md``).

    Every robot's law then sees the axle centres' links, so where the motion stops
    (``u = 0`` for all three: the same equilibrium conditions as the points') the *axle
    centres* hold the target exactly: ``|a1 - a2| = d1``, ``|a2 - a3| = d2`` and the target
    angle (Theorem 1's set ``U``, whatever the gains).  Each controlled point is
    ``l`` ahead of its axle, so each link of the controlled points differs from the axle
    link by ``l (h_i - h_j)``, at most ``2 l`` long: ``|e_k| <= 2 l``, and the link's
    direction turns by at most ``asin(2 l / d_k)``.

    Parameters
    ----------
    lookahead : float
        ``l``, m (the same on every robot).
    d1, d2 : float
        Target link lengths, m.

    Returns
    -------
    AxleSensingBound
    """
    two_l = 2.0 * float(lookahead)
    if two_l >= min(d1, d2):
        return AxleSensingBound(two_l, 180.0)
    return AxleSensingBound(two_l, math.degrees(math.asin(two_l / d1) + math.asin(two_l / d2)))
