"""
One table of every parameter of the `sim` and `controller` nodes.

Each parameter is a :class:`Param` (name, type, default, range, description). The same table
declares the parameters on a node with typed ``rcl_interfaces/ParameterDescriptor`` messages,
validates ``ros2 param set`` in an on-set-parameters callback, and renders the README's Markdown
tables (:func:`markdown_table`).

Typing rules a user meets and the table smooths over (all in :func:`coerce`):

* YAML ``ts: 1`` or ``x0: [0, 5, 0]`` arrive as integers; a double (array) parameter takes them as
  doubles.
* YAML ``u_max: []`` arrives as a parameter with no type (rcl cannot type an empty list) and
  ``ros2 param set ... u_max '[]'`` as an empty bool array; an array parameter takes either as
  the empty double array.

A value of the wrong kind (a scalar where a list belongs, a list where a scalar does, a string for
a number, a bool for a float) is refused like any other bad value, with a reason that names the
parameter and what it expects (:meth:`Param.refusal`), on the command line, in a params file and
through ``ros2 param set`` alike.

Rules that need the model (an array's length equals the state or input dimension) are checked
when the node passes the dimensions (``dims={'n': n, 'm': m}``); anything else that spans several
parameters goes through the node's ``hook``.
"""

import array
from dataclasses import dataclass
import difflib
import math
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

__all__ = [
    'Param', 'ParameterError', 'ParamTable', 'SIM_PARAMS', 'CONTROLLER_PARAMS', 'TABLES', 'coerce',
    'markdown_table', 'plain_value', 'SENSIBLE_MAGNITUDE',
]

# Largest |value| of a goal or state component and of an input bound the controller accepts:
# far beyond any robot (1e9 m is 25 times around the earth) and far below what overflows the
# predicted error (|x|^2 of 1e308), so a finite but absurd value is refused with its reason.
SENSIBLE_MAGNITUDE = 1e9

_TYPES = {
    'bool': Parameter.Type.BOOL,
    'integer': Parameter.Type.INTEGER,
    'double': Parameter.Type.DOUBLE,
    'string': Parameter.Type.STRING,
    'double_array': Parameter.Type.DOUBLE_ARRAY,
}
_ARRAY_TYPES = (
    Parameter.Type.BOOL_ARRAY, Parameter.Type.INTEGER_ARRAY, Parameter.Type.DOUBLE_ARRAY,
    Parameter.Type.STRING_ARRAY, Parameter.Type.BYTE_ARRAY,
)
_INT64_MAX = 2 ** 63 - 1
_DIM_WORDS = {'n': 'state dimension n', 'm': 'input dimension m'}

Hook = Callable[[Dict[str, Any]], Optional[str]]


class ParameterError(ValueError):
    """A start-up value (``-p`` or ``--params-file``) of the wrong type or out of range."""

    def __init__(self, name: str, reason: str):
        super().__init__(f'{name}: {reason}')
        self.name = name


