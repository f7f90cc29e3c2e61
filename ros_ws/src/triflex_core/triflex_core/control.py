r"""Control laws of the flexible triangular formation.

Pure NumPy, no ROS. The laws are those of H. Garcia de Marina, Z. Sun, M. Cao
and B.D.O. Anderson, "Controlling a triangular flexible formation of
autonomous agents", IFAC World Congress 2017 (equation names are the paper's
``\label``s):

* ``flexible`` -- eq. 3flex, the distance gradient on the two links
  ``z1 = p1 - p2`` and ``z2 = p2 - p3``;
* ``biased`` -- eq. 3flexmu, agent 2 adds ``mu1 zh1 + mu2 zh2``
  (``mu1 = -mu2 = c`` is eq. muc);
* ``triangle`` -- eq. 3flexW3, agent 2 adds
  ``c (W(theta/2) zh1 - W(theta/2)^T zh2)``.

Agents 1 and 3 always run the distance gradient of eq. 3flex; only agent 2's
law changes.  Every law is equivariant under rotations of the plane (the
Lemma after eq. 3flexW), so each agent evaluates it on its own measurements
in its own frame, :func:`agent_command`, and the world sees ``R_i^T u_i``.
:func:`formation_velocity` evaluates the same laws on world positions, for
all three agents at once and vectorised over any leading axes (the
centralised reference and the batch studies); :func:`agent_command` is the
scalar form of the same expressions, for one message at a time.

Units: distances in metres, angles in radians, velocities in m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Mapping, Tuple

import numpy as np

__all__ = [
    'LAWS', 'NEIGHBOURS', 'ParameterError', 'MeasurementError',
    'FormationGains', 'rotation', 'wrap_angle', 'agent_command', 'formation_velocity',
    'link_from_range_bearing', 'unit_and_norm',
]

#: Names of agent 2's control laws.
LAWS = ('flexible', 'biased', 'triangle')

#: The neighbours each agent measures (tree graph 1 - 2 - 3).
NEIGHBOURS = {1: (2,), 2: (1, 3), 3: (2,)}

#: Largest magnitude accepted for a gain or bias, m/s.
MAX_GAIN = 100.0
#: Largest desired distance accepted, m.
MAX_DISTANCE = 1.0e4


class ParameterError(ValueError):
    """A controller parameter is outside its domain."""


class MeasurementError(ValueError):
    """A measurement cannot be used by the control law.

    Attributes
    ----------
    kind : str
        A short category for counting: ``non-finite``, ``negative range``,
        ``unexpected neighbour``, ``missing neighbour``, ``malformed``,
        ``future stamp``, ``stale stamp``.
    """

    def __init__(self, message: str, kind: str = 'malformed'):
        super().__init__(message)
        self.kind = kind


def _finite(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f'{name} must be a number, got {value!r}') from None
    if not math.isfinite(value):
        raise ParameterError(f'{name} must be finite, got {value!r}')
    return value


@dataclass(frozen=True)
class FormationGains:
    """Parameters of the formation controller.

    Parameters
    ----------
    d1, d2 : float
        Desired lengths of the links ``z1 = p1 - p2`` and ``z2 = p2 - p3``,
        m, in ``(0, 1e4]``.
    law : str
        Agent 2's law, one of :data:`LAWS`.
    c : float
        Gain of the triangle law (eq. 3flexW3), m/s, ``|c| <= 100``.
    mu1, mu2 : float
        Biases of the biased law (eq. 3flexmu), m/s, ``|mu| <= 100``.
    theta : float
        Desired signed angle from ``z1`` to ``z2`` for the triangle law,
        rad, in the open interval ``(-pi, pi)``.

    Raises
    ------
    ParameterError
        If any value is outside its domain; the message names it.
    """

    d1: float = 30.0
    d2: float = 10.0
    law: str = 'triangle'
    c: float = 1.0
    mu1: float = 0.0
    mu2: float = 0.0
    theta: float = math.pi / 3.0

    def __post_init__(self):
        for name in ('d1', 'd2'):
            value = _finite(name, getattr(self, name))
            if not 0.0 < value <= MAX_DISTANCE:
                raise ParameterError(
                    f'{name} must be in (0, {MAX_DISTANCE:g}] m, got {value!r}')
            object.__setattr__(self, name, value)
        for name in ('c', 'mu1', 'mu2'):
            value = _finite(name, getattr(self, name))
            if abs(value) > MAX_GAIN:
                raise ParameterError(
                    f'{name} must be in [-{MAX_GAIN:g}, {MAX_GAIN:g}] m/s, got {value!r}')
            object.__setattr__(self, name, value)
        theta = _finite('theta', self.theta)
        if not -math.pi < theta < math.pi:
            raise ParameterError(
                f'theta must be in the open interval (-180, 180) degrees, '
                f'got {math.degrees(theta)!r} degrees')
        object.__setattr__(self, 'theta', theta)
        if self.law not in LAWS:
            raise ParameterError(f'law must be one of {", ".join(LAWS)}, got {self.law!r}')

    @property
    def half_angle(self) -> Tuple[float, float]:
        """``(cos, sin)`` of ``theta / 2``, the rotation W(theta/2) of eq. 3flexW3."""
        return (math.cos(self.theta / 2.0), math.sin(self.theta / 2.0))

    def with_changes(self, **changes) -> 'FormationGains':
        """Return a validated copy with some fields changed."""
        return replace(self, **changes)


def rotation(angle):
    """Rotation matrix ``W(angle)`` of the paper, counter-clockwise, rad.

    Vectorised: an array of angles of shape ``S`` gives shape ``S + (2, 2)``.
    """
    cos, sin = np.cos(angle), np.sin(angle)
    return np.stack([np.stack([cos, -sin], -1), np.stack([sin, cos], -1)], -2)


def wrap_angle(angle, half_turn: float = math.pi):
    """Wrap an angle to ``(-half_turn, half_turn]``.

    The angle is in rad by default, in degrees with ``half_turn=180``.  The one
    angle-wrapping convention of triflex, that of ``atan2`` (bearings, the inter-angle).

    A float (or int) in range comes back unchanged, exactly; outside, it is reduced with
    the exact IEEE remainder.  An array is wrapped element-wise (to rounding outside the
    range), for the batch studies.
    """
    if isinstance(angle, (int, float)):
        if -half_turn < angle <= half_turn:
            return angle
        wrapped = math.remainder(angle, 2.0 * half_turn)
        return half_turn if wrapped == -half_turn else wrapped
    a = np.asarray(angle, dtype=float)
    inside = (a > -half_turn) & (a <= half_turn)
    return np.where(inside, a, half_turn - np.remainder(half_turn - a, 2.0 * half_turn))


def unit_and_norm(z):
    """Return the unit vector and norm along the last axis.

    The unit vector of a zero vector is zero, so coincident agents contribute nothing on
    that link.
    """
    z = np.asarray(z, dtype=float)
    norm = np.sqrt(np.sum(z * z, axis=-1))
    safe = np.where(norm > 0.0, norm, 1.0)
    return np.where((norm > 0.0)[..., None], z / safe[..., None], 0.0), norm


def _apply(matrix, v):
    """``matrix @ v`` for a (2, 2) matrix and vectors (..., 2)."""
    return v @ np.asarray(matrix).T


def _agent2_extra(zh1, zh2, gains: FormationGains):
    """Return the term agent 2 adds to the gradient of eq. 3flex."""
    if gains.law == 'biased':
        return gains.mu1 * zh1 + gains.mu2 * zh2
    if gains.law == 'triangle':
        half = rotation(gains.theta / 2.0)
        return gains.c * (_apply(half, zh1) - _apply(half.T, zh2))
    return np.zeros_like(zh1)


def _agent1(zh1, e1):
    return -zh1 * e1[..., None]


def _agent2(zh1, e1, zh2, e2, gains):
    return zh1 * e1[..., None] - zh2 * e2[..., None] + _agent2_extra(zh1, zh2, gains)


def _agent3(zh2, e2):
    return zh2 * e2[..., None]


def link_from_range_bearing(rng: float, bearing: float) -> Tuple[Tuple[float, float], float]:
    """Return the unit vector and range of a neighbour seen at ``(rng, bearing)``.

    Parameters
    ----------
    rng : float
        Measured range, m, ``>= 0``.  A range of zero (coincident agents)
        gives a zero unit vector.
    bearing : float
        Measured bearing, rad, counter-clockwise from the x axis of the
        measuring agent's frame.

    Returns
    -------
    unit : tuple of 2 float
        Unit vector from the measuring agent towards the neighbour, in the
        measuring agent's frame.
    rng : float
        The range, m.

    Raises
    ------
    MeasurementError
        If a value is not finite or the range is negative.
    """
    rng = float(rng)
    bearing = float(bearing)
    if not (math.isfinite(rng) and math.isfinite(bearing)):
        raise MeasurementError(f'non-finite measurement: range={rng!r}, bearing={bearing!r}',
                               'non-finite')
    if rng < 0.0:
        raise MeasurementError(f'negative range {rng!r} m', 'negative range')
    if rng == 0.0:
        return (0.0, 0.0), 0.0
    return (math.cos(bearing), math.sin(bearing)), rng


def agent_command(agent_id: int, measurements: Mapping[int, Tuple[float, float]],
                  gains: FormationGains) -> Tuple[float, float]:
    """Velocity command of one agent from its own measurements.

    Parameters
    ----------
    agent_id : int
        1, 2 or 3.
    measurements : mapping
        For each neighbour of ``agent_id`` (see :data:`NEIGHBOURS`), its
        ``(range, bearing)`` in the agent's own frame: m and rad.
    gains : FormationGains
        Controller parameters.

    Returns
    -------
    tuple of 2 float
        The velocity command in the agent's own frame, m/s.

    Raises
    ------
    MeasurementError
        If a neighbour is missing or unexpected, or a value is unusable; kind
        ``non-finite`` also if agent 2's command overflows (finite ranges of
        order 1e308 m).

    Notes
    -----
    Scalar arithmetic: it runs once per message in every agent, where NumPy's
    per-call overhead on 2-vectors would dominate.  It is the same law as
    :func:`formation_velocity` (tests hold them equal to 1e-12 m/s, and the
    distributed run equal to the world-frame reference to 1e-9 m).
    """
    try:
        expected = NEIGHBOURS[agent_id]
    except KeyError:
        raise ParameterError(f'agent_id must be 1, 2 or 3, got {agent_id!r}') from None
    if set(measurements) != set(expected):
        extra = set(measurements) - set(expected)
        raise MeasurementError(
            f'agent {agent_id} needs measurements of {sorted(expected)}, '
            f'got {sorted(measurements)}',
            'unexpected neighbour' if extra else 'missing neighbour')
    links = {j: link_from_range_bearing(*measurements[j]) for j in expected}
    if agent_id == 2:
        return _middle_command(links[1], links[3], gains)
    # Agent 1: z1 = p1 - p2 points from agent 2 to agent 1, minus the bearing to 2, and
    # u1 = -zh1 e1 = b e1.  Agent 3: z2 = p2 - p3 points from agent 3 to agent 2, the
    # bearing to 2, and u3 = zh2 e2.
    (bx, by), r = links[2]
    e = r - (gains.d1 if agent_id == 1 else gains.d2)
    return (bx * e, by * e)


def _middle_command(link1, link3, gains):
    """Return agent 2's command from its links to agents 1 and 3 (eqs. 3flex, 3flexmu, 3flexW3).

    Raises
    ------
    MeasurementError
        Kind ``non-finite``, if the command overflows.
    """
    # At agent 2: z1 = p1 - p2 points to agent 1, z2 = p2 - p3 away from agent 3.
    (x1, y1), r1 = link1
    (b3x, b3y), r3 = link3
    x2, y2 = -b3x, -b3y
    e1, e2 = r1 - gains.d1, r3 - gains.d2
    ux, uy = x1 * e1 - x2 * e2, y1 * e1 - y2 * e2
    if gains.law == 'biased':
        ux += gains.mu1 * x1 + gains.mu2 * x2
        uy += gains.mu1 * y1 + gains.mu2 * y2
    elif gains.law == 'triangle':
        ch, sh = gains.half_angle
        # c (W(theta/2) zh1 - W(theta/2)^T zh2)
        ux += gains.c * ((ch * x1 - sh * y1) - (ch * x2 + sh * y2))
        uy += gains.c * ((sh * x1 + ch * y1) - (-sh * x2 + ch * y2))
    if not (math.isfinite(ux) and math.isfinite(uy)):    # both ranges near 1.8e308 m
        raise MeasurementError(f'the command overflows: ranges {r1!r} m and {r3!r} m',
                               'non-finite')
    return (ux, uy)


def formation_velocity(positions, gains: FormationGains, range_bias=None) -> np.ndarray:
    """World-frame velocities of the three agents, eqs. 3flex/3flexmu/3flexW3.

    Parameters
    ----------
    positions : array_like, shape (..., 3, 2)
        World positions of agents 1, 2, 3, m; any leading axes are a batch.
    gains : FormationGains
        Controller parameters.
    range_bias : sequence of 4 float, optional
        Constant bias of the range each agent reads, m, for the links
        (agent 1 of 2, agent 2 of 1, agent 2 of 3, agent 3 of 2): agent i
        uses ``|z_k| + bias`` where an unbiased agent uses ``|z_k|``
        (eqs. ukib, ukjb).

    Returns
    -------
    ndarray, shape (..., 3, 2)
        ``p_i' = u_i`` for each agent, m/s.
    """
    p = np.asarray(positions, dtype=float)
    b12, b21, b23, b32 = (0.0, 0.0, 0.0, 0.0) if range_bias is None else range_bias
    zh1, n1 = unit_and_norm(p[..., 0, :] - p[..., 1, :])
    zh2, n2 = unit_and_norm(p[..., 1, :] - p[..., 2, :])
    e1, e2 = n1 - gains.d1, n2 - gains.d2
    return np.stack([_agent1(zh1, e1 + b12), _agent2(zh1, e1 + b21, zh2, e2 + b23, gains),
                     _agent3(zh2, e2 + b32)], -2)
