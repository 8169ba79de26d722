"""
Sweep files: a model, axes of values, the convergence rule; expanded into cases.

A sweep file is YAML::

    name: unicycle_horizon_bound      # default: the file's stem
    model: unicycle                   # registry name or 'package.module:factory'
    ts: 0.01
    seed: 0                           # seeds the random axes (the case list), not the runs
    tolerance: 1.0e-3                 # |x - x_d| that counts as converged
    settle_time: 0.5                  # ... for this long (s); the run stops there
    max_time: 400.0                   # simulated seconds; not settled by then = not converged
    axes:
      horizon: [10, 30, 100, 300]
      u_max: [0.3, 1.0]               # a number bounds every input; a list per input; null: none
      x0: paper                       # see below
      seed: {range: [0, 5]}           # each case's controller and noise seed

Every axis is a value (fixed), a list (a grid) or a rule: ``{linspace: [a, b, n]}``,
``{geomspace: [a, b, n]}``, ``{range: [a, b]}`` or ``[a, b, step]``, or a seeded distribution
``{uniform: [a, b], count: n}``, ``{log_uniform: [a, b], count: n}``,
``{choice: [...], count: n}``. The cases are the Cartesian product of the axes, in file order.
Axes: controller (gradient, ipopt), horizon, u_max, h0, h_min, refinement, initial_sequence,
initial_scale, reseed (the core's re-seeding of spent plans: auto or off), x0, process_noise,
seed, tolerance (default: the top-level one). The initial states ``x0``: ``paper`` (the paper's
example), one state or a list of states, ``{grid: [axis per component]}``, ``{box: [[lo, hi], ...],
count: n}`` (uniform) or ``{ball: {center: [...], radius: r}, count: n}`` (uniform in the ball).
The ``ipopt`` section sets the baseline's weights (see :mod:`gradnmpc_ros.sweep.ipopt`).

Any mistake raises :class:`SweepError` with one line naming the key.
"""

from dataclasses import dataclass, field
import hashlib
import itertools
import json
import math
import pathlib
import zlib

import numpy as np

from ..core import get_model, GradientNMPC, ModelError, PAPER_EXAMPLES, Plant
from ..core.closed_loop import INTEGRATORS
from ..core.nmpc import BACKENDS, INITIAL_SEQUENCES, REFINEMENTS, RESEEDS

__all__ = ['AXES', 'CONTROLLERS', 'load_sweep', 'parse_sweep', 'Sweep', 'SweepError']

CONTROLLERS = ('gradient', 'ipopt')
# Axis name -> default value (a case always has every axis).
AXES = {
    'controller': 'gradient', 'horizon': 10, 'u_max': None, 'h0': 1.0, 'h_min': 1e-6,
    'refinement': 'newton', 'initial_sequence': None, 'initial_scale': 0.1, 'reseed': 'auto',
    'x0': 'paper',
    'process_noise': 0.0, 'seed': 0, 'tolerance': None,
}
# Top-level key -> default.
SETTINGS = {
    'name': None, 'description': '', 'model': None, 'ts': 0.01, 'integrator': 'euler',
    'substeps': 1, 'goal': None, 'seed': 0, 'backend': 'auto', 'tolerance': 1e-3,
    'settle_time': 0.5, 'max_time': 30.0, 'axes': {}, 'ipopt': {},
}
IPOPT_SETTINGS = {'state_weight': 1.0, 'input_weight': 1e-4, 'terminal_weight': 1000.0,
                  'max_iter': 100}
RULES = ('linspace', 'geomspace', 'range', 'uniform', 'log_uniform', 'choice')


class SweepError(ValueError):
    """A sweep file that cannot be run; the message is one line naming the key."""


