"""Declaring ROS parameters with units, ranges and clear refusals.

Shared by every triflex node.  Each parameter is described once, as plain data, by a
:class:`~triflex_core.specs.agent.ParamSpec`; :func:`declare` turns it into a
``ParameterDescriptor`` (unit in the description, numeric range, allowed choices,
read-only) and declares it, and every refusal (at start-up, by ``set_parameters``) comes
from the spec's own :meth:`~triflex_core.specs.agent.ParamSpec.check`.
An integer given for a floating-point parameter (``-p d1:=30`` or
``ros2 param set /agent2 theta_deg 90``) is taken as that number of the
parameter's unit rather than refused for its type.
"""

from __future__ import annotations

from typing import Any, Dict, Optional, Sequence

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from triflex_core.specs.agent import ParamSpec, coerce

__all__ = ['StartupError', 'CheckedNode', 'declare', 'descriptor', 'parameter_type']


class StartupError(ValueError):
    """A node cannot start: a parameter is refused.  The message says why."""


_TYPES = {
    'bool': Parameter.Type.BOOL, 'integer': Parameter.Type.INTEGER,
    'double': Parameter.Type.DOUBLE, 'string': Parameter.Type.STRING,
    'bool_array': Parameter.Type.BOOL_ARRAY, 'integer_array': Parameter.Type.INTEGER_ARRAY,
    'double_array': Parameter.Type.DOUBLE_ARRAY, 'string_array': Parameter.Type.STRING_ARRAY,
}


def parameter_type(spec: ParamSpec) -> Parameter.Type:
    """Return the rclpy type of a spec's parameter."""
    return _TYPES[spec.type_name]


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """Return the ``ParameterDescriptor`` of a spec.

    It has the unit in the description, the allowed values in ``additional_constraints``,
    the numeric range (an open end as the next double inside, so the range is exactly the
    spec's) and ``read_only``.
    """
    unit = f' [{spec.unit}]' if spec.unit else ''
    ptype = parameter_type(spec)
    d = ParameterDescriptor(
        name=spec.name,
        type=ptype.value,
        description=f'{spec.description}{unit}',
        additional_constraints=f'allowed: {spec.range_text()}',
        read_only=spec.read_only,
    )
    bounds = spec.closed_bounds()
    if bounds is not None and ptype == Parameter.Type.DOUBLE and not spec.allow_nan:
        d.floating_point_range = [FloatingPointRange(
            from_value=bounds[0], to_value=bounds[1], step=0.0)]
    elif bounds is not None and ptype == Parameter.Type.INTEGER:
        d.integer_range = [IntegerRange(
            from_value=int(bounds[0]), to_value=int(bounds[1]), step=1)]
    return d


def _coerce(spec: ParamSpec, param: Parameter) -> Parameter:
    """Integers given for a floating-point parameter become floats."""
    value = coerce(spec, param.value)
    if value is param.value:
        return param
    return Parameter(param.name, parameter_type(spec), value)


class CheckedNode(Node):
    """A Node whose ``set_parameters`` refuse a value its spec refuses.

    A value of the wrong type is refused too, with a reason that names the parameter and
    the allowed values (rclpy's own refusal of a wrong type names neither).  Used with
    :func:`declare`.
    """

    def _type_refusal(self, params) -> Optional[str]:
        specs = getattr(self, '_triflex_specs', {})
        for p in params:
            spec = specs.get(p.name)
            if spec is None or p.type_ == Parameter.Type.NOT_SET:
                continue
            reason = spec.check(p.value)
            if reason is not None:
                return reason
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
            param = node.declare_parameter(spec.name, spec.default, descriptor(spec))
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            raise StartupError(
                f'parameter {spec.name!r} refused ({exc}); allowed: {spec.range_text()}') from None
        reason = spec.check(param.value)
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
            reason = spec.check(p.value)
            if reason is not None:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    node.add_pre_set_parameters_callback(pre_set)
    node.add_on_set_parameters_callback(on_set)
    return values
