"""
A node's parameters as a table: each entry's type, default, range and meaning, and the glue.

Each parameter is a :class:`Param`; a :class:`ParamTable` of them declares the parameters on a
node with typed ``rcl_interfaces/ParameterDescriptor`` messages, validates ``ros2 param set`` in
an on-set-parameters callback, and renders a Markdown table. The tables themselves are in
:mod:`gradnmpc_ros.ros.params`.

A value of the wrong kind (a scalar where a list belongs, a list where a scalar does, a string for
a number, a bool for a float) is refused like any other bad value, with a reason that names the
parameter and what it expects (:meth:`Param.refusal`), on the command line, in a params file and
through ``ros2 param set`` alike; the lenient forms are first brought to the type
(:mod:`gradnmpc_ros.ros.param_kinds`).

Rules that need the model (an array's length equals the state or input dimension) are checked
when the node passes the dimensions (``dims={'n': n, 'm': m}``); anything else that spans several
parameters goes through the node's ``hook``.
"""

from dataclasses import dataclass
import difflib
import math
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

from gradnmpc_ros.ros.param_kinds import (coerce, is_kind, is_number, kind_name, python_value,
                                          show, show_bound, typed_value, TYPES)
from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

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
        if self.type not in TYPES:
            raise ValueError(f'{self.name}: unknown type {self.type!r}')
        if self.length not in ('', 'n', 'm'):
            raise ValueError(f'{self.name}: unknown length rule {self.length!r}')
        problem = self.check(self.default)
        if problem is not None:
            raise ValueError(f'{self.name}: default {self.default!r} breaks its rule: {problem}')

    @property
    def ros_type(self) -> Parameter.Type:
        """Return the rclpy parameter type."""
        return TYPES[self.type]

    def rule(self) -> str:
        """Describe the range as text, e.g. ``'> 0'``, ``'one of euler, rk4'``."""
        parts = []
        if self.choices:
            parts.append('one of ' + ', '.join(self.choices))
        elif self.type == 'string':
            parts.append('non-empty')
        low = None if self.min is None else ('> ' if self.min_exclusive else '>= ') + show_bound(
            self.min)
        high = None if self.max is None else '<= ' + show_bound(self.max)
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

        The kinds are those of plain Python (:func:`python_value`): a bool, an integer (not a
        bool), a number (an integer or a float, not a bool), a string, a list of numbers.
        """
        if is_kind(self.type, value):
            return None
        if self.type == 'double_array':
            each = {'m': ', one per input', 'n': ', one per state component'}.get(self.length, '')
            first = value if is_number(value) else (list(self.default) or [1.0])[0]
            return f'must be of type double_array: a list of numbers{each}, such as ' \
                   f'[{show(float(first), exact=True)}, ...]'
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
        shown = show(value)
        if self.kind_problem(value) is not None:  # 10.0 for an integer: say that it is a float
            shown = f'{kind_name(value)} {show(value, exact=True)}'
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
                return f'{must} be > {show_bound(self.min)}'
            if value < self.min:
                return f'{must} be >= {show_bound(self.min)}'
        if self.max is not None and value > self.max:
            return f'{must} be <= {show_bound(self.max)}'
        return None


def _check_override(spec: Param, param: Parameter) -> None:
    """Raise :class:`ParameterError` for a start-up value of the wrong kind or range."""
    # rcl reads ``[]`` (-p or YAML) as a value of no type: it is the empty list it was written as
    value = [] if param.type_ == Parameter.Type.NOT_SET else python_value(param)
    problem = spec.refusal(value)
    if problem is not None:
        raise ParameterError(spec.name, problem.partition(': ')[2])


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
        return {p.name: typed_value(p, p.default) for p in self.params}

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
                Parameter(spec.name, Parameter.Type.DOUBLE_ARRAY, typed_value(spec, spec.default))
                for spec in unset_arrays])
        return self.values(node)

    def values(self, node) -> Dict[str, Any]:
        """Return the node's current values of this table, as plain Python."""
        return {spec.name: typed_value(spec, node.get_parameter(spec.name).value)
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
            value = python_value(coerce(spec, param))
            problem = spec.refusal(value, dims)
            if problem is not None:
                return SetParametersResult(successful=False, reason=problem)
            merged[spec.name] = typed_value(spec, value)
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
            As in :meth:`validate`; ``dims`` may also be a callable returning them (or None),
            looked up at each change (a managed node knows its model only once configured).

        """
        refused: Dict[str, str] = {}

        def pre_set(parameters):
            refused.clear()
            out = self.pre_set_callback(parameters)
            for index, param in enumerate(out):
                spec = self.by_name.get(param.name)
                if spec is None or param.type_ == Parameter.Type.NOT_SET:
                    continue  # not ours, or an undeclare that rclpy refuses itself
                if spec.kind_problem(python_value(param)) is not None:
                    refused[spec.name] = spec.refusal(python_value(param))
                    out[index] = node.get_parameter(spec.name)
            return out

        def on_set(parameters):
            for param in parameters:
                if param.name in refused:
                    return SetParametersResult(successful=False, reason=refused[param.name])
            return self.validate(parameters, get_current(), dims() if callable(dims) else dims,
                                 hook)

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
            default = spec.default if spec.type == 'string' else show(spec.default)
            lines.append(f'| `{spec.name}` | {spec.type}{flag} | `{default}` | '
                         f'{spec.rule().replace("|", "/")} | {desc} |')
        return '\n'.join(lines) + '\n'