@dataclass
class Sweep:
    """
    A parsed sweep: its settings and the expanded cases.

    Attributes
    ----------
    name : str
    model : str
    settings : dict
        The top-level keys with defaults filled in (without ``axes``).
    axes : dict
        Axis name -> list of values, in file order (the fixed ones too).
    cases : list of dict
        One dict per case: ``case`` (index), ``case_id`` (a hash of what defines the case, see
        :attr:`origins`) and the parameters themselves (JSON-safe, all that
        :func:`~gradnmpc_ros.sweep.run_case` needs).
    state_labels : tuple of str
    origins : dict
        Axis name -> one entry per value: None for a value as written in the file, else what
        made it (the rule as written, the sweep's seed if the rule draws, the value's index).
        The case id hashes these instead of the values a rule computes, whose last bits
        depend on the machine (numpy's vector maths: a drawn start in a ball, geomspace), so a
        case keeps its id on every machine and a resumed CSV is found again.

    """

    name: str
    model: str
    settings: dict
    axes: dict
    cases: list = field(default_factory=list)
    state_labels: tuple = ()
    origins: dict = field(default_factory=dict)


def load_sweep(path):
    """Read and expand a sweep file; :class:`SweepError` (one line) for any mistake."""
    path = pathlib.Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SweepError(f'{path}: cannot read: {exc.strerror}') from None
    import yaml
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' (line {mark.line + 1})' if mark is not None else ''
        raise SweepError(f'{path}: not valid YAML{where}') from None
    try:
        return parse_sweep(data, default_name=path.stem)
    except SweepError as exc:
        raise SweepError(f'{path}: {exc}') from None


def parse_sweep(data, default_name='sweep'):
    """Check a sweep's mapping (as loaded from YAML) and expand its cases."""
    if not isinstance(data, dict):
        raise SweepError('a sweep file is a mapping of keys (model, axes, ...)')
    unknown = sorted(set(data) - set(SETTINGS))
    if unknown:
        raise SweepError(f'{unknown[0]}: unknown key (known: {", ".join(SETTINGS)})')
    settings = {**SETTINGS, **data}
    settings['name'] = str(settings['name'] or default_name)
    model = _model(settings)
    _check_settings(settings, model)
    rng_seed = settings['seed']
    axes_in = settings.pop('axes') or {}
    if not isinstance(axes_in, dict):
        raise SweepError('axes: must be a mapping of axis name to values')
    unknown = sorted(set(axes_in) - set(AXES))
    if unknown:
        raise SweepError(f'axes.{unknown[0]}: unknown axis (known: {", ".join(AXES)})')
    axes, origins = {}, {}
    for name, default in AXES.items():
        spec = axes_in.get(name, default)
        key = f'axes.{name}'
        if name == 'x0':
            values = _states(key, spec, model, _rng(rng_seed, name))
        elif name == 'tolerance' and spec is None:
            values = [settings['tolerance']]
        elif name == 'initial_sequence' and spec is None:
            example = PAPER_EXAMPLES.get(settings['model'])
            values = [example.initial_sequence if example else 'zeros']
        else:
            values = _values(key, spec, _rng(rng_seed, name))
        axes[name] = [_checked(name, key, value, model) for value in values]
        origins[name] = _origins(name, spec, rng_seed, len(values))
    settings['ipopt'] = _ipopt(settings.get('ipopt'))
    sweep = Sweep(settings['name'], settings['model'], settings, axes,
                  state_labels=tuple(model.state_labels), origins=origins)
    sweep.cases = list(_expand(sweep))
    return sweep


def _model(settings):
    name = settings['model']
    if not isinstance(name, str) or not name:
        raise SweepError('model: missing (a registry name such as unicycle, or '
                         "'package.module:factory')")
    ts = settings['ts']
    if isinstance(ts, bool) or not isinstance(ts, (int, float)):
        raise SweepError(f'ts: must be a number of seconds (got {ts!r})')
    try:
        return get_model(name, ts=float(ts))
    except (ModelError, TypeError, ValueError, ImportError) as exc:
        raise SweepError(f'model: {_one_line(exc)}') from None