@dataclass(frozen=True)
class Param:
    """
    One node parameter: its type, default, range and meaning.

    Parameters
    ----------
    name : str
        Parameter name as ``ros2 param`` shows it.
    type : str
        ``'bool'``, ``'integer'``, ``'double'``, ``'string'`` or ``'double_array'``.
    default : object
        Default value, of ``type`` (a tuple of floats for arrays).
    description : str
        What it does, with the unit and the meaning of the "off" value.
    min, max : float or None
        Inclusive bounds of a number, or of every element of an array; ``None`` = unbounded.
    min_exclusive : bool
        The lower bound itself is refused (e.g. a period must be > 0).
    choices : tuple of str
        Allowed values of a string (empty = any non-empty string).
    length : str
        Length rule of an array: ``'n'`` (state dimension), ``'m'`` (input dimension) or ``''``
        (any length).
    empty_ok : bool
        An array may also be empty (its "off" or "model default" value).
    read_only : bool
        Fixed at start-up (``ros2 param set`` is refused by rclpy).

    """

    name: str
    type: str  # noqa: A003 (the table's column names)
    default: Any
    description: str
    min: Optional[float] = None  # noqa: A003
    max: Optional[float] = None  # noqa: A003
    min_exclusive: bool = False
    choices: Tuple[str, ...] = ()
    length: str = ''
    empty_ok: bool = False
    read_only: bool = False

    def __post_init__(self):
        """Check the table entry itself (a programming error is caught at import)."""
        if self.type not in _TYPES:
            raise ValueError(f'{self.name}: unknown type {self.type!r}')
        if self.length not in ('', 'n', 'm'):
            raise ValueError(f'{self.name}: unknown length rule {self.length!r}')
        problem = self.check(self.default)
        if problem is not None:
            raise ValueError(f'{self.name}: default {self.default!r} breaks its rule: {problem}')

    @property
    def ros_type(self) -> Parameter.Type:
        """Return the rclpy parameter type."""
        return _TYPES[self.type]

    def rule(self) -> str:
        """Describe the range as text, e.g. ``'> 0'``, ``'one of euler, rk4'``."""
        parts = []
        if self.choices:
            parts.append('one of ' + ', '.join(self.choices))
        elif self.type == 'string':
            parts.append('non-empty')
        low = None if self.min is None else ('> ' if self.min_exclusive else '>= ') + _num(
            self.min)
        high = None if self.max is None else '<= ' + _num(self.max)
        bounds = ' and '.join(b for b in (low, high) if b)
        if self.type == 'double_array':
            if self.length:
                size = f'length {self.length}'
                parts.append(size + (' or empty' if self.empty_ok else ''))
            elif not self.empty_ok:
                parts.append('non-empty')
            parts.append('finite elements' + (f' {bounds}' if bounds else ''))
        elif bounds:
            parts.append(bounds)
        elif self.type == 'double':
            parts.append('finite')
        return '; '.join(parts)

    def descriptor(self) -> ParameterDescriptor:
        """Build the rclpy descriptor: static type, range, read-only, constraints text."""
        desc = ParameterDescriptor(
            name=self.name, type=self.ros_type.value, description=self.description,
            additional_constraints=self.rule(), read_only=self.read_only, dynamic_typing=False)
        if self.type == 'double' and (self.min is not None or self.max is not None):
            desc.floating_point_range = [FloatingPointRange(
                from_value=-math.inf if self.min is None else float(self.min),
                to_value=math.inf if self.max is None else float(self.max), step=0.0)]
        if self.type == 'integer' and (self.min is not None or self.max is not None):
            desc.integer_range = [IntegerRange(
                from_value=-_INT64_MAX - 1 if self.min is None else int(self.min),
                to_value=_INT64_MAX if self.max is None else int(self.max), step=0)]
        return desc

    def check(self, value: Any, dims: Optional[Mapping[str, int]] = None) -> Optional[str]:
        """
        Return the broken rule as text, or ``None`` if ``value`` is allowed.

        Parameters
        ----------
        value : object
            Candidate value (already of the parameter's type, see :func:`coerce`).
        dims : mapping, optional
            ``{'n': state_dim, 'm': input_dim}``; without it length rules are not checked.

        """
        problem = self.kind_problem(value)
        if problem is not None or self.type == 'bool':
            return problem
        if self.type == 'string':
            if self.choices and value not in self.choices:
                return 'must be one of ' + ', '.join(self.choices)
            if not value:
                return 'must be non-empty'
            return None
        if self.type == 'double_array':
            values = list(value)
            if not values:
                return None if self.empty_ok else self._length_text(dims)
            if dims is not None and self.length and len(values) != dims[self.length]:
                return self._length_text(dims)
            for item in values:
                problem = self._check_number(item, 'elements must')
                if problem:
                    return problem
            return None
        return self._check_number(value, 'must')

    def kind_problem(self, value: Any) -> Optional[str]:
        """
        Return what the parameter expects if ``value`` is not of its kind, else ``None``.

        The kinds are those of plain Python (:func:`_python_value`): a bool, an integer (not a
        bool), a number (an integer or a float, not a bool), a string, a list of numbers.
        """
        if _is_kind(self.type, value):
            return None
        if self.type == 'double_array':
            each = {'m': ', one per input', 'n': ', one per state component'}.get(self.length, '')
            first = value if _is_number(value) else (list(self.default) or [1.0])[0]
            return f'must be of type double_array: a list of numbers{each}, such as ' \
                   f'[{_show(float(first), exact=True)}, ...]'
        if self.type == 'bool':
            return 'must be of type bool: true or false'
        return f'must be of type {self.type}'

    def refusal(self, value: Any, dims: Optional[Mapping[str, int]] = None) -> Optional[str]:
        """
        Return the one-line refusal of ``value``, ``'<name>: <rule> (got <value>)'``, or None.

        A value of the wrong kind is shown with its kind (``got double 0.3``).
        """
        problem = self.check(value, dims)
        if problem is None:
            return None
        shown = _show(value)
        if self.kind_problem(value) is not None:  # 10.0 for an integer: say that it is a float
            shown = f'{kind_name(value)} {_show(value, exact=True)}'
        return f'{self.name}: {problem} (got {shown})'

    def _length_text(self, dims):
        if not self.length:
            return 'must be non-empty'
        size = f'{_DIM_WORDS[self.length]}'
        if dims is not None:
            size += f' = {dims[self.length]}'
        return f'length must be the {size}' + (' or 0 (empty)' if self.empty_ok else '')

    def _check_number(self, value, must):
        if not math.isfinite(value):
            return f'{must} be finite'
        if self.min is not None:
            if self.min_exclusive and not value > self.min:
                return f'{must} be > {_num(self.min)}'
            if value < self.min:
                return f'{must} be >= {_num(self.min)}'
        if self.max is not None and value > self.max:
            return f'{must} be <= {_num(self.max)}'
        return None


