r"""Formations of any size: the roster of agents and links, and the chain and ring laws.

Pure NumPy, no ROS.  A formation of ``n`` agents is a **chain** (links ``z_k = p_k -
p_{k+1}``, ``k = 1 .. n-1``) or a **ring** (the chain closed by ``z_n = p_n - p_1``).
Agent ``j`` measures its neighbours only: the agent before it (``j - 1``, the tail of the
link ``z_{j-1}`` it *ends*) and the one after it (``j + 1``, the head of the link ``z_j``
it *leads*).  With ``h_k = z_k / |z_k|`` and ``e_k = |z_k| - d_k``, agent ``j`` runs

.. math::

    u_j = h_{j-1} e_{j-1} - h_j e_j
          + c_j \left(W(\theta_j/2)\, h_{j-1} - W(\theta_j/2)^T h_j\right)
          + \mu_j^- h_{j-1} + \mu_j^+ h_j ,

each term present only where its links exist: the distance gradient of both links it
touches (eq. 3flex of Garcia de Marina, Sun, Cao and Anderson, IFAC 2017), the paper's
angle bias (eq. 3flexW3) with ``theta_j`` the desired signed angle from ``z_{j-1}`` to
``z_j``, and the paper's biased terms (eq. 3flexmu).  With ``n = 3`` in a chain this is
eqs. 3flex, 3flexmu and 3flexW3 term for term (:func:`roster_of_gains`); the agent's form,
:func:`agent_velocity`, does the same arithmetic as :func:`triflex_core.control.
agent_command` there, so a three-agent run is the same to the last bit.

Every term is a sum of unit vectors towards or away from neighbours, so the law is
equivariant under rotations of the plane: each agent evaluates it on its own range/bearing
measurements in its own frame, and the world sees ``R_j^T u_j``.

Units: distances in metres, angles in radians, gains and velocities in m/s.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Mapping, Optional, Sequence, Tuple

import numpy as np

from triflex_core.control import (MAX_DISTANCE, MAX_GAIN, FormationGains, MeasurementError,
                                  ParameterError, link_from_range_bearing, unit_and_norm)

__all__ = ['TOPOLOGIES', 'CLOSURE_TOLERANCE', 'ShapeError', 'Graph', 'Roster', 'roster_of_gains',
           'roster_of_polygon', 'agent_velocity', 'formation_velocity_n']

#: The graphs a formation can have.
TOPOLOGIES = ('chain', 'ring')
#: Largest gap, as a fraction of the ring's perimeter, between the last vertex the
#: distances and angles give and the first: a ring whose values leave a larger gap does
#: not close.
CLOSURE_TOLERANCE = 1e-6


class ShapeError(ValueError):
    """The roster describes no single shape (a free angle, or a ring that does not close)."""


def _number(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f'{name} must be a number, got {value!r}') from None
    return value


@dataclass(frozen=True)
class Graph:
    """Who measures whom: ``n`` agents on a chain or a closed ring.

    Parameters
    ----------
    n : int
        Number of agents, 2 or more (3 or more for a ring); agents are 1 .. n.
    topology : str
        ``chain`` (links ``z_k = p_k - p_{k+1}``, k = 1 .. n-1) or ``ring`` (the chain
        closed by ``z_n = p_n - p_1``), :data:`TOPOLOGIES`.

    Raises
    ------
    ParameterError
        For an unknown topology or too few agents.
    """

    n: int
    topology: str = 'chain'

    def __post_init__(self):
        self._check_size()

    def _check_size(self):
        if self.topology not in TOPOLOGIES:
            raise ParameterError(f'topology must be one of {", ".join(TOPOLOGIES)}, '
                                 f'got {self.topology!r}')
        least = 3 if self.topology == 'ring' else 2
        if not isinstance(self.n, int) or isinstance(self.n, bool) or self.n < least:
            raise ParameterError(f'a {self.topology} has at least {least} agents, '
                                 f'got {self.n!r}')

    @property
    def agents(self) -> Tuple[int, ...]:
        """Return the agent ids, 1 .. n, in the order of every per-agent list."""
        return tuple(range(1, self.n + 1))

    @property
    def link_count(self) -> int:
        """Return the number of links: ``n - 1`` in a chain, ``n`` in a ring."""
        return self.n if self.topology == 'ring' else self.n - 1

    @cached_property
    def links(self) -> Tuple[Tuple[int, int], ...]:
        """Return ``(tail, head)`` of each link ``z_k = p_tail - p_head``, k = 1 ..."""
        return tuple((k, k % self.n + 1) for k in range(1, self.link_count + 1))

    def lead_link(self, j: int) -> Optional[int]:
        """Return the link agent ``j`` leads (``z_j``, its tail is ``j``), or None."""
        return j if j <= self.link_count else None

    def end_link(self, j: int) -> Optional[int]:
        """Return the link agent ``j`` ends (``z_{j-1}``, its head is ``j``), or None."""
        if j > 1:
            return j - 1
        return self.n if self.topology == 'ring' else None

    def before(self, j: int) -> Optional[int]:
        """Return the agent before ``j`` (the tail of the link ``j`` ends), or None."""
        k = self.end_link(j)
        return None if k is None else self.links[k - 1][0]

    def after(self, j: int) -> Optional[int]:
        """Return the agent after ``j`` (the head of the link ``j`` leads), or None."""
        k = self.lead_link(j)
        return None if k is None else self.links[k - 1][1]

    def neighbours(self, j: int) -> Tuple[int, ...]:
        """Return the agents ``j`` measures: before it, then after it, where they exist."""
        return self._neighbours[j - 1] if 1 <= j <= self.n else ()

    @cached_property
    def _neighbours(self) -> Tuple[Tuple[int, ...], ...]:
        return tuple(tuple(a for a in (self.before(j), self.after(j)) if a is not None)
                     for j in range(1, self.n + 1))

    def inner(self, j: int) -> bool:
        """Tell whether agent ``j`` joins two links (so it can hold an angle)."""
        return self.end_link(j) is not None and self.lead_link(j) is not None

    @property
    def measured_pairs(self) -> Tuple[Tuple[int, int], ...]:
        """Return every ``(agent, neighbour)`` measured, agent by agent, neighbours in order.

        The order of the simulator's ``range_bias``; for the paper's three agents it is
        (1, 2), (2, 1), (2, 3), (3, 2).
        """
        return tuple((j, k) for j in self.agents for k in self.neighbours(j))

    @property
    def graph(self) -> 'Graph':
        """Return the bare graph (who measures whom) of this formation."""
        return Graph(self.n, self.topology)


@dataclass(frozen=True)
class Roster(Graph):
    """The formation: its agents, links, neighbours and the constraints each agent holds.

    Parameters
    ----------
    n : int
        Number of agents, 2 or more (3 or more for a ring); agents are 1 .. n.
    topology : str
        ``chain`` or ``ring`` (:data:`TOPOLOGIES`).
    distances : sequence of float
        Desired length ``d_k`` of each link ``z_k``, m, in ``(0, 1e4]``: ``n - 1`` of them
        for a chain, ``n`` for a ring (``d_n`` is ``|p_n - p_1|``).
    angles : sequence of float, optional
        Desired signed angle ``theta_j`` from ``z_{j-1}`` to ``z_j`` at each agent, rad, in
        ``(-pi, pi)``; NaN where the agent holds no angle.  Default all NaN.
    gains : sequence of float, optional
        Gain ``c_j`` of each agent's angle bias, m/s, ``|c| <= 100``; 0 (the default)
        where the agent holds no angle.  An agent with a gain needs an angle.
    mu : sequence of (float, float), optional
        Each agent's biased terms ``(mu_j^-, mu_j^+)`` along ``h_{j-1}`` and ``h_j``, m/s.

    Raises
    ------
    ParameterError
        If a value is outside its domain, or a term is given where its link does not
        exist (the ends of a chain); the message names it.
    """

    distances: Tuple[float, ...] = ()
    angles: Tuple[float, ...] = ()
    gains: Tuple[float, ...] = ()
    mu: Tuple[Tuple[float, float], ...] = ()

    def __post_init__(self):
        self._check_size()
        self._set('distances', self._distances())
        self._set('angles', self._per_agent('angles', math.nan))
        self._set('gains', self._per_agent('gains', 0.0))
        self._set('mu', self._mu())
        self._check_terms()

    # -- checks ------------------------------------------------------------------------

    def _set(self, name, value):
        object.__setattr__(self, name, value)

    def _distances(self) -> Tuple[float, ...]:
        want = self.link_count
        if len(self.distances) != want:
            raise ParameterError(f'a {self.topology} of {self.n} agents has {want} links, so '
                                 f'{want} distances, got {len(self.distances)}')
        out = []
        for k, d in enumerate(self.distances, start=1):
            d = _number(f'd{k}', d)
            if not (math.isfinite(d) and 0.0 < d <= MAX_DISTANCE):
                raise ParameterError(f'd{k} must be in (0, {MAX_DISTANCE:g}] m, got {d!r}')
            out.append(d)
        return tuple(out)

    def _per_agent(self, name: str, default: float) -> Tuple[float, ...]:
        values = tuple(self.__getattribute__(name)) or (default,) * self.n
        if len(values) != self.n:
            raise ParameterError(f'{name} has one value per agent ({self.n}), '
                                 f'got {len(values)}')
        return tuple(_number(f'{name}[{j}]', v) for j, v in enumerate(values, start=1))

    def _mu(self) -> Tuple[Tuple[float, float], ...]:
        values = tuple(self.mu) or ((0.0, 0.0),) * self.n
        if len(values) != self.n or any(len(m) != 2 for m in values):
            raise ParameterError(f'mu has one pair per agent ({self.n}), got {values!r}')
        return tuple((_number(f'mu[{j}]', a), _number(f'mu[{j}]', b))
                     for j, (a, b) in enumerate(values, start=1))

    def _check_terms(self):
        for j in range(1, self.n + 1):
            theta, c = self.angles[j - 1], self.gains[j - 1]
            (mu_end, mu_lead) = self.mu[j - 1]
            for name, value in (('c', c), ('mu-', mu_end), ('mu+', mu_lead)):
                if not (math.isfinite(value) and abs(value) <= MAX_GAIN):
                    raise ParameterError(f'agent {j}: {name} must be in [-{MAX_GAIN:g}, '
                                         f'{MAX_GAIN:g}] m/s, got {value!r}')
            if not math.isnan(theta) and not -math.pi < theta < math.pi:
                raise ParameterError(f'agent {j}: the angle must be in the open interval '
                                     f'(-180, 180) degrees, got {math.degrees(theta)!r}')
            if c != 0.0 and math.isnan(theta):
                raise ParameterError(f'agent {j} has an angle gain but no angle')
            inner = self.end_link(j) is not None and self.lead_link(j) is not None
            if not inner and (c != 0.0 or not math.isnan(theta)):
                raise ParameterError(f'agent {j} ends the chain: it has one link, no angle')
            if self.end_link(j) is None and mu_end != 0.0 or \
                    self.lead_link(j) is None and mu_lead != 0.0:
                raise ParameterError(f'agent {j}: a biased term on a link it does not have')

    def holds_angle(self, j: int) -> bool:
        """Tell whether agent ``j`` runs the angle bias (a gain and an angle)."""
        return self.gains[j - 1] != 0.0

    def shape(self) -> np.ndarray:
        """Return the desired positions of agents 1 .. n, m.

        Agent 1 is at the origin, ``z_1`` along +x, each next link turned by its agent's angle.

        Raises
        ------
        ShapeError
            If an agent that joins two links holds no angle (the shape is then not one shape:
            that angle is free), or a ring's values do not close.
        """
        free = [j for j in range(1, self.n + 1)
                if self.end_link(j) is not None and self.lead_link(j) is not None
                and not self.holds_angle(j)]
        if free:
            raise ShapeError('the angle at agent' + ('s ' if len(free) > 1 else ' ')
                             + ', '.join(map(str, free)) + ' is free (no angle gain): the '
                             'formation flexes there, so no single shape can be stable')
        heading = 0.0
        p = [0j]
        for k in range(1, self.link_count + 1):
            if k > 1:
                heading += self.angles[k - 1]     # the angle at agent k, from z_{k-1} to z_k
            z = self.distances[k - 1] * cmath.exp(1j * heading)
            p.append(p[-1] - z)                     # z_k = p_k - p_{k+1}
        if self.topology == 'ring':
            self._check_closure(p, heading)
            p = p[:-1]
        return np.array([[q.real, q.imag] for q in p])

    def _check_closure(self, p, last_heading: float) -> None:
        """Refuse ring values whose polygon does not close (:data:`CLOSURE_TOLERANCE`)."""
        perimeter = sum(self.distances)
        gap = abs(p[-1] - p[0])
        turn = cmath.phase(cmath.exp(-1j * last_heading))     # from z_n to z_1 (heading 0)
        miss = abs(cmath.phase(cmath.exp(1j * (turn - self.angles[0]))))
        if miss > 1e-6:
            raise ShapeError(f'the angle at agent 1 is {math.degrees(self.angles[0]):.6g} deg '
                             f'but the other values turn the ring by {math.degrees(turn):.6g} '
                             'deg there: they do not describe one polygon')
        if gap > CLOSURE_TOLERANCE * perimeter:
            raise ShapeError(f'the distances and angles do not close the ring: the last link '
                             f'ends {gap:.4g} m from agent 1 (a ring of {self.n} agents needs '
                             'distances and angles of one polygon; give its vertices instead)')

    def velocity(self, positions, range_bias=None):
        """Return the world-frame velocities at ``positions`` (:func:`formation_velocity_n`)."""
        return formation_velocity_n(positions, self, range_bias)

    def half_angle(self, j: int) -> Tuple[float, float]:
        """Return ``(cos, sin)`` of ``theta_j / 2``: the rotation ``W(theta_j / 2)``."""
        theta = self.angles[j - 1]
        return (math.cos(theta / 2.0), math.sin(theta / 2.0))


def roster_of_gains(gains: FormationGains) -> Roster:
    """Return the three-agent chain of the paper for agent 2's law in ``gains``.

    ``flexible`` (eq. 3flex) has no angle and no bias; ``triangle`` (eq. 3flexW3) gives
    agent 2 the gain ``c`` and the angle ``theta``; ``biased`` (eq. 3flexmu) gives agent 2
    ``mu1`` along ``zh1`` and ``mu2`` along ``zh2``.
    """
    angles, c, mu = [math.nan] * 3, [0.0] * 3, [(0.0, 0.0)] * 3
    if gains.law == 'triangle':
        angles[1], c[1] = gains.theta, gains.c
    elif gains.law == 'biased':
        mu[1] = (gains.mu1, gains.mu2)
    return Roster(3, 'chain', (gains.d1, gains.d2), tuple(angles), tuple(c), tuple(mu))


def roster_of_polygon(vertices, gain: float = 1.0, topology: str = 'ring') -> Roster:
    """Return the formation whose desired shape has these vertices, every angle held.

    Parameters
    ----------
    vertices : array_like, shape (n, 2)
        The desired positions of agents 1 .. n, m (any place and orientation: only the
        shape counts).
    gain : float
        The angle gain ``c`` of every agent that holds an angle, m/s.
    topology : str
        ``ring`` (every agent holds the angle between its two links) or ``chain`` (the
        links ``z_1 .. z_{n-1}``; the interior agents hold their angles).
    """
    p = np.asarray(vertices, dtype=float).reshape(-1, 2)
    n = len(p)
    z = p - np.roll(p, -1, axis=0)
    if topology == 'chain':
        z = z[:-1]
    d = np.hypot(z[:, 0], z[:, 1])
    heading = np.arctan2(z[:, 1], z[:, 0])
    turn = np.angle(np.exp(1j * (heading - np.roll(heading, 1))))   # z_{j-1} to z_j
    angles = [math.nan] * n
    inner = range(n) if topology == 'ring' else range(1, n - 1)
    for j in inner:
        angles[j] = float(turn[j])
    c = [gain if not math.isnan(a) else 0.0 for a in angles]
    return Roster(n, topology, tuple(float(x) for x in d), tuple(angles), tuple(c))


def _neighbour(measurements, j):
    (bx, by), r = link_from_range_bearing(*measurements[j])
    return bx, by, r


def agent_velocity(j: int, measurements: Mapping[int, Tuple[float, float]],
                   roster: Roster) -> Tuple[float, float]:
    """Return agent ``j``'s velocity command from its own measurements, in its own frame.

    Parameters
    ----------
    j : int
        The agent, 1 .. n.
    measurements : mapping
        For each neighbour of ``j`` (:meth:`Roster.neighbours`), its ``(range, bearing)``
        in the agent's own frame: m and rad.
    roster : Roster
        The formation.

    Returns
    -------
    tuple of 2 float
        The velocity command, m/s, in the agent's frame.

    Raises
    ------
    MeasurementError
        If a neighbour is missing or unexpected, or a value is unusable (kind
        ``non-finite`` also if the command overflows).
    """
    expected = roster.neighbours(j) if 1 <= j <= roster.n else None
    if expected is None:
        raise ParameterError(f'agent_id must be 1 .. {roster.n}, got {j!r}')
    if set(measurements) != set(expected):
        extra = set(measurements) - set(expected)
        raise MeasurementError(
            f'agent {j} needs measurements of {sorted(expected)}, got {sorted(measurements)}',
            'unexpected neighbour' if extra else 'missing neighbour')
    before, after = roster.before(j), roster.after(j)
    if after is None:           # the last agent of a chain: u = h_{j-1} e_{j-1}
        bx, by, r = _neighbour(measurements, before)
        e = r - roster.distances[roster.end_link(j) - 1]
        return (bx * e, by * e)
    if before is None:          # the first agent of a chain: u = -h_1 e_1, h_1 = -bearing
        bx, by, r = _neighbour(measurements, after)
        e = r - roster.distances[0]
        return (bx * e, by * e)
    return _middle_velocity(j, measurements[before], measurements[after], roster)


def _middle_velocity(j, seen_before, seen_after, roster: Roster) -> Tuple[float, float]:
    """Return the command of an agent with two links (the arithmetic of eq. 3flexW3)."""
    (x1, y1), r1 = link_from_range_bearing(*seen_before)     # h_{j-1}: towards j - 1
    (b3x, b3y), r3 = link_from_range_bearing(*seen_after)
    x2, y2 = -b3x, -b3y                                       # h_j: away from j + 1
    e1 = r1 - roster.distances[roster.end_link(j) - 1]
    e2 = r3 - roster.distances[roster.lead_link(j) - 1]
    ux, uy = x1 * e1 - x2 * e2, y1 * e1 - y2 * e2
    mu1, mu2 = roster.mu[j - 1]
    if mu1 != 0.0 or mu2 != 0.0:
        ux += mu1 * x1 + mu2 * x2
        uy += mu1 * y1 + mu2 * y2
    if roster.holds_angle(j):
        c = roster.gains[j - 1]
        ch, sh = roster.half_angle(j)
        ux += c * ((ch * x1 - sh * y1) - (ch * x2 + sh * y2))
        uy += c * ((sh * x1 + ch * y1) - (-sh * x2 + ch * y2))
    if not (math.isfinite(ux) and math.isfinite(uy)):
        raise MeasurementError(f'the command overflows: ranges {r1!r} m and {r3!r} m',
                               'non-finite')
    return (ux, uy)


def formation_velocity_n(positions, roster: Roster,
                         range_bias: Optional[Sequence[Tuple[float, float]]] = None):
    """Return the world-frame velocities of every agent of ``roster``.

    Parameters
    ----------
    positions : array_like, shape (..., n, 2)
        World positions of agents 1 .. n, m; leading axes are a batch.
    roster : Roster
        The formation.
    range_bias : sequence of (float, float), optional
        Each agent's constant bias on the range it reads of the agent before it and of the
        agent after it, m (eqs. ukib, ukjb).

    Returns
    -------
    ndarray, shape (..., n, 2)
        ``p_j' = u_j``, m/s.
    """
    p = np.asarray(positions, dtype=float)
    n, links = roster.n, roster.link_count
    z = p[..., :links, :] - np.roll(p, -1, axis=-2)[..., :links, :]
    h, norm = unit_and_norm(z)
    e = norm - np.asarray(roster.distances)
    bias = np.zeros((n, 2)) if range_bias is None else np.asarray(range_bias, dtype=float)
    u = np.zeros_like(p)
    for j in range(1, n + 1):
        end, lead = roster.end_link(j), roster.lead_link(j)
        if end is not None:
            u[..., j - 1, :] += h[..., end - 1, :] * (e[..., end - 1] + bias[j - 1, 0])[..., None]
        if lead is not None:
            u[..., j - 1, :] -= h[..., lead - 1, :] * (e[..., lead - 1]
                                                       + bias[j - 1, 1])[..., None]
        u[..., j - 1, :] += _extra(j, roster, h, end, lead)
    return u


def _extra(j: int, roster: Roster, h, end, lead):
    """Return agent ``j``'s angle bias and biased terms, world frame, batch."""
    out = 0.0
    if end is None or lead is None:
        return out
    hb, ha = h[..., end - 1, :], h[..., lead - 1, :]
    mu1, mu2 = roster.mu[j - 1]
    out = out + mu1 * hb + mu2 * ha
    if roster.holds_angle(j):
        ch, sh = roster.half_angle(j)
        half = np.array([[ch, -sh], [sh, ch]])
        out = out + roster.gains[j - 1] * (hb @ half.T - ha @ half)
    return out
