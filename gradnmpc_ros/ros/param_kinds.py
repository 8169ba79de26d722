"""
What kind a parameter value is, and the lenient forms a value arrives in, brought to its type.

A value reaches a node as an rclpy ``Parameter`` (from ``-p``, a params file or ``ros2 param
set``) or as plain YAML (``experiment`` reading a config, ``replay --set``). The table's types
are ``bool``, ``integer``, ``double``, ``string`` and ``double_array`` (:data:`TYPES`); the
rules a user meets and the table smooths over (all in :func:`coerce` and :func:`plain_value`):

* YAML ``ts: 1`` or ``x0: [0, 5, 0]`` arrive as integers; a double (array) parameter takes them as
  doubles.
* YAML ``u_max: []`` arrives as a parameter with no type (rcl cannot type an empty list) and
  ``ros2 param set ... u_max '[]'`` as an empty bool array; an array parameter takes either as
  the empty double array.

Anything else of the wrong kind is left as it is, for the table to refuse with its reason
(:meth:`gradnmpc_ros.ros.param_table.Param.refusal`). Nothing here knows a parameter's range.
"""

import array
import math
from typing import Any

from rclpy.parameter import Parameter

TYPES = {
    'bool': Parameter.Type.BOOL,
    'integer': Parameter.Type.INTEGER,
    'double': Parameter.Type.DOUBLE,
    'string': Parameter.Type.STRING,
    'double_array': Parameter.Type.DOUBLE_ARRAY,
}
ARRAY_TYPES = (
    Parameter.Type.BOOL_ARRAY, Parameter.Type.INTEGER_ARRAY, Parameter.Type.DOUBLE_ARRAY,
    Parameter.Type.STRING_ARRAY, Parameter.Type.BYTE_ARRAY,
)


def is_number(value: Any) -> bool:
    """Tell whether ``value`` is an int or a float (a bool is neither here)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def is_kind(kind: str, value: Any) -> bool:
    """Tell whether the plain Python ``value`` is of the table type ``kind``."""
    if kind == 'bool':
        return isinstance(value, bool)
    if kind == 'integer':
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == 'double':
        return is_number(value)
    if kind == 'string':
        return isinstance(value, str)
    return isinstance(value, (list, tuple, array.array)) and all(map(is_number, value))


def kind_name(value: Any) -> str:
    """
    Name the kind of a plain Python value as ROS types are named (``double``, ``string_array``).

    A list is named after its elements if they share a kind (``integer_array``), else ``list``;
    ``None`` (YAML ``~``, an unset parameter) is ``null``; a mapping is ``mapping``.
    """
    for name in ('bool', 'integer', 'double', 'string'):
        if is_kind(name, value):
            return name
    if value is None:
        return 'null'
    if isinstance(value, dict):
        return 'mapping'
    if isinstance(value, (list, tuple, array.array)):
        if not value:
            return 'empty list'
        for name in ('bool', 'integer', 'double', 'string'):
            if all(is_kind(name, item) for item in value):
                return f'{name}_array'
        return 'list'
    return type(value).__name__


def python_value(param: Parameter) -> Any:
    """Return an rclpy parameter's value as plain Python (an array becomes a list)."""
    value = param.value
    if param.type_ in ARRAY_TYPES:
        return list(value)
    return value


def show_bound(x: float) -> str:
    """Format a bound compactly (``0``, ``1e-06``, ``0.5``)."""
    return f'{x:g}'


def plain_value(kind, value):
    """Bring a YAML value to the table's type where YAML is lenient (1 for 1.0, [] untyped)."""
    def number(item):
        if isinstance(item, int) and not isinstance(item, bool):
            return float(item)
        return item
    if kind == 'double':
        return number(value)
    if kind == 'double_array' and isinstance(value, list):
        return [number(item) for item in value]
    return value


def coerce(spec, param: Parameter) -> Parameter:
    """
    Convert the lenient forms of a value to the declared type (see the module docstring).

    Parameters
    ----------
    spec : Param
        The table entry.
    param : rclpy.parameter.Parameter
        Incoming parameter (from YAML, the command line or the parameter service).

    Returns
    -------
    rclpy.parameter.Parameter
        ``param`` itself, or a new parameter of the declared type. Anything else is returned
        unchanged so that rclpy's type check refuses it with its reason.

    """
    kind = param.type_
    if spec.type == 'double' and kind == Parameter.Type.INTEGER:
        return Parameter(spec.name, Parameter.Type.DOUBLE, float(param.value))
    if spec.type == 'double_array':
        if kind == Parameter.Type.NOT_SET or (kind in ARRAY_TYPES and len(param.value) == 0):
            return Parameter(spec.name, Parameter.Type.DOUBLE_ARRAY, [])
        if kind == Parameter.Type.INTEGER_ARRAY:
            return Parameter(spec.name, Parameter.Type.DOUBLE_ARRAY,
                             [float(v) for v in param.value])
    return param


def typed_value(spec, value: Any) -> Any:
    """Turn an rclpy value into plain Python (arrays become lists of float)."""
    if spec.type == 'double_array':
        return [float(v) for v in (value if value is not None else [])]
    if spec.type == 'double':
        return float(value)
    return value


def show(value: Any, exact: bool = False) -> str:
    """Format a value for a reason or a table cell (YAML-like; ``exact``: floats as ``10.0``)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, float):
        return (repr(value) if exact else f'{value:g}') if math.isfinite(value) else str(value)
    if isinstance(value, (list, tuple, array.array)):
        return '[' + ', '.join(show(v, exact) for v in value) + ']'
    return str(value)
