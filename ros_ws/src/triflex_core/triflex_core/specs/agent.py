"""Parameter specs as plain data, and the one check of a value against its spec (no ROS).

Every triflex parameter is described once by a :class:`ParamSpec`: name, default (its type
is the parameter's type), unit, meaning, allowed values and whether it is fixed once the node
runs (``read_only``).  The nodes declare these specs (:mod:`triflex_ros.params` turns
each into a ``ParameterDescriptor``), the scenario tools check files against them and
``tools/gen_param_docs.py`` writes ``docs/parameters.md`` from them, so the descriptor,
the refusal at start-up, the refusal by ``set_parameters`` and the documentation cannot
disagree.  This module holds the agent's specs; the simulator's and the monitor's are in
``triflex_core.specs.simulator``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, Mapping, Optional, Tuple

from triflex_core.control import MAX_DISTANCE, MAX_GAIN, FormationGains, ParameterError
from triflex_core.formation import TOPOLOGIES, Graph
from triflex_core.kinematics import HOLONOMIC, KINEMATICS
from triflex_core.laws import LAWS

__all__ = ['LINK_QOS_KINDS', 'MODE_LINK_QOS', 'link_qos_of', 'RELAY_SPECS',
           'ParamSpec', 'AGENT_SPECS', 'GAIN_NAMES', 'LIMIT_NAMES', 'MAX_LOOKAHEAD',
           'MAX_LIMIT', 'MAX_AGENTS', 'PER_KINDS', 'gains_from', 'by_name', 'coerce',
           'per_agent_problem', 'expand_per_agent', 'graph_specs']

#: Largest look-ahead distance accepted, m.
MAX_LOOKAHEAD = 100.0
#: Largest speed (m/s) or turn rate (rad/s) limit accepted.
MAX_LIMIT = 1.0e4
#: Most agents in one formation.
MAX_AGENTS = 100
#: How an array parameter's length follows the formation (:attr:`ParamSpec.per`): one value
#: per ``agent``, an ``xy`` pair per agent, one value per measured ``pair`` (agent,
#: neighbour), in the order of :attr:`~triflex_core.formation.Graph.measured_pairs`.
PER_KINDS = ('agent', 'xy', 'pair')

#: The link QoS kinds (``link_qos`` of the agents and the simulator): ``reliable``, or
#: ``sensor_data`` (best effort, keep last 1); the profiles are in triflex_ros.interface.
LINK_QOS_KINDS = ('reliable', 'sensor_data')
#: The one choice of link QoS per simulator mode (docs/architecture.md, QoS): lockstep
#: waits for every answer, so it needs every sample; a free-running formation is better
#: served by the newest sample than by a late copy of an old one.
MODE_LINK_QOS = {'lockstep': 'reliable', 'free': 'sensor_data'}


def link_qos_of(mode: str, kind: str = '') -> str:
    """Return the link QoS kind of a run.

    That is ``kind`` (the simulator's ``link_qos``) unless it is ``auto`` (or empty), else
    the mode's (:data:`MODE_LINK_QOS`).

    Raises
    ------
    ValueError
        For an unknown mode or kind, and for lockstep on ``sensor_data`` links (a step
        whose sample is lost would wait for a resend).
    """
    if mode not in MODE_LINK_QOS:
        raise ValueError(f"mode must be one of {', '.join(MODE_LINK_QOS)}, got {mode!r}")
    kind = MODE_LINK_QOS[mode] if kind in ('', 'auto') else kind
    if kind not in LINK_QOS_KINDS:
        raise ValueError(f"link_qos must be one of {', '.join(LINK_QOS_KINDS)}, got {kind!r}")
    if mode == 'lockstep' and kind != 'reliable':
        raise ValueError(f"lockstep needs link_qos 'reliable', got {kind!r}")
    return kind


#: Type names of parameter values (those of rcl_interfaces/msg/ParameterType).
_TYPES = {bool: 'bool', int: 'integer', float: 'double', str: 'string'}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: default, unit, meaning and allowed values.

    Parameters
    ----------
    name : str
        Parameter name.
    default : bool, int, float, str or list
        Default value; its type is the parameter's type (a list takes the type of its
        first element, so it must not be empty).
    unit : str
        Unit ('' for none).
    description : str
        What it means.
    bounds : tuple, optional
        ``(low, high)`` range of a number, or of every element of a number array.
    open_low, open_high : bool
        Whether ``low`` (``high``) itself is excluded: ``d1`` is in ``(0, 1e4]`` m.
    choices : tuple of str, optional
        Allowed values of a string, or of every element of a string array.
    length : int, optional
        Required length of an array.
    read_only : bool
        Whether it is fixed once the node runs (start-up overrides still apply).
    allow_nan : bool
        Whether NaN is accepted, meaning "not set".
    per : str
        ``''``, or how its length follows the formation's size (:data:`PER_KINDS`); checked
        against the graph by :func:`per_agent_problem`, not by :meth:`check`.
    broadcast : bool
        With ``per``: whether one value (one pair for ``xy``) stands for every agent.
    """

    name: str
    default: Any
    unit: str
    description: str
    bounds: Optional[Tuple[float, float]] = None
    open_low: bool = False
    open_high: bool = False
    choices: Optional[Tuple[str, ...]] = None
    length: Optional[int] = None
    read_only: bool = False
    allow_nan: bool = False
    per: str = ''
    broadcast: bool = True

    @property
    def type_name(self) -> str:
        """``bool``, ``integer``, ``double``, ``string`` or one of them with ``_array``."""
        if isinstance(self.default, (list, tuple)):
            return _TYPES[type(self.default[0])] + '_array'
        return _TYPES[type(self.default)]

    @property
    def is_number(self) -> bool:
        return self.type_name.split('_')[0] in ('integer', 'double')

    def closed_bounds(self) -> Optional[Tuple[float, float]]:
        """Return the bounds as a closed interval of doubles.

        An open end moves to the next double inside, so ``(0, 1e4]`` is
        ``[5e-324, 1e4]``, exactly the same set of doubles.  What a
        ``FloatingPointRange`` descriptor can hold.
        """
        if self.bounds is None:
            return None
        low, high = (float(b) for b in self.bounds)
        if self.open_low:
            low = math.nextafter(low, math.inf)
        if self.open_high:
            high = math.nextafter(high, -math.inf)
        return low, high

    def range_text(self) -> str:
        """Return the allowed values in words, as refusals and the docs print them."""
        parts = []
        if self.bounds is not None:
            lo, hi = (str(b) if type(b) is int else f'{b:g}' for b in self.bounds)
            text = f'{"(" if self.open_low else "["}{lo}, {hi}{")" if self.open_high else "]"}'
            parts.append(text + (f' {self.unit}' if self.unit else ''))
        if self.choices is not None:
            parts.append('one of ' + ', '.join(self.choices))
        if self.allow_nan:
            parts.append('or nan for none')
        if self.length is not None:
            parts.append(f'{self.length} values')
        if self.per:
            each = {'agent': 'one per agent', 'xy': 'x y of each agent',
                    'pair': 'one per measured (agent, neighbour) pair'}[self.per]
            parts.append(each + (' or one for all' if self.broadcast and self.per != 'xy'
                                 else ' or one x y for all' if self.broadcast else ''))
        return '; '.join(parts) if parts else 'any'

    def check(self, value) -> Optional[str]:
        """Why ``value`` is refused, or None if it is accepted.

        ``value`` is what a node would hold: an integer given for a floating-point
        parameter counts as that number (see :func:`coerce`).
        """
        where = f'parameter {self.name!r}'
        value = coerce(self, value)
        want = self.type_name
        is_array = want.endswith('_array')
        if is_array != isinstance(value, (list, tuple)):
            return f'{where} must be {_article(want)}, got {value!r}; allowed: {self.range_text()}'
        values = list(value) if is_array else [value]
        element = want.split('_')[0]
        for v in values:
            if _TYPES.get(type(v)) != element:
                return (f'{where} must be {_article(want)}, got {value!r}; '
                        f'allowed: {self.range_text()}')
        if self.length is not None and len(values) != self.length:
            return f'{where} needs {self.length} values, got {len(values)}'
        if self.choices is not None and any(v not in self.choices for v in values):
            return f'{where} must be one of {", ".join(self.choices)}, got {value!r}'
        if self.is_number:
            for v in values:
                if self.allow_nan and isinstance(v, float) and math.isnan(v):
                    continue
                if isinstance(v, float) and not math.isfinite(v):     # an int always is
                    return f'{where} must be finite, got {v!r}'
                if self.bounds is not None:
                    lo, hi = self.closed_bounds()
                    if not lo <= v <= hi:
                        return f'{where} must be in {self.range_text()}, got {v!r}'
        return None


def _article(type_name: str) -> str:
    return {'bool': 'a bool', 'integer': 'an integer', 'double': 'a number',
            'string': 'a string', 'bool_array': 'a list of bools',
            'integer_array': 'a list of integers', 'double_array': 'a list of numbers',
            'string_array': 'a list of strings'}[type_name]


def coerce(spec: ParamSpec, value):
    """Return an integer (or list of integers) given for a floating-point parameter as floats.

    Any other value comes back unchanged (``-p d1:=30`` means 30.0 m), and so does an
    integer too large for a float (the check then refuses it for its type).
    """
    try:
        if spec.type_name == 'double' and type(value) is int:
            return float(value)
        if (spec.type_name == 'double_array' and isinstance(value, (list, tuple))
                and value and all(type(v) is int for v in value)):
            return [float(v) for v in value]
    except OverflowError:
        pass
    return value


def _per_count(spec: ParamSpec, graph: Graph) -> int:
    return {'agent': graph.n, 'xy': 2 * graph.n, 'pair': len(graph.measured_pairs)}[spec.per]


def per_agent_problem(spec: ParamSpec, value, graph: Graph) -> Optional[str]:
    """Why an array's length does not suit the formation ``graph``, or None.

    A parameter with :attr:`ParamSpec.per` has one entry (or ``xy`` pair) per agent or per
    measured pair, or, where it ``broadcast`` s, one for all; ``vertices`` may also be its
    default ``[nan]`` (not given).
    """
    if not spec.per or not isinstance(value, (list, tuple)):
        return None
    want = _per_count(spec, graph)
    one = 2 if spec.per == 'xy' else 1
    if len(value) == want or (spec.broadcast and len(value) == one):
        return None
    if spec.allow_nan and len(value) == 1 and isinstance(value[0], float) \
            and math.isnan(value[0]):
        return None
    what = {'agent': f'{graph.n} agents', 'xy': f'{graph.n} agents (x y each)',
            'pair': f'{want} measured pairs of {graph.n} agents'}[spec.per]
    also = f' or {one} for all' if spec.broadcast else ''
    return (f'parameter {spec.name!r} needs {want} values for {what} on a '
            f'{graph.topology}{also}, got {len(value)}')


def expand_per_agent(specs, values: Mapping[str, Any], graph: Graph) -> Dict[str, Any]:
    """Return ``values`` with each per-agent array checked and one-for-all ones repeated.

    Raises
    ------
    ParameterError
        The first array whose length does not suit ``graph`` (:func:`per_agent_problem`).
    """
    out = dict(values)
    for spec in specs:
        if not spec.per or spec.name not in values:
            continue
        problem = per_agent_problem(spec, values[spec.name], graph)
        if problem is not None:
            raise ParameterError(problem)
        value, want = list(values[spec.name]), _per_count(spec, graph)
        if len(value) < want and spec.broadcast:
            value = value * (want // len(value))
        out[spec.name] = value
    return out


def by_name(specs) -> Dict[str, ParamSpec]:
    """``{name: spec}``."""
    return {s.name: s for s in specs}


def graph_specs(who: str):
    """Return the specs of ``agents`` and ``topology``, which every node of a formation reads."""
    return (
        ParamSpec('agents', 3, '', 'Number of agents in the formation, the nodes agent1 .. '
                  f'agent<agents> ({who}); the same on every node', bounds=(2, MAX_AGENTS),
                  read_only=True),
        ParamSpec('topology', 'chain', '', 'The graph: chain (agent k measures k - 1 and '
                  'k + 1; links z_k = p_k - p_{k+1}) or ring (the chain closed: agent n '
                  'measures agent 1, z_n = p_n - p_1); the same on every node',
                  choices=TOPOLOGIES, read_only=True),
    )


AGENT_SPECS = graph_specs('the agent measures its neighbours among them') + (
    ParamSpec('agent_id', 1, '', 'Which agent this node is: 1 .. agents',
              bounds=(1, MAX_AGENTS), read_only=True),
    ParamSpec('d1', 30.0, 'm', 'Desired length of link z1 = p1 - p2 (scale_free: the '
              "polygon's size)",
              bounds=(0.0, MAX_DISTANCE), open_low=True),
    ParamSpec('d2', 10.0, 'm', 'Desired length of link z2 = p2 - p3',
              bounds=(0.0, MAX_DISTANCE), open_low=True),
    ParamSpec('law', 'triangle', '', "The law (docs/formations.md). Three agents: agent 2's "
              'law flexible (eq. 3flex), biased (eq. 3flexmu) or triangle (eq. 3flexW3); '
              'agents 1 and 3 always run eq. 3flex.  Any number: distance (every link its '
              'length, every corner of vertices its angle) or scale_free (a ring: the '
              "shape of vertices at the size d1)", choices=LAWS),
    ParamSpec('c', 1.0, 'm/s', 'Gain c of the angle bias: the triangle law (eq. 3flexW3), '
              "and every corner's in the distance and scale_free laws",
              bounds=(-MAX_GAIN, MAX_GAIN)),
    ParamSpec('vertices', [math.nan], 'm', 'The desired shape of the distance and '
              'scale_free laws: x1 y1 .. xn yn (its place and orientation do not count); '
              'nan: none (the paper\'s laws take d1, d2, theta_deg)',
              bounds=(-MAX_DISTANCE, MAX_DISTANCE), allow_nan=True, per='xy',
              broadcast=False),
    ParamSpec('shape_gain', 1.0, '1/s', 'scale_free: gain k of the corner term',
              bounds=(0.0, MAX_GAIN), open_low=True),
    ParamSpec('scale_gain', 0.3, '1/s', 'scale_free: signed gain g of the one distance '
              '(d1, held by agents 1 and 2); its sign that holds a polygon depends on the '
              'polygon: scripts/check.sh suggests one', bounds=(-MAX_GAIN, MAX_GAIN)),
    ParamSpec('mu1', 0.0, 'm/s', 'Bias mu1 of the biased law (eq. 3flexmu)',
              bounds=(-MAX_GAIN, MAX_GAIN)),
    ParamSpec('mu2', 0.0, 'm/s', 'Bias mu2 of the biased law (eq. 3flexmu)',
              bounds=(-MAX_GAIN, MAX_GAIN)),
    ParamSpec('theta_deg', 60.0, 'deg', 'Desired signed angle from z1 to z2 (triangle law)',
              bounds=(-180.0, 180.0), open_low=True, open_high=True),
    ParamSpec('kinematics', HOLONOMIC, '', 'The robot: holonomic (a point, p\' = u; publishes '
              'twist.linear.x, y) or unicycle (a differential-drive base: controls the point '
              'lookahead ahead of its axle and publishes v = u_x as twist.linear.x, '
              'omega = u_y / lookahead as twist.angular.z); docs/robots.md',
              choices=KINEMATICS, read_only=True),
    ParamSpec('lookahead', 0.2, 'm', 'Unicycle: distance l of the controlled point ahead of '
              'the axle centre', bounds=(0.0, MAX_LOOKAHEAD), open_low=True, read_only=True),
    ParamSpec('max_speed', 0.0, 'm/s', 'Speed limit applied before publishing: holonomic, '
              '|u| (direction kept); unicycle, |v| (curvature kept); 0 for none',
              bounds=(0.0, MAX_LIMIT)),
    ParamSpec('max_turn_rate', 0.0, 'rad/s', 'Unicycle: turn-rate limit |omega| applied before '
              'publishing (curvature kept); 0 for none', bounds=(0.0, MAX_LIMIT)),
    ParamSpec('watchdog_timeout', 1.0, 's', 'Command zero velocity (stamped -1 s, never an '
              'answer to a measurement) when no usable measurement came for this long since '
              'the last one, in steady wall time (it runs while a simulated clock stands '
              'still); 0 disables',
              bounds=(0.0, 3600.0), read_only=True),
    ParamSpec('rejoin_after', 0.0, 's', 'End the node with exit status 5 when no usable '
              'measurement came for this long (steady wall time) after one had: its link to '
              'the simulator is gone for good (a secure member whose connection dropped: Fast '
              'DDS 2.14 takes it back only from a new process), and scripts/node.sh starts it '
              'again; 0: never (scripts/node.sh --network secure sets 5)',
              bounds=(0.0, 3600.0), read_only=True),
    ParamSpec('join_within', 0.0, 's', 'End the node with exit status 5 when no usable '
              'measurement came within this long (steady wall time) after it started: a '
              'secure member whose connection came up and carried nothing never joins, and '
              'scripts/node.sh starts it again as a new process; 0: never (scripts/node.sh '
              '--network secure sets 30)', bounds=(0.0, 3600.0), read_only=True),
    ParamSpec('max_age', 1.0, 's', "Drop a measurement stamped more than this before the "
              "node's now; 0 disables", bounds=(0.0, 3600.0), read_only=True),
    ParamSpec('max_future', 0.5, 's', "Drop a measurement stamped more than this after the "
              "node's now; 0 disables", bounds=(0.0, 3600.0), read_only=True),
    ParamSpec('link_qos', 'reliable', '', 'QoS of range_bearing and cmd_vel: reliable '
              '(lockstep) or sensor_data (best effort, keep last 1: free mode); it must be the '
              "simulator's (the two never connect otherwise): scripts/run.sh and "
              "scripts/node.sh set it from the scenario's mode", choices=LINK_QOS_KINDS,
              read_only=True),
)

#: The agent parameters that make up :class:`~triflex_core.control.FormationGains`
#: (they may change while the formation runs).
GAIN_NAMES = ('d1', 'd2', 'law', 'c', 'mu1', 'mu2', 'theta_deg', 'vertices', 'shape_gain',
              'scale_gain')
#: The agent's speed limits (they may change while the formation runs).
LIMIT_NAMES = ('max_speed', 'max_turn_rate')


def gains_from(values: Mapping[str, Any]) -> FormationGains:
    """Build FormationGains from agent parameter values (theta in degrees).

    Raises
    ------
    triflex_core.control.ParameterError
        If a value is outside the law's domain.
    """
    return FormationGains(d1=values['d1'], d2=values['d2'], law=values['law'], c=values['c'],
                          mu1=values['mu1'], mu2=values['mu2'],
                          theta=math.radians(values['theta_deg']))


#: Parameters of the relay to a base that takes an unstamped Twist (triflex_agents.relay_node).
RELAY_SPECS = graph_specs('the relay passes on one agent of')[:1] + (
    ParamSpec('agent_id', 1, '', "Whose commands to pass on: agent<agent_id>/cmd_vel",
              bounds=(1, MAX_AGENTS), read_only=True),
    ParamSpec('timeout', 0.5, 's', 'Send one zero Twist when no command came for this long '
              'after one that was not zero (steady wall time; an agent that died cannot send '
              "its own watchdog's stop); 0 disables", bounds=(0.0, 3600.0), read_only=True),
    ParamSpec('link_qos', 'reliable', '', "QoS of the agent's cmd_vel, as the agent's "
              "link_qos (scripts/node.sh sets it from the scenario's mode)",
              choices=LINK_QOS_KINDS, read_only=True),
)
