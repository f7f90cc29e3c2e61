"""Declaring ROS parameters with units, ranges and clear refusals.

Shared by every triflex node.  Each parameter is described once by a
:class:`ParamSpec`; :func:`declare` turns it into a ``ParameterDescriptor``
(unit in the description, numeric range, allowed choices) and declares it.
An integer given for a floating-point parameter (``-p d1:=30`` or
``ros2 param set /agent2 theta_deg 90``) is taken as that number of the
parameter's unit rather than refused for its type.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, Optional, Sequence, Tuple

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

__all__ = ['ParamSpec', 'StartupError', 'CheckedNode', 'declare', 'check_value']


class StartupError(ValueError):
    """A node cannot start: a parameter is refused.  The message says why."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: default, unit, meaning and allowed values.

    Parameters
    ----------
    name : str
        Parameter name.
    default : bool, int, float, str or list
        Default value; its type is the parameter's type.
    unit : str
        Unit, shown in the descriptor ('' for none).
    description : str
        What it means.
    bounds : tuple, optional
        Inclusive ``(low, high)`` range for a number, or for every element
        of a number array.
    choices : tuple of str, optional
        Allowed values of a string.
    length : int, optional
        Required length of an array.
    read_only : bool
        Whether it may change after start-up.
    allow_nan : bool
        Whether NaN is accepted, meaning "not set".
    """

    name: str
    default: Any
    unit: str
    description: str
    bounds: Optional[Tuple[float, float]] = None
    choices: Optional[Tuple[str, ...]] = None
    length: Optional[int] = None
    read_only: bool = False
    allow_nan: bool = False

    @property
    def type(self) -> Parameter.Type:
        return Parameter.Type.from_parameter_value(self.default)

    def range_text(self) -> str:
        parts = []
        if self.bounds is not None:
            parts.append(f'[{self.bounds[0]:g}, {self.bounds[1]:g}]' + (f' {self.unit}' if self.unit else ''))
        if self.choices is not None:
            parts.append('one of ' + ', '.join(self.choices))
        if self.allow_nan:
            parts.append('or nan for none')
        if self.length is not None:
            parts.append(f'{self.length} values')
        return '; '.join(parts) if parts else 'any'

    def descriptor(self) -> ParameterDescriptor:
        unit = f' [{self.unit}]' if self.unit else ''
        d = ParameterDescriptor(
            name=self.name,
            type=self.type.value,
            description=f'{self.description}{unit}',
            additional_constraints=f'allowed: {self.range_text()}',
            read_only=self.read_only,
        )
        if self.bounds is not None and self.type == Parameter.Type.DOUBLE and not self.allow_nan:
            d.floating_point_range = [FloatingPointRange(
                from_value=float(self.bounds[0]), to_value=float(self.bounds[1]), step=0.0)]
        elif self.bounds is not None and self.type == Parameter.Type.INTEGER:
            d.integer_range = [IntegerRange(
                from_value=int(self.bounds[0]), to_value=int(self.bounds[1]), step=1)]
        return d


def check_value(spec: ParamSpec, value) -> Optional[str]:
    """Why ``value`` is refused for ``spec``, or None if it is accepted."""
    where = f'parameter {spec.name!r}'
    values = value if isinstance(value, (list, tuple)) else [value]
    if spec.length is not None and len(values) != spec.length:
        return f'{where} needs {spec.length} values, got {len(values)}'
    if spec.choices is not None and value not in spec.choices:
        return f'{where} must be one of {", ".join(spec.choices)}, got {value!r}'
    if spec.type in (Parameter.Type.DOUBLE, Parameter.Type.DOUBLE_ARRAY,
                     Parameter.Type.INTEGER, Parameter.Type.INTEGER_ARRAY):
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                return f'{where} must be a number, got {v!r}'
            if spec.allow_nan and isinstance(v, float) and math.isnan(v):
                continue
            if not math.isfinite(v):
                return f'{where} must be finite, got {v!r}'
            if spec.bounds is not None and not spec.bounds[0] <= v <= spec.bounds[1]:
                return f'{where} must be in {spec.range_text()}, got {v!r}'
    return None


def _coerce(spec: ParamSpec, param: Parameter) -> Parameter:
    """Integers given for a floating-point parameter become floats."""
    if spec.type == Parameter.Type.DOUBLE and param.type_ == Parameter.Type.INTEGER:
        return Parameter(param.name, Parameter.Type.DOUBLE, float(param.value))
    if spec.type == Parameter.Type.DOUBLE_ARRAY and param.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(param.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in param.value])
    return param


_TYPE_NAMES = {
    Parameter.Type.BOOL: 'a bool', Parameter.Type.INTEGER: 'an integer',
    Parameter.Type.DOUBLE: 'a number', Parameter.Type.STRING: 'a string',
    Parameter.Type.DOUBLE_ARRAY: 'a list of numbers', Parameter.Type.INTEGER_ARRAY: 'a list of integers',
    Parameter.Type.BOOL_ARRAY: 'a list of bools', Parameter.Type.STRING_ARRAY: 'a list of strings',
}


class CheckedNode(Node):
    """A Node whose ``set_parameters`` refuse a value of the wrong type with
    a reason that names the parameter and the allowed values (rclpy's own
    refusal names neither).  Used with :func:`declare`."""

    def _type_refusal(self, params) -> Optional[str]:
        specs = getattr(self, '_triflex_specs', {})
        for p in params:
            spec = specs.get(p.name)
            if spec is None or p.type_ == Parameter.Type.NOT_SET:
                continue
            if _coerce(spec, p).type_ != spec.type:
                return (f'parameter {p.name!r} must be {_TYPE_NAMES.get(spec.type, spec.type.name)}, '
                        f'got {p.value!r}; allowed: {spec.range_text()}')
        return None

    def set_parameters(self, parameter_list):
        results = []
        for p in parameter_list:
            reason = self._type_refusal([p])
            results.append(SetParametersResult(successful=False, reason=reason) if reason
                           else super().set_parameters([p])[0])
        return results

    def set_parameters_atomically(self, parameter_list):
        reason = self._type_refusal(parameter_list)
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        return super().set_parameters_atomically(parameter_list)


def declare(node, specs: Sequence[ParamSpec]) -> Dict[str, Any]:
    """Declare ``specs`` on ``node`` and return their values by name.

    Also installs a pre-set callback that turns integers into floats for
    floating-point parameters at run time, and an on-set callback that
    refuses values outside each spec with the reason.  Nodes add their own
    on-set callbacks for checks across parameters.

    Raises
    ------
    StartupError
        If a start-up value is refused; the message names the parameter and
        the allowed values.
    """
    by_name = {s.name: s for s in specs}
    node._triflex_specs = by_name
    # Start-up overrides (command line, YAML) do not pass the pre-set callback.
    overrides = getattr(node, '_parameter_overrides', {})
    for name, param in list(overrides.items()):
        if name in by_name:
            overrides[name] = _coerce(by_name[name], param)
    values = {}
    for spec in specs:
        try:
            param = node.declare_parameter(spec.name, spec.default, spec.descriptor())
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            raise StartupError(
                f'parameter {spec.name!r} refused ({exc}); allowed: {spec.range_text()}') from None
        reason = check_value(spec, param.value)
        if reason is not None:
            raise StartupError(reason)
        values[spec.name] = param.value

    def pre_set(params):
        return [_coerce(by_name[p.name], p) if p.name in by_name else p for p in params]

    def on_set(params):
        for p in params:
            spec = by_name.get(p.name)
            if spec is None:
                continue
            reason = check_value(spec, p.value)
            if reason is not None:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    node.add_pre_set_parameters_callback(pre_set)
    node.add_on_set_parameters_callback(on_set)
    return values
