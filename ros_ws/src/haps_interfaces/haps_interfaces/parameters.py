"""A node's parameters from the one schema (haps_model.schema), declared with ROS descriptors.

``declare_parameters(node, role)`` declares every field of the node's sections (``schema.NODE_SECTIONS``) with a
``ParameterDescriptor``: the description with the unit, ``floating_point_range`` / ``integer_range`` where the
field has a range (ROS ranges are closed: an open bound is in ``additional_constraints`` and checked here),
``additional_constraints`` with every rule as text, and ``read_only`` unless the node applies a runtime change
(``Field.dynamic``). It then keeps every later change within the schema: a callback before the change coerces
what a params file or ``ros2 param set`` types loosely (``1000`` for a double, ``[]`` for any array), and one
refuses a value outside the field's rules with ``<name>: must be ..., got ...``. The node's own callbacks
do the rest (relations between parameters, applying the change).

``parameter_values(node, role)`` reads them back through public rclpy API, checked and coerced.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from haps_model import schema
from haps_model.schema import Field, ParameterError
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

ROS_TYPES = {
    schema.BOOL: Parameter.Type.BOOL,
    schema.INTEGER: Parameter.Type.INTEGER,
    schema.DOUBLE: Parameter.Type.DOUBLE,
    schema.STRING: Parameter.Type.STRING,
    schema.DOUBLE_ARRAY: Parameter.Type.DOUBLE_ARRAY,
    schema.STRING_ARRAY: Parameter.Type.STRING_ARRAY,
}
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


def descriptor(field: Field, role: str) -> ParameterDescriptor:
    """The ROS descriptor of a field on the node ``role`` (read-only unless that node applies a change)."""
    unit = f" (unit: {field.unit})" if field.unit else ""
    desc = ParameterDescriptor(
        name=field.name,
        type=ROS_TYPES[field.type].value,
        description=f"{field.description}{unit}",
        additional_constraints=field.constraints(),
        read_only=not field.is_dynamic(role),
    )
    bounds = field.range
    if bounds is not None and field.type == schema.DOUBLE:
        desc.floating_point_range = [FloatingPointRange(from_value=float(bounds.low), to_value=float(bounds.high))]
    elif bounds is not None and field.type == schema.INTEGER:
        low = INT64_MIN if bounds.low == -float("inf") else int(bounds.low) + bounds.low_open
        high = INT64_MAX if bounds.high == float("inf") else int(bounds.high) - bounds.high_open
        desc.integer_range = [IntegerRange(from_value=low, to_value=high, step=bounds.step)]
    return desc


def declare_parameters(node: Node, role: str, defaults: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Declare the fields of node ``role`` (overrides from the node's options win over ``defaults``, which win
    over the schema's); return the checked values. A bad override raises ParameterError naming it."""
    fields = {f.name: f for f in schema.node_fields(role)}
    given = dict(defaults or {})
    values = {
        name: _declare(node, f, role, f.check(given[name]) if name in given else f.default)
        for name, f in fields.items()
    }
    node.add_pre_set_parameters_callback(lambda parameters: [_typed(fields.get(p.name), p) for p in parameters])
    node.add_on_set_parameters_callback(lambda parameters: _check(fields, parameters))
    return values


def parameter_values(node: Node, role: str) -> dict[str, Any]:
    """Current values of node ``role``'s fields (flat names), checked and coerced (an unset array is ())."""
    fields = schema.node_fields(role)
    found: dict[str, Any] = {}
    for section in schema.NODE_SECTIONS[role]:
        start = schema.prefix(section)
        for key, parameter in node.get_parameters_by_prefix(start.rstrip(".")).items():
            found[start + key] = parameter.value if isinstance(parameter, Parameter) else parameter
    return {f.name: f.check(found[f.name]) for f in fields}


def _declare(node: Node, field: Field, role: str, value: Any) -> Any:
    try:
        declared = node.declare_parameter(field.name, _initial(field, value), descriptor(field, role))
    except (InvalidParameterTypeException, InvalidParameterValueException):
        # The override is of another ROS type (1000 for a double, [] for a string array) or out of range:
        # read it as given, check and coerce it (ParameterError naming it), declare the coerced value.
        checked = field.check(_raw_override(node, field.name))
        declared = node.declare_parameter(
            field.name, _initial(field, checked), descriptor(field, role), ignore_override=True
        )
    return field.check(declared.value)


def _raw_override(node: Node, name: str) -> Any:
    """The override of ``name`` exactly as given: declared untyped, read, undeclared again."""
    value = node.declare_parameter(name, None, ParameterDescriptor(dynamic_typing=True)).value
    node.undeclare_parameter(name)
    return value


def _initial(field: Field, value: Any) -> Any:
    """A declarable value: lists for arrays; an empty array as its type (rclpy types [] as a byte array)."""
    if field.type in schema.ARRAY_TYPES:
        return list(value) if value else ROS_TYPES[field.type]
    return value


def _typed(field: Field | None, parameter: Parameter) -> Parameter:
    """A runtime change in the field's ROS type when only the typing differs (1000 -> 1000.0, [] -> str[])."""
    wanted = ROS_TYPES[field.type] if field is not None else None
    if field is None or wanted is None or parameter.type_ in (wanted, Parameter.Type.NOT_SET):
        return parameter
    try:
        value = field.coerce(parameter.value)
    except ParameterError:
        return parameter  # rclpy refuses it: wrong type
    return Parameter(parameter.name, wanted, list(value) if isinstance(value, tuple) else value)


def _check(fields: Mapping[str, Field], parameters: list[Parameter]) -> SetParametersResult:
    for parameter in parameters:
        if parameter.name in fields:
            try:
                fields[parameter.name].check(parameter.value)
            except ParameterError as err:
                return SetParametersResult(successful=False, reason=str(err))
    return SetParametersResult(successful=True)