def _check_settings(settings, model):
    for key in ('tolerance', 'settle_time', 'max_time'):
        value = settings[key]
        number = not isinstance(value, bool) and isinstance(value, (int, float))
        if not number or not math.isfinite(value) or not (
                value >= 0 if key == 'settle_time' else value > 0):
            rule = '>= 0' if key == 'settle_time' else '> 0'
            raise SweepError(f'{key}: must be a finite number {rule} (got {value!r})')
        settings[key] = float(value)
    if settings['integrator'] not in INTEGRATORS:
        raise SweepError(f"integrator: must be one of {', '.join(INTEGRATORS)} "
                         f"(got {settings['integrator']!r})")
    if settings['backend'] not in BACKENDS:
        raise SweepError(f"backend: must be one of {', '.join(BACKENDS)} "
                         f"(got {settings['backend']!r})")
    for key in ('seed', 'substeps'):
        value = settings[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < (key == 'substeps'):
            raise SweepError(f'{key}: must be an integer >= {int(key == "substeps")} '
                             f'(got {value!r})')
    try:
        Plant(model, model.default_goal, settings['integrator'], settings['substeps'])
    except ValueError as exc:
        raise SweepError(f'integrator: {_one_line(exc)}') from None
    if settings['goal'] is not None:
        try:
            settings['goal'] = GradientNMPC(model, 1, goal=settings['goal']).goal.tolist()
        except ValueError as exc:
            raise SweepError(f'goal: {_one_line(exc)}') from None
    settings['ts'] = float(settings['ts'])
    settings['description'] = str(settings['description'] or '')


def _ipopt(spec):
    spec = spec or {}
    if not isinstance(spec, dict):
        raise SweepError('ipopt: must be a mapping (state_weight, input_weight, ...)')
    unknown = sorted(set(spec) - set(IPOPT_SETTINGS))
    if unknown:
        raise SweepError(f'ipopt.{unknown[0]}: unknown key (known: {", ".join(IPOPT_SETTINGS)})')
    out = {**IPOPT_SETTINGS, **spec}
    for key, value in out.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not math.isfinite(value) or value < (1 if key == 'max_iter' else 0):
            raise SweepError(f'ipopt.{key}: must be a finite number >= '
                             f'{1 if key == "max_iter" else 0} (got {value!r})')
        out[key] = int(value) if key == 'max_iter' else float(value)
    return out


def _rng(seed, axis):
    """Return the random stream of one axis, from the sweep's seed and the axis name."""
    return np.random.default_rng([int(seed), zlib.crc32(axis.encode())])


def _origins(name, spec, seed, count):
    """Return what made each value of an axis: None (written in the file) or the rule's key."""
    if not isinstance(spec, dict):
        return [None] * count
    rule = {'rule': spec}
    if _draws(spec):
        rule['seed'] = seed
    return [{**rule, 'index': index} for index in range(count)]


def _draws(spec):
    """Whether a rule (or a part of a grid) takes its values from the random stream."""
    if isinstance(spec, dict):
        return bool({'uniform', 'log_uniform', 'choice', 'box', 'ball'} & set(spec)) or any(
            _draws(part) for part in spec.values())
    if isinstance(spec, list):
        return any(_draws(part) for part in spec)
    return False


def _values(key, spec, rng):
    """Expand one axis: a value, a list, or a rule (grid or seeded distribution)."""
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f'{key}: an empty list gives no cases')
        return list(spec)
    if not isinstance(spec, dict):
        return [spec]
    rules = [name for name in spec if name in RULES]
    extra = sorted(set(spec) - set(RULES) - {'count'})
    if extra or len(rules) != 1:
        bad = extra[0] if extra else '/'.join(rules) or 'rule'
        raise SweepError(f'{key}.{bad}: expected exactly one of {", ".join(RULES)} '
                         '(with count for a distribution)')
    rule = rules[0]
    args = spec[rule]
    where = f'{key}.{rule}'
    if rule == 'choice':
        if not isinstance(args, list) or not args:
            raise SweepError(f'{where}: must be a non-empty list of values')
        picks = rng.integers(0, len(args), _count(key, spec))
        return [args[int(i)] for i in picks]
    numbers = _numbers(where, args, 3 if rule in ('linspace', 'geomspace') else
                       (2, 3) if rule == 'range' else 2)
    if rule == 'linspace':
        return _plain(np.linspace(numbers[0], numbers[1], _integer(where, numbers[2])))
    if rule == 'geomspace':
        if numbers[0] <= 0 or numbers[1] <= 0:
            raise SweepError(f'{where}: both ends must be > 0')
        return _plain(np.geomspace(numbers[0], numbers[1], _integer(where, numbers[2])))
    if rule == 'range':
        values = list(range(*(_integer(where, v) for v in numbers)))
        if not values:
            raise SweepError(f'{where}: {numbers} is an empty range')
        return values
    count = _count(key, spec)
    if rule == 'uniform':
        return _plain(rng.uniform(numbers[0], numbers[1], count))
    if numbers[0] <= 0 or numbers[1] <= 0:
        raise SweepError(f'{where}: both ends must be > 0')
    return _plain(np.exp(rng.uniform(math.log(numbers[0]), math.log(numbers[1]), count)))