def _is_number(value: Any) -> bool:
    """Tell whether ``value`` is an int or a float (a bool is neither here)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_kind(kind: str, value: Any) -> bool:
    """Tell whether the plain Python ``value`` is of the table type ``kind``."""
    if kind == 'bool':
        return isinstance(value, bool)
    if kind == 'integer':
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == 'double':
        return _is_number(value)
    if kind == 'string':
        return isinstance(value, str)
    return isinstance(value, (list, tuple, array.array)) and all(map(_is_number, value))


def kind_name(value: Any) -> str:
    """
    Name the kind of a plain Python value as ROS types are named (``double``, ``string_array``).

    A list is named after its elements if they share a kind (``integer_array``), else ``list``;
    ``None`` (YAML ``~``, an unset parameter) is ``null``; a mapping is ``mapping``.
    """
    for name in ('bool', 'integer', 'double', 'string'):
        if _is_kind(name, value):
            return name
    if value is None:
        return 'null'
    if isinstance(value, dict):
        return 'mapping'
    if isinstance(value, (list, tuple, array.array)):
        if not value:
            return 'empty list'
        for name in ('bool', 'integer', 'double', 'string'):
            if all(_is_kind(name, item) for item in value):
                return f'{name}_array'
        return 'list'
    return type(value).__name__


def _python_value(param: Parameter) -> Any:
    """Return an rclpy parameter's value as plain Python (an array becomes a list)."""
    value = param.value
    if param.type_ in _ARRAY_TYPES:
        return list(value)
    return value


def _num(x: float) -> str:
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


def coerce(spec: Param, param: Parameter) -> Parameter:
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
        if kind == Parameter.Type.NOT_SET or (kind in _ARRAY_TYPES and len(param.value) == 0):
            return Parameter(spec.name, Parameter.Type.DOUBLE_ARRAY, [])
        if kind == Parameter.Type.INTEGER_ARRAY:
            return Parameter(spec.name, Parameter.Type.DOUBLE_ARRAY,
                             [float(v) for v in param.value])
    return param


def _check_override(spec: Param, param: Parameter) -> None:
    """Raise :class:`ParameterError` for a start-up value of the wrong kind or range."""
    # rcl reads ``[]`` (-p or YAML) as a value of no type: it is the empty list it was written as
    value = [] if param.type_ == Parameter.Type.NOT_SET else _python_value(param)
    problem = spec.refusal(value)
    if problem is not None:
        raise ParameterError(spec.name, problem.partition(': ')[2])


def _plain(spec: Param, value: Any) -> Any:
    """Turn an rclpy value into plain Python (arrays become lists of float)."""
    if spec.type == 'double_array':
        return [float(v) for v in (value if value is not None else [])]
    if spec.type == 'double':
        return float(value)
    return value


