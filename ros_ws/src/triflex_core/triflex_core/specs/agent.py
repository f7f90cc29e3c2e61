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

from triflex_core.control import LAWS, MAX_DISTANCE, MAX_GAIN, FormationGains
from triflex_core.kinematics import HOLONOMIC, KINEMATICS

__all__ = ['LINK_QOS_KINDS', 'MODE_LINK_QOS', 'link_qos_of', 'RELAY_SPECS',
           'ParamSpec', 'AGENT_SPECS', 'GAIN_NAMES', 'LIMIT_NAMES', 'MAX_LOOKAHEAD',
           'MAX_LIMIT', 'gains_from', 'by_name', 'coerce']

#: Largest look-ahead distance accepted, m.
MAX_LOOKAHEAD = 100.0
#: Largest speed (m/s) or turn rate (rad/s) limit accepted.
MAX_LIMIT = 1.0e4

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


def by_name(specs) -> Dict[str, ParamSpec]:
    """``{name: spec}``."""
    return {s.name: s for s in specs}


AGENT_SPECS = (
    ParamSpec('agent_id', 1, '', 'Which agent this node is: 1, 2 or 3', bounds=(1, 3),
              read_only=True),
    ParamSpec('d1', 30.0, 'm', 'Desired length of link z1 = p1 - p2',
              bounds=(0.0, MAX_DISTANCE), open_low=True),
    ParamSpec('d2', 10.0, 'm', 'Desired length of link z2 = p2 - p3',
              bounds=(0.0, MAX_DISTANCE), open_low=True),
    ParamSpec('law', 'triangle', '', "Agent 2's law: flexible (eq. 3flex), biased "
              '(eq. 3flexmu), triangle (eq. 3flexW3); agents 1 and 3 always run eq. 3flex',
              choices=LAWS),
    ParamSpec('c', 1.0, 'm/s', 'Gain c of the triangle law (eq. 3flexW3)',
              bounds=(-MAX_GAIN, MAX_GAIN)),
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
GAIN_NAMES = ('d1', 'd2', 'law', 'c', 'mu1', 'mu2', 'theta_deg')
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
RELAY_SPECS = (
    ParamSpec('agent_id', 1, '', "Whose commands to pass on: agent<agent_id>/cmd_vel",
              bounds=(1, 3), read_only=True),
    ParamSpec('timeout', 0.5, 's', 'Send one zero Twist when no command came for this long '
              'after one that was not zero (steady wall time; an agent that died cannot send '
              "its own watchdog's stop); 0 disables", bounds=(0.0, 3600.0), read_only=True),
    ParamSpec('link_qos', 'reliable', '', "QoS of the agent's cmd_vel, as the agent's "
              "link_qos (scripts/node.sh sets it from the scenario's mode)",
              choices=LINK_QOS_KINDS, read_only=True),
)