def _states(key, spec, model, rng):
    """Expand the initial-state axis into a list of states (lists of floats)."""
    n = model.state_dim
    if spec == 'paper':
        example = PAPER_EXAMPLES.get(model.name)
        if example is None:
            raise SweepError(f"{key}: model '{model.name}' has no paper example; give states")
        return [list(example.x0)]
    if isinstance(spec, list):
        states = spec if spec and isinstance(spec[0], list) else [spec]
        return [_numbers(key, state, n) for state in states]
    if not isinstance(spec, dict) or len(set(spec) - {'count'}) != 1:
        raise SweepError(f'{key}: expected paper, a state, a list of states, or one of grid, '
                         'box, ball')
    kind = next(name for name in spec if name != 'count')
    where = f'{key}.{kind}'
    if kind == 'grid':
        parts = spec['grid']
        if not isinstance(parts, list) or len(parts) != n:
            raise SweepError(f'{where}: must list {n} axes, one per state '
                             f'({", ".join(model.state_labels)})')
        columns = [_numbers(f'{where}[{i}]', _values(f'{where}[{i}]', part, rng), None)
                   for i, part in enumerate(parts)]
        return [list(point) for point in itertools.product(*columns)]
    count = _count(key, spec)
    if kind == 'box':
        box = spec['box']
        if not isinstance(box, list) or len(box) != n:
            raise SweepError(f'{where}: must list {n} [low, high] pairs')
        bounds = np.array([_numbers(f'{where}[{i}]', pair, 2) for i, pair in enumerate(box)])
        return [_plain(row) for row in rng.uniform(bounds[:, 0], bounds[:, 1], (count, n))]
    if kind == 'ball':
        ball = spec['ball']
        if not isinstance(ball, dict) or set(ball) != {'center', 'radius'}:
            raise SweepError(f'{where}: must be a mapping with center and radius')
        center = np.array(_numbers(f'{where}.center', ball['center'], n))
        radius = _numbers(f'{where}.radius', [ball['radius']], 1)[0]
        directions = rng.standard_normal((count, n))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        radii = radius * rng.uniform(0.0, 1.0, (count, 1)) ** (1.0 / n)
        return [_plain(row) for row in center + radii * directions]
    raise SweepError(f'{where}: unknown kind (expected paper, grid, box or ball)')


