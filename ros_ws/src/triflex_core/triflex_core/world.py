"""The simulated world: true positions, local frames and range/bearing sensors.

Pure NumPy, no ROS.  Agent ``i`` sees a point ``p`` of the world at
``y = R_i p + tau_i`` (the Lemma after eq. 3flexW of Garcia de Marina et al.,
IFAC 2017), so the relative position of neighbour ``j`` in agent ``i``'s frame
is ``R_i (p_j - p_i)``; its range is the norm and its bearing the angle from
the local x axis.  A velocity command ``u_i`` given in the local frame moves
the agent at ``R_i^T u_i`` in the world (eq. pdyn1, ``p_i' = u_i`` in world
terms).  Integration is explicit Euler with a fixed step.

Robots (:class:`RobotModel`, docs/robots.md): an agent is a holonomic point (the
paper's) or a unicycle with a heading; a unicycle's position here is the point it controls,
``lookahead`` ahead of its axle centre (:mod:`triflex_core.kinematics`), its frame is its
body frame (x forward along the heading, y left: ``R_i = R(-psi_i)``, turning with it), its
command is ``(v, omega)`` and it moves by the unicycle's Euler step.  Each robot's speed
limits are enforced as physics (a command above them is scaled down, direction or
curvature kept).  The sensors see the neighbours' controlled points (``sense='controlled'``,
exact for the law) or their axle centres (``sense='axle'``, what a range/bearing sensor
on the robot sees: from its own axle centre).

Units: metres, radians, seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from triflex_core.control import rotation, wrap_angle
from triflex_core.formation import Graph
from triflex_core.kinematics import (HOLONOMIC, KINEMATICS, UNICYCLE, saturate_twist_scalar,
                                     saturate_velocity_scalar)

__all__ = [
    'WorldError', 'LocalFrame', 'SensorModel', 'World', 'LINKS', 'random_frames',
    'RobotModel', 'SENSED_POINTS', 'random_headings',
]

#: What the sensors see of a neighbour: its controlled point (exact) or its axle centre.
SENSED_POINTS = ('controlled', 'axle')

#: The paper's three agents on a chain, the default graph.
PAPER_GRAPH = Graph(3, 'chain')
#: The measured (agent, neighbour) pairs of the paper's three agents, in the order of
#: ``SensorModel.range_bias``: agent 1 of 2, agent 2 of 1, agent 2 of 3, agent 3 of 2
#: (any graph: :attr:`Graph.measured_pairs <triflex_core.formation.Graph.measured_pairs>`).
LINKS = PAPER_GRAPH.measured_pairs


class WorldError(ValueError):
    """A simulator parameter is outside its domain."""


@dataclass(frozen=True)
class LocalFrame:
    """An agent's frame: ``y = R(angle) p + translation``.

    Parameters
    ----------
    angle : float
        Rotation from the world frame to the local frame, rad.
    translation : tuple of float
        ``tau_i``, m.
    """

    angle: float = 0.0
    translation: Tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        values = (self.angle,) + tuple(self.translation)
        if len(values) != 3 or not all(math.isfinite(float(v)) for v in values):
            raise WorldError(f'a frame needs a finite angle and 2-D translation, got {values!r}')

    @property
    def matrix(self) -> np.ndarray:
        """``R_i``, shape (2, 2)."""
        return rotation(self.angle)

    def point_to_local(self, p) -> np.ndarray:
        """Return a world point in this frame, m."""
        return self.matrix @ np.asarray(p, float) + np.asarray(self.translation, float)

    def vector_to_local(self, v) -> np.ndarray:
        """Return a world vector (difference of points, velocity) in this frame."""
        return self.matrix @ np.asarray(v, float)

    def vector_to_world(self, v) -> np.ndarray:
        """Return a vector of this frame in the world: ``R_i^T v``."""
        return self.matrix.T @ np.asarray(v, float)


def random_frames(seed: int, max_translation: float = 50.0, n: int = 3
                  ) -> Tuple[LocalFrame, ...]:
    """``n`` frames with uniformly drawn rotations and translations.

    Parameters
    ----------
    seed : int
        Seed of NumPy's default generator.
    max_translation : float
        Each translation component is uniform in ``[-max, max]``, m.
    n : int
        How many (agent by agent: the first three are the same for any ``n``).
    """
    rng = np.random.default_rng(seed)
    return tuple(LocalFrame(float(rng.uniform(-math.pi, math.pi)),
                            tuple(float(x)
                                  for x in rng.uniform(-max_translation, max_translation, 2)))
                 for _ in range(n))


@dataclass(frozen=True)
class RobotModel:
    """One robot's kinematics and the limits physics puts on it.

    Parameters
    ----------
    kind : str
        ``holonomic`` (``p' = u``) or ``unicycle``.
    lookahead : float
        Unicycle: ``l``, m, ``> 0``.
    max_speed : float
        ``|u|`` (holonomic) or ``|v|`` (unicycle) at most this, m/s; 0 for no limit.
    max_turn_rate : float
        Unicycle: ``|omega|`` at most this, rad/s; 0 for no limit.
    """

    kind: str = HOLONOMIC
    lookahead: float = 0.2
    max_speed: float = 0.0
    max_turn_rate: float = 0.0

    def __post_init__(self):
        if self.kind not in KINEMATICS:
            raise WorldError(f'a robot is one of {", ".join(KINEMATICS)}, got {self.kind!r}')
        for name in ('lookahead', 'max_speed', 'max_turn_rate'):
            value = float(getattr(self, name))
            if not math.isfinite(value) or value < 0.0 or (name == 'lookahead' and value == 0.0):
                raise WorldError(f'{name} must be finite and '
                                 f'{"> 0" if name == "lookahead" else ">= 0"}, got {value!r}')
            object.__setattr__(self, name, value)

    @property
    def unicycle(self) -> bool:
        return self.kind == UNICYCLE

    @property
    def limited(self) -> bool:
        return self.max_speed > 0.0 or (self.unicycle and self.max_turn_rate > 0.0)

    def limit(self, a: float, b: float) -> Tuple[float, float]:
        """Return a command ``(ux, uy)`` or ``(v, omega)`` within this robot's limits."""
        if self.unicycle:
            return saturate_twist_scalar(a, b, self.max_speed, self.max_turn_rate)
        return saturate_velocity_scalar(a, b, self.max_speed)


def random_headings(seed: int, n: int = 3) -> Tuple[float, ...]:
    """``n`` headings uniform in ``[-pi, pi)`` rad from NumPy's generator seeded ``seed``.

    The first three are the same for any ``n``.
    """
    rng = np.random.default_rng(seed)
    return tuple(float(x) for x in rng.uniform(-math.pi, math.pi, n))


@dataclass
class SensorModel:
    """Range/bearing sensor errors, all seeded.

    Parameters
    ----------
    range_noise_std : float
        Standard deviation of additive Gaussian range noise, m, ``>= 0``.
    bearing_noise_std : float
        Standard deviation of additive Gaussian bearing noise, rad, ``>= 0``.
    range_bias : sequence of float
        Constant range bias of each measured pair in the order of the world's
        ``graph.measured_pairs`` (:data:`LINKS` for three agents), m: the sensor bias of
        eqs. ukib and ukjb (agent ``i`` reads ``|z_k| + mu_k``).
    seed : int
        Seed of the noise generator.
    """

    range_noise_std: float = 0.0
    bearing_noise_std: float = 0.0
    range_bias: Sequence[float] = (0.0, 0.0, 0.0, 0.0)
    seed: int = 0
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self):
        for name in ('range_noise_std', 'bearing_noise_std'):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0.0):
                raise WorldError(f'{name} must be finite and >= 0, got {value!r}')
        bias = tuple(float(b) for b in self.range_bias)
        if not all(math.isfinite(b) for b in bias):
            raise WorldError(f'range_bias needs finite values, got {bias!r}')
        self.range_bias = bias
        self._rng = np.random.default_rng(self.seed)
        self._active = self.noisy or any(bias)

    @property
    def noisy(self) -> bool:
        """Whether any random noise is drawn."""
        return self.range_noise_std > 0.0 or self.bearing_noise_std > 0.0

    def corrupt(self, link: int, rng_true: float, bearing_true: float) -> Tuple[float, float]:
        """Measured ``(range, bearing)`` of link number ``link``; range >= 0."""
        if not self._active:
            return rng_true, bearing_true
        rng_m = rng_true + self.range_bias[link]
        bearing = bearing_true
        if self.range_noise_std > 0.0:
            rng_m += self._rng.normal(0.0, self.range_noise_std)
        if self.bearing_noise_std > 0.0:
            bearing += self._rng.normal(0.0, self.bearing_noise_std)
        # A range sensor reports a distance: never below zero.
        return max(rng_m, 0.0), wrap_angle(bearing)