class ParamTable:
    """
    The parameters of one node, and the glue to declare, validate and document them.

    Parameters
    ----------
    node_name : str
        Name of the node the table belongs to (used in the Markdown heading only).
    params : sequence of Param
        The entries, in documentation order.

    """

    def __init__(self, node_name: str, params: Sequence[Param]):
        self.node_name = node_name
        self.params = tuple(params)
        self.by_name = {p.name: p for p in self.params}
        if len(self.by_name) != len(self.params):
            raise ValueError(f'{node_name}: duplicate parameter names')

    def __iter__(self):
        """Iterate over the entries."""
        return iter(self.params)

    def __getitem__(self, name: str) -> Param:
        """Look up an entry by name."""
        return self.by_name[name]

    def defaults(self) -> Dict[str, Any]:
        """Return the default values as plain Python."""
        return {p.name: _plain(p, p.default) for p in self.params}

    def declare(self, node) -> Dict[str, Any]:
        """
        Declare every parameter on ``node`` and return the start-up values.

        Overrides from ``--params-file`` / ``-p`` are first brought to the declared type with
        :func:`coerce`, then checked for type and range (:class:`ParameterError` naming the
        parameter, before rclpy would raise its own exception); an override of a name that is
        neither in the table nor declared by rclpy (``use_sim_time``) is a ParameterError too.
        The rules that need the model are checked by :meth:`check_values` by the caller once it
        knows it.

        Parameters
        ----------
        node : rclpy.node.Node
            The node to declare on.

        Returns
        -------
        dict
            Parameter name -> plain Python value.

        """
        # rclpy has no public API to adjust overrides before declaring; the lenient YAML forms
        # (integers for doubles, ``[]``) would otherwise fail the static type check.
        overrides = getattr(node, '_parameter_overrides', None)
        if not isinstance(overrides, dict):
            overrides = {}
        unset_arrays = []
        for spec in self.params:
            if spec.name in overrides:
                overrides[spec.name] = coerce(spec, overrides[spec.name])
                _check_override(spec, overrides[spec.name])
            if spec.type != 'double_array':
                continue
            if spec.name in overrides and len(overrides[spec.name].value) == 0:
                # rclpy would infer a byte array from an empty list: declare by type, set below.
                del overrides[spec.name]
            if spec.name not in overrides:
                unset_arrays.append(spec)
        for name in sorted(overrides):
            if name not in self.by_name and not node.has_parameter(name) and \
                    not name.startswith('qos_overrides.'):
                close = difflib.get_close_matches(name, list(self.by_name), n=1)
                raise ParameterError(name, f'no such parameter of {self.node_name}' + (
                    f"; did you mean '{close[0]}'?" if close else ''))
        node.declare_parameters('', [
            (spec.name, spec.ros_type if spec.type == 'double_array' else spec.default,
             spec.descriptor()) for spec in self.params])
        if unset_arrays:
            node.set_parameters([
                Parameter(spec.name, Parameter.Type.DOUBLE_ARRAY, _plain(spec, spec.default))
                for spec in unset_arrays])
        return self.values(node)

    def values(self, node) -> Dict[str, Any]:
        """Return the node's current values of this table, as plain Python."""
        return {spec.name: _plain(spec, node.get_parameter(spec.name).value)
                for spec in self.params}

    def check_values(self, values: Mapping[str, Any],
                     dims: Optional[Mapping[str, int]] = None,
                     hook: Optional[Hook] = None) -> Optional[str]:
        """
        Check a full set of values; return the first refusal reason or ``None``.

        The reason reads ``'<name>: <rule> (got <value>)'``; the hook's text is returned as is.
        """
        for spec in self.params:
            if spec.name not in values:
                continue
            problem = spec.refusal(values[spec.name], dims)
            if problem is not None:
                return problem
        if hook is not None:
            return hook(dict(values))
        return None

    def validate(self, parameters: Iterable[Parameter], current: Mapping[str, Any],
                 dims: Optional[Mapping[str, int]] = None,
                 hook: Optional[Hook] = None) -> SetParametersResult:
        """
        Validate a proposed change, for ``add_on_set_parameters_callback``.

        Parameters
        ----------
        parameters : iterable of rclpy.parameter.Parameter
            The parameters rclpy is about to set (types already checked by the descriptors).
        current : mapping
            Current values (name -> plain Python) the change is merged into, so the ``hook``
            and the length rules see the whole resulting configuration.
        dims : mapping, optional
            ``{'n': state_dim, 'm': input_dim}`` for the length rules.
        hook : callable, optional
            ``hook(values) -> reason or None`` for cross-parameter rules the node knows.

        Returns
        -------
        rcl_interfaces.msg.SetParametersResult
            ``successful=False`` with ``reason='<name>: <rule> (got <value>)'`` on refusal.
            Parameters not in this table (e.g. ``use_sim_time``) are left to rclpy.

        """
        merged = dict(current)
        for param in parameters:
            spec = self.by_name.get(param.name)
            if spec is None:
                continue
            value = _python_value(coerce(spec, param))
            problem = spec.refusal(value, dims)
            if problem is not None:
                return SetParametersResult(successful=False, reason=problem)
            merged[spec.name] = _plain(spec, value)
        reason = hook(merged) if hook is not None else None
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def pre_set_callback(self, parameters: List[Parameter]) -> List[Parameter]:
        """Coerce lenient values, for ``add_pre_set_parameters_callback``."""
        return [coerce(self.by_name[p.name], p) if p.name in self.by_name else p
                for p in parameters]

    def install(self, node, get_current: Callable[[], Mapping[str, Any]],
                dims: Optional[Mapping[str, int]] = None,
                hook: Optional[Hook] = None) -> None:
        """
        Register the pre-set (coercion) and on-set (validation) callbacks on ``node``.

        rclpy checks the type against the descriptor between the two callbacks and refuses a
        wrong kind with its own words ("Wrong parameter type, expected 'Type.DOUBLE_ARRAY'
        got 'Type.DOUBLE'"), which name neither the parameter nor what it takes. So the
        pre-set callback notes the refusal (:meth:`Param.refusal`) and passes the current
        value in its place, and the on-set callback refuses the change with that reason:
        nothing is set, the node goes on.

        Parameters
        ----------
        node : rclpy.node.Node
            Node whose parameters were declared with :meth:`declare`.
        get_current : callable
            Returns the current values (name -> plain Python).
        dims, hook
            As in :meth:`validate`.

        """
        refused: Dict[str, str] = {}

        def pre_set(parameters):
            refused.clear()
            out = self.pre_set_callback(parameters)
            for index, param in enumerate(out):
                spec = self.by_name.get(param.name)
                if spec is None or param.type_ == Parameter.Type.NOT_SET:
                    continue  # not ours, or an undeclare that rclpy refuses itself
                if spec.kind_problem(_python_value(param)) is not None:
                    refused[spec.name] = spec.refusal(_python_value(param))
                    out[index] = node.get_parameter(spec.name)
            return out

        def on_set(parameters):
            for param in parameters:
                if param.name in refused:
                    return SetParametersResult(successful=False, reason=refused[param.name])
            return self.validate(parameters, get_current(), dims, hook)

        node.add_pre_set_parameters_callback(pre_set)
        node.add_on_set_parameters_callback(on_set)

    def markdown(self) -> str:
        """Render the table as Markdown (name, type, default, range, description)."""
        lines = [
            '| parameter | type | default | range | description |',
            '| --- | --- | --- | --- | --- |',
        ]
        for spec in self.params:
            flag = ' (read-only)' if spec.read_only else ''
            desc = spec.description.replace('|', '\\|')
            default = spec.default if spec.type == 'string' else _show(spec.default)
            lines.append(f'| `{spec.name}` | {spec.type}{flag} | `{default}` | '
                         f'{spec.rule().replace("|", "/")} | {desc} |')
        return '\n'.join(lines) + '\n'