def _checked(name, key, value, model):
    """Validate one axis value by the core's own rules; return it JSON-safe."""
    try:
        if name == 'controller':
            if value not in CONTROLLERS:
                raise ValueError(f"must be one of {', '.join(CONTROLLERS)} (got {value!r})")
            return value
        if name == 'seed':
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f'must be an integer >= 0 (got {value!r})')
            return value
        if name == 'x0':
            state = model.check_state(value, what='x0')
            if not model.in_domain(state):
                raise ValueError(f"{state.tolist()} is outside the domain of '{model.name}'")
            return state.tolist()
        if name == 'tolerance':
            if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                    not math.isfinite(value) or value <= 0:
                raise ValueError(f'must be a finite number > 0 (got {value!r})')
            return float(value)
        if name == 'process_noise':
            plant = Plant(model, model.default_goal, process_noise=_number(value))
            return plant.process_noise
        if name in ('refinement', 'initial_sequence', 'reseed'):
            allowed = {'refinement': REFINEMENTS, 'initial_sequence': INITIAL_SEQUENCES,
                       'reseed': RESEEDS}[name]
            if value not in allowed:
                raise ValueError(f"must be one of {', '.join(allowed)} (got {value!r})")
            return value
        if name == 'u_max':
            return _bound(value, model)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f'must be a number (got {value!r})')
        controller = GradientNMPC(model, backend='numpy', **{'horizon': 1, name: value})
        return getattr(controller, name)
    except (ValueError, TypeError) as exc:
        raise SweepError(f'{key}: {_one_line(exc)}') from None


def _bound(value, model):
    """u_max as a number (same for every input), a list per input, or None (unbounded)."""
    if value is None or value == 'inf':
        return None
    if isinstance(value, list):
        if len(value) != model.input_dim:
            raise ValueError(f'needs {model.input_dim} bounds, one per input '
                             f'({", ".join(model.input_labels)}) (got {len(value)})')
        bounds = [_number(v) for v in value]
    else:
        bounds = [_number(value)] * model.input_dim
    if any(not b > 0 for b in bounds):
        raise ValueError(f'bounds must be > 0 (got {value!r}); null is unbounded')
    GradientNMPC(model, 1, u_max=bounds, backend='numpy')
    if all(math.isinf(b) for b in bounds):
        return None
    return bounds[0] if len(set(bounds)) == 1 and not isinstance(value, list) else bounds


def _expand(sweep):
    """Yield the cases: the product of the axes, in file order, with index and hash."""
    fixed = {key: sweep.settings[key] for key in (
        'model', 'ts', 'integrator', 'substeps', 'goal', 'backend', 'settle_time', 'max_time')}
    names = list(sweep.axes)
    origins = [sweep.origins.get(n) or [None] * len(sweep.axes[n]) for n in names]
    picks = itertools.product(*(range(len(sweep.axes[n])) for n in names))
    for index, pick in enumerate(picks):
        case = dict(fixed, **{n: sweep.axes[n][i] for n, i in zip(names, pick)})
        case['ipopt'] = dict(sweep.settings['ipopt']) if case['controller'] == 'ipopt' else None
        # What defines the case: a value as written, or the rule (seed, index) that made it.
        defined = dict(case, **{n: made[i] for n, made, i in zip(names, origins, pick)
                                if made[i] is not None})
        text = json.dumps(defined, sort_keys=True, default=str)
        yield {'case': index, 'case_id': hashlib.sha1(text.encode()).hexdigest()[:16], **case}


def _count(key, spec):
    if 'count' not in spec:
        raise SweepError(f'{key}.count: missing (how many values to draw)')
    return _integer(f'{key}.count', spec['count'])


def _integer(key, value):
    if isinstance(value, bool) or not float(value).is_integer() or value < 1 and \
            not key.endswith('range'):
        raise SweepError(f'{key}: must be a positive integer (got {value!r})')
    return int(value)


def _numbers(key, values, count):
    """Return a list of finite floats of ``count`` (an int or a tuple of lengths) items."""
    if not isinstance(values, list) or any(
            isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
            for v in values):
        raise SweepError(f'{key}: must be a list of finite numbers (got {values!r})')
    allowed = (count,) if isinstance(count, int) else count
    if count is not None and len(values) not in allowed:
        raise SweepError(f'{key}: needs {" or ".join(map(str, allowed))} numbers '
                         f'(got {len(values)})')
    return [float(v) for v in values]


def _number(value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'must be a number (got {value!r})')
    return float(value)


def _plain(array):
    return [float(v) for v in np.asarray(array, dtype=float)]


def _one_line(exc):
    return ' '.join(str(exc).split())