class World:
    """True state of the agents and their sensors.

    Parameters
    ----------
    positions : array_like, shape (n, 2)
        Initial world positions of agents 1 .. n, m.
    frames : sequence of n LocalFrame
        Each agent's frame.
    dt : float
        Integration step, s, ``> 0``.
    sensors : SensorModel, optional
        Sensor errors; none by default.
    robots : sequence of n RobotModel, optional
        Each agent's robot; holonomic without limits by default.  A unicycle's
        ``positions`` are its controlled points, its frame is its body frame (its entry in
        ``frames`` is not used) and its commands are ``(v, omega)``.
    headings : sequence of n float, optional
        Initial headings, rad (read for unicycles; 0 by default).
    sense : str
        ``controlled`` (the sensors see the neighbours' controlled points) or ``axle``
        (their axle centres, from the measuring robot's own axle centre).
    graph : Graph, optional
        Who measures whom (:class:`triflex_core.formation.Graph`); the paper's three agents
        on a chain by default.

    Attributes
    ----------
    positions : ndarray, shape (n, 2)
        The controlled points (a holonomic robot's position), m.
    headings : ndarray, shape (n,)
        Headings, rad, not wrapped (0 for a holonomic robot).
    axles : ndarray, shape (n, 2)
        Axle centres, m (a holonomic robot's position).
    """

    def __init__(self, positions, frames: Sequence[LocalFrame], dt: float,
                 sensors: Optional[SensorModel] = None,
                 robots: Optional[Sequence[RobotModel]] = None,
                 headings: Optional[Sequence[float]] = None, sense: str = 'controlled',
                 graph: Graph = PAPER_GRAPH):
        self.graph = graph
        n = self.n = graph.n
        p = np.array(positions, dtype=float).reshape(-1)
        if p.shape != (2 * n,) or not np.all(np.isfinite(p)):
            raise WorldError(f'positions must be {2 * n} finite numbers (x1 y1 .. x{n} y{n}), '
                             f'got {positions!r}')
        if len(frames) != n:
            raise WorldError(f'need {n} frames, got {len(frames)}')
        if not (math.isfinite(dt) and dt > 0.0):
            raise WorldError(f'dt must be finite and > 0 s, got {dt!r}')
        self.positions = p.reshape(n, 2)
        self.frames = tuple(frames)
        self.dt = float(dt)
        self.sensors = sensors if sensors is not None else SensorModel(
            range_bias=(0.0,) * len(graph.measured_pairs))
        self._pairs = graph.measured_pairs
        if len(self.sensors.range_bias) != len(self._pairs):
            raise WorldError(f'range_bias needs {len(self._pairs)} values (pairs '
                             f'{self._pairs}), got {len(self.sensors.range_bias)}')
        self.step_count = 0
        self._rotations = np.stack([f.matrix for f in self.frames])
        self._cs = [(math.cos(f.angle), math.sin(f.angle)) for f in self.frames]
        self.robots = tuple(robots) if robots is not None else (RobotModel(),) * n
        if len(self.robots) != n:
            raise WorldError(f'need {n} robots, got {len(self.robots)}')
        if sense not in SENSED_POINTS:
            raise WorldError(f'sense must be one of {", ".join(SENSED_POINTS)}, got {sense!r}')
        self.sense = sense
        h = np.zeros(n) if headings is None else np.array(headings, dtype=float).reshape(-1)
        if h.shape != (n,) or not np.all(np.isfinite(h)):
            raise WorldError(f'headings must be {n} finite numbers (rad), got {headings!r}')
        self.headings = np.where([r.unicycle for r in self.robots], h, 0.0)
        self._unicycles = [k for k, r in enumerate(self.robots) if r.unicycle]
        #: Plain points without limits: the paper's model, stepped as before.
        self._plain = not self._unicycles and not any(r.limited for r in self.robots)
        self.axles = self.positions.copy()
        for k in self._unicycles:
            self.axles[k] = self._axle(k)

    def _axle(self, k: int) -> np.ndarray:
        """Return the axle centre of unicycle ``k`` (index from 0) from its controlled point."""
        ell, psi = self.robots[k].lookahead, float(self.headings[k])
        q = self.positions[k]
        return np.array([q[0] - ell * math.cos(psi), q[1] - ell * math.sin(psi)])

    def frame_cs(self, k: int) -> Tuple[float, float]:
        """``(cos, sin)`` of the rotation from the world to agent ``k``'s frame (from 0) now."""
        if self.robots[k].unicycle:        # the body frame: R(-psi)
            psi = float(self.headings[k])
            return math.cos(psi), -math.sin(psi)
        return self._cs[k]

    def measure(self) -> Dict[int, List[Tuple[int, float, float]]]:
        """Every agent's measurements of its neighbours in its own frame.

        Returns
        -------
        dict
            ``{agent: [(neighbour, range_m, bearing_rad), ...]}``, the
            neighbours in the order of ``graph.neighbours``.
        """
        out: Dict[int, List[Tuple[int, float, float]]] = {i: [] for i in self.graph.agents}
        p = (self.axles if self.sense == 'axle' else self.positions).tolist()
        cs = self._cs if self._plain else [self.frame_cs(k) for k in range(self.n)]
        for link, (i, j) in enumerate(self._pairs):
            # R_i (p_j - p_i), in scalars: this runs every step
            c, s = cs[i - 1]
            dx, dy = p[j - 1][0] - p[i - 1][0], p[j - 1][1] - p[i - 1][1]
            x, y = c * dx - s * dy, s * dx + c * dy
            out[i].append((j,) + self.sensors.corrupt(link, math.hypot(x, y), math.atan2(y, x)))
        return out

    def world_velocities(self, local_commands) -> np.ndarray:
        """World velocities ``R_i^T u_i`` of local commands, shape (n, 2)."""
        u = np.asarray(local_commands, dtype=float).reshape(self.n, 2)
        return np.einsum('kji,kj->ki', self._rotations, u)

    def limited(self, commands) -> List[Tuple[float, float]]:
        """Each robot's command within its limits (what physics lets it do)."""
        return [r.limit(float(a), float(b)) for r, (a, b) in zip(
            self.robots, np.asarray(commands, dtype=float).reshape(self.n, 2).tolist())]

    def step(self, local_commands) -> np.ndarray:
        """Advance one Euler step with each agent's command.

        A holonomic robot's command is its velocity in its frame, m/s; a unicycle's is
        ``(v, omega)``, m/s and rad/s.  Commands above a robot's limits are scaled down
        (:meth:`RobotModel.limit`).  Returns the new positions, shape (n, 2).
        """
        if self._plain:
            self.positions = self.positions + self.dt * self.world_velocities(local_commands)
            self.axles = self.positions
            self.step_count += 1
            return self.positions
        commands = self.limited(local_commands)
        points = [k for k in range(self.n) if k not in self._unicycles]
        new = self.positions.copy()
        if points:
            u = np.zeros((self.n, 2))
            u[points] = np.array(commands)[points]
            new[points] = (self.positions + self.dt * self.world_velocities(u))[points]
        axles = new.copy()
        for k in self._unicycles:
            # triflex_core.kinematics.unicycle_step, in scalars
            v, omega = commands[k]
            psi = float(self.headings[k])
            ax = self.axles[k][0] + (self.dt * v) * math.cos(psi)
            ay = self.axles[k][1] + (self.dt * v) * math.sin(psi)
            psi = psi + self.dt * omega
            self.headings[k] = psi
            ell = self.robots[k].lookahead
            axles[k] = (ax, ay)
            new[k] = (ax + ell * math.cos(psi), ay + ell * math.sin(psi))
        self.positions = new
        self.axles = axles
        self.step_count += 1
        return self.positions