def _show(value: Any, exact: bool = False) -> str:
    """Format a value for a reason or a table cell (YAML-like; ``exact``: floats as ``10.0``)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, float):
        return (repr(value) if exact else f'{value:g}') if math.isfinite(value) else str(value)
    if isinstance(value, (list, tuple, array.array)):
        return '[' + ', '.join(_show(v, exact) for v in value) + ']'
    return str(value)


_MODEL = ('model name: unicycle, double_chain, satellite, grimm, or an import string '
          '`pkg.mod:factory`: the node calls `factory(ts=ts)`, which returns the model')

SIM_PARAMS = ParamTable('sim', (
    Param('model', 'string', 'unicycle', _MODEL, read_only=True),
    Param('ts', 'double', 0.01,
          'sampling period [s]: one simulation step; the real-time timer runs at 1/ts',
          min=0.0, min_exclusive=True, max=3600.0, read_only=True),
    Param('x0', 'double_array', (),
          "initial state, also the target of `~/reset`; empty = the paper example's x0 "
          '(zeros for a model without one); a change takes effect at the next reset',
          length='n', empty_ok=True),
    Param('integrator', 'string', 'euler',
          "`euler` is exactly the model's discrete map f (the paper's (2)); `rk4` integrates "
          'the continuous model g(x)u with `substeps` steps per tick',
          choices=('euler', 'rk4'), read_only=True),
    Param('substeps', 'integer', 1, 'RK4 sub-steps per tick (ignored by euler)',
          min=1, max=10000, read_only=True),
    Param('process_noise', 'double', 0.0,
          'standard deviation of the Gaussian noise added to every state component each step; '
          '0 = no noise', min=0.0),
    Param('seed', 'integer', 0,
          'seed of the noise generator; a change takes effect at the next reset', min=0),
    Param('cmd_timeout', 'double', 0.0,
          'simulated seconds without a valid command after which the input falls back to u_d '
          '(zero input); 0 disables', min=0.0),
    Param('lockstep', 'bool', False,
          'step only when the command answering the last published state arrived (or '
          '`lockstep_timeout` passed); publishes /clock from 0; deterministic and as fast as '
          'the CPU allows', read_only=True),
    Param('wait_for_readers', 'integer', 0,
          'matched subscribers `state` must have before the simulation starts: lockstep '
          'publishes state 0 only then (and needs at least 1), real time steps only then (e.g. '
          '3 for the controller, a recorder and a monitor, so that none misses the first '
          'steps); 0 = start at once', min=0, max=1000, read_only=True),
    Param('lockstep_timeout', 'double', 5.0,
          'wall-clock seconds to wait for the command in lockstep before stepping with the held '
          'input (with a warning); 0 = wait forever', min=0.0),
    Param('wait_for_recorder', 'bool', False,
          'lockstep: publish state 0 only once a recorder (its `recorder/stored` progress) is '
          'matched; whether or not set, a matched recorder holds every step until it has '
          'stored the last state and command (or `lockstep_timeout` passed, with a warning)',
          read_only=True),
    Param('publish_clock', 'bool', False,
          'publish /clock (simulated time) in real-time mode too (lockstep always does)',
          read_only=True),
    Param('stamped_cmd_vel', 'bool', True,
          "unicycle: `cmd_vel` is geometry_msgs/TwistStamped (as Jazzy's diff_drive_controller); "
          'false = plain Twist', read_only=True),
    Param('odom_frame', 'string', 'odom', 'frame id of `odom` (REP 105)'),
    Param('base_frame', 'string', 'base_link', 'child frame id of `odom` (REP 105)'),
))

CONTROLLER_PARAMS = ParamTable('controller', (
    Param('model', 'string', 'unicycle', _MODEL + ' (must match the simulator)', read_only=True),
    Param('ts', 'double', 0.01,
          "tick period [s] on the node clock (`use_sim_time` works) and the model's sampling "
          'period', min=0.0, min_exclusive=True, max=3600.0, read_only=True),
    Param('horizon', 'integer', 10, 'prediction horizon M [ticks]; effective at the next tick',
          min=1, max=100000),
    Param('u_max', 'double_array', (),
          'input saturation levels (28), one per input; empty = unconstrained; effective at '
          'the next tick', min=0.0, min_exclusive=True, max=SENSIBLE_MAGNITUDE, length='m',
          empty_ok=True),
    Param('goal', 'double_array', (),
          "desired state x_d; empty = the model's default goal; effective at the next tick",
          min=-SENSIBLE_MAGNITUDE, max=SENSIBLE_MAGNITUDE, length='n', empty_ok=True),
    Param('h0', 'double', 1.0, 'initial step size h of the update (10)/(12), per tick',
          min=0.0, min_exclusive=True),
    Param('h_min', 'double', 1e-6,
          'smallest step size of the Armijo halving; below it the tick keeps the shifted plan',
          min=0.0, min_exclusive=True),
    Param('refinement', 'string', 'newton', 'update direction of the input sequence',
          choices=('newton', 'steepest_descent', 'levenberg_marquardt')),
    Param('error_tolerance', 'double', 0.0,
          'predicted error below which the tick skips the refinement; 0 = off', min=0.0),
    Param('reseed', 'string', 'auto',
          'auto: a plan that has decayed to u_d (the singular control) while the state is far '
          'from the goal, after a push, a new goal or a restart, is replaced by a fresh random '
          'sequence (remark after Theorem 1), and so is one on which the search fails; off: the '
          "paper's Algorithm 1 as printed (a parked unicycle that is pushed never moves again)",
          choices=('auto', 'off')),
    Param('reseed_threshold', 'double', 1e-3,
          'state error |x - x_d| above which a spent plan is re-seeded', min=0.0),
    Param('reseed_candidates', 'integer', 4,
          'random sequences a re-seed draws; each runs M predicted ticks on the model and the '
          'one that converges with the smallest peak |u - u_d| is used (cuts the heavy tail '
          'of commands after a push; M ticks of work each, on the re-seeding tick only); 1 = one '
          'draw; not used when every input is bounded by u_max, nor when K M^2 > 400 (K = 4: '
          'M > 10), where it would take many ticks', min=1, max=64),
    Param('delay_compensation', 'bool', True,
          'timer ticks: apply the commands already sent that act before this one (from the '
          "state's stamp, the time now and actuation_delay) to the state through the model, and "
          'plan from where the command will act; false = plan from the measured state'),
    Param('actuation_delay', 'double', 0.0,
          'time from publishing a command to the plant using it [s], beyond this tick (transport, '
          'motor driver); the next plant step after it is the first to use the command',
          min=0.0, max=10.0),
    Param('initial_sequence', 'string', 'zeros',
          'initial input sequence u_{0,M}: zeros, or small random values (needed where zero '
          'input is singular, e.g. the unicycle); used at start and after `~/reset`',
          choices=('zeros', 'random')),
    Param('seed', 'integer', 0, 'seed of the random initial sequence', min=0),
    Param('state_timeout', 'double', 1.0,
          'a state older than this [s, node clock] gives u_d (zero input); 0 disables', min=0.0),
    Param('interface', 'string', 'vector',
          '`vector`: subscribe `state`, publish `cmd`; `diff_drive` (unicycle): subscribe '
          '`odom`, publish `cmd_vel`', choices=('vector', 'diff_drive'), read_only=True),
    Param('stamped_cmd_vel', 'bool', True,
          'diff_drive: publish geometry_msgs/TwistStamped; false = plain Twist', read_only=True),
    Param('publish_predicted', 'bool', True,
          'publish `~/predicted_states` (and `~/predicted_path` for the unicycle) each tick'),
    Param('tick_on_state', 'bool', False,
          'tick when a state message arrives instead of on the timer: every state is answered '
          'exactly once with the command computed from it (use with the simulator in '
          'lockstep); false = tick on a timer of period ts on the node clock', read_only=True),
    Param('wait_for_readers', 'integer', 0,
          'subscribers that the command and every per-tick output topic must have matched '
          'before the first tick acts (e.g. 1 for a recorder, so that it misses no tick; until '
          'then a timer tick publishes u_d and a tick_on_state one does not answer); 0 = act at '
          'once', min=0, max=1000, read_only=True),
    Param('sigma_min_warn', 'double', 1e-6,
          '/diagnostics warns when sigma_min(D_k) falls below this (near-singular gradient '
          'matrix, Wen & Jung Sec. II.B); 0 disables the warning', min=0.0),
    Param('divergence_time', 'double', 2.0,
          '/diagnostics warns (ERROR at ten-fold) when the state error |x - x_d| has grown '
          'for this long [s, node clock]: the means of the four quarters of that time increase '
          'and the last is at least twice the first; 0 disables', min=0.0, max=3600.0),
    Param('clock_timeout', 'double', 1.0,
          'timer ticks: wall seconds the node clock may stand still (use_sim_time with no '
          '/clock, a paused simulator) before the controller publishes u_d, logs and reports '
          'ERROR on /diagnostics on a wall-clock timer; 0 disables', min=0.0, max=3600.0),
    Param('diagnostics_period', 'double', 1.0,
          'period of the /diagnostics summary [s, node clock]; 0 disables', min=0.0,
          read_only=True),
))

TABLES = {'sim': SIM_PARAMS, 'controller': CONTROLLER_PARAMS}


def markdown_table(node: str) -> str:
    """Render the README parameter table of ``node`` (``'sim'`` or ``'controller'``)."""
    try:
        return TABLES[node].markdown()
    except KeyError:
        raise ValueError(f'node must be one of {", ".join(TABLES)} (got {node!r})') from None
