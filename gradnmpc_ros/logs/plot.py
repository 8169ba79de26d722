"""
Figures of recorded runs, read from MCAP logs only (no ROS graph, no rclpy).

Run::

    ros2 run gradnmpc_ros plot runs/unicycle.mcap runs/unicycle_umax.mcap -o figs --format svg

Each figure is built by a function that returns the :class:`matplotlib.figure.Figure`, so that
tests and ``paper.py`` can check what was drawn; :func:`plot_runs` writes them all. Several logs
overlay, labelled by file stem; a log written by ``replay --what-if`` holds two runs, the
original and the what-if controller (topics under ``whatif/``), and both are drawn.

Figures: ``errors`` (predicted error ``e_{k,M}`` vs actual state error on a log scale, the
paper's Figs. 2 and 4-6), ``inputs`` (each input over time with its bounds ``u_max`` when the
run was constrained, Fig. 3), ``states`` (each state, labelled by the JointState names),
``path`` (x-y path, unicycle only) and ``step`` (step size and sigma_min(D_k)).
"""

import argparse
from dataclasses import dataclass, field
import math
from pathlib import Path
import re
import sys
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

from gradnmpc_ros.logs.mcap_io import LogError, LogReader, LogTruncatedError
from gradnmpc_ros.logs.timeline import convergence_tick
from matplotlib.figure import Figure
import numpy as np


FORMATS = ('png', 'svg', 'pdf')
METRICS = ('predicted_error', 'predicted_error_before', 'state_error', 'step_size', 'sigma_min',
           'compute_time', 'open_loop')
WHATIF = 'whatif'

Series = Tuple[np.ndarray, np.ndarray]


class PlotError(ValueError):
    """A log holds nothing that can be plotted, or the output cannot be written."""


@dataclass
class Run:
    """
    The plottable content of one run of a log.

    Times are seconds since the log's first state message (else its first message). ``states``
    is (K, n) with ``state_names`` (n,); ``inputs`` is (L, m); ``metrics`` maps a controller
    metric name (``predicted_error``, ``state_error``, ...) to ``(t, values)``; ``u_max`` is
    (m,) or None when unconstrained.
    """

    path: Path
    name: str
    state_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    states: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    state_names: Tuple[str, ...] = ()
    input_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    inputs: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    metrics: Dict[str, Series] = field(default_factory=dict)
    odom_xy: Optional[Series] = None
    goal: Optional[np.ndarray] = None
    u_max: Optional[np.ndarray] = None
    parameters: Dict[str, Dict[str, Any]] = field(default_factory=dict)
    truncated: bool = False

    @property
    def empty(self) -> bool:
        """Return whether the run has neither states, inputs nor metrics."""
        return not (len(self.state_t) or len(self.input_t) or self.metrics)

    def state_error(self) -> Optional[Series]:
        """
        Return the actual state error ``||x_k - x_d||`` per tick.

        The recorded ``controller/state_error`` if present, else computed from ``state`` and the
        goal (recorded goal topic or parameter, else the origin).
        """
        if 'state_error' in self.metrics:
            return self.metrics['state_error']
        return self.distance_to_goal()

    def distance_to_goal(self) -> Optional[Series]:
        """Return ``||x_k - x_d||`` of every recorded state (goal: recorded, else 0), or None."""
        if not len(self.state_t):
            return None
        goal = np.zeros(self.states.shape[1]) if self.goal is None or \
            len(self.goal) != self.states.shape[1] else self.goal
        return self.state_t, np.linalg.norm(self.states - goal, axis=1)


def _role(topic: str, whatif: bool) -> Optional[str]:
    """Return what a topic is for a run (``state``, ``cmd``, a metric, ...), or None."""
    parts = [p for p in topic.split('/') if p]
    if (WHATIF in parts) != whatif:
        return None
    if len(parts) >= 2 and parts[-2] in ('controller', 'whatif_controller') and \
            parts[-1] in METRICS + ('command',):
        return parts[-1]
    if parts and parts[-1] in ('state', 'cmd', 'odom', 'goal') and \
            (len(parts) < 2 or parts[-2] != 'controller'):
        return parts[-1]
    return None


def _as_rows(values: List[Sequence[float]]) -> np.ndarray:
    width = max((len(v) for v in values), default=0)
    out = np.full((len(values), width), np.nan)
    for i, v in enumerate(values):
        out[i, :len(v)] = v
    return out


def _u_max(parameters: Dict[str, Dict[str, Any]], whatif: bool) -> Optional[np.ndarray]:
    for node, params in parameters.items():
        parts = [p for p in node.split('/') if p]
        if not parts or not parts[-1].endswith('controller') or (WHATIF in parts) != whatif:
            continue
        value = params.get('u_max')
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value]
        if isinstance(value, list) and value and all(
                isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in value):
            return np.asarray(value, dtype=float)
    return None


def _param_goal(parameters: Dict[str, Dict[str, Any]], whatif: bool) -> Optional[np.ndarray]:
    for node, params in parameters.items():
        parts = [p for p in node.split('/') if p]
        if parts and parts[-1].endswith('controller') and (WHATIF in parts) == whatif:
            goal = params.get('goal')
            if isinstance(goal, list) and goal:
                return np.asarray(goal, dtype=float)
            try:
                from gradnmpc_ros import get_model, model_names
                # A log is data, not code: only a built-in model named by the log is built,
                # never an import string it holds.
                if params.get('model') not in model_names():
                    return None
                return np.asarray(get_model(params['model']).default_goal, dtype=float)
            except Exception:  # noqa: BLE001 - no core or an unknown model: fall back to 0
                return None
    return None


def short_name(stem: str) -> str:
    """Return a log's label: its file stem without the ``-YYYYmmdd-HHMMSS[-N]`` time stamp."""
    return re.sub(r'-\d{8}-\d{6}(-\d+)?$', '', stem) or stem


def load_runs(path, allow_truncated: bool = False) -> List[Run]:
    """
    Read the runs of a log: the recorded run, plus the what-if run if the log has one.

    Raises
    ------
    LogError
        If the file is missing, empty, not MCAP, corrupt or (unless allowed) truncated.
    PlotError
        If the log holds no state, input or controller metric.

    """
    log = LogReader(path, allow_truncated=allow_truncated)
    parameters = log.parameters()
    collected: Dict[bool, Dict[str, List[Tuple[int, Any]]]] = {False: {}, True: {}}
    # Messages are placed by their publish time (the writer's send time): a recorder that
    # joined late receives the nodes' history in a burst, so receive times bunch up and mix
    # the topics' order, while send times keep the run's own order.
    for raw in log.raw_messages():
        for whatif in (False, True):
            role = _role(raw.topic, whatif)
            if role is not None:
                collected[whatif].setdefault(role, []).append(
                    (raw.publish_time_ns or raw.log_time_ns, log.decode(raw)))
    starts = [t for parts in collected.values() for items in parts.values() for t, _ in items]
    if not starts:
        raise PlotError(f'{path}: nothing to plot (no state, cmd or controller metric topic '
                        f'among {sorted(log.channels) or "no topics"})')
    # Time 0 is the first state of the run (the plant's start), else the first message.
    states = [items[0][0] for parts in collected.values() for role, items in parts.items()
              if role == 'state']
    t0 = min(states) if states else min(starts)
    clock = _simulated_clock(collected[False].get('state', []))
    stem = short_name(Path(path).stem)
    runs = []
    for whatif in (False, True):
        found = collected[whatif]
        if not found:
            continue
        run = Run(Path(path), f'{stem} (what-if)' if whatif else stem,
                  parameters=parameters, truncated=log.truncated)
        seconds = {role: clock(np.array([t for t, _ in items]), t0)
                   for role, items in found.items()}
        if 'state' in found:
            run.state_t = seconds['state']
            run.states = _as_rows([list(m.position) for _, m in found['state']])
            run.state_names = tuple(found['state'][-1][1].name)
        # the inputs: the controller's latched history of its commands (every one from the
        # first, however late the recorder matched), else what the log holds of cmd
        source = 'command' if 'command' in found else 'cmd'
        if source in found:
            run.input_t = seconds[source]
            run.inputs = _as_rows([list(m.data) for _, m in found[source]])
        if 'odom' in found:
            run.odom_xy = (np.array([m.pose.pose.position.x for _, m in found['odom']]),
                           np.array([m.pose.pose.position.y for _, m in found['odom']]))
        for name in METRICS:
            if name in found:
                run.metrics[name] = (seconds[name],
                                     np.array([float(m.data) for _, m in found[name]]))
        if 'goal' in found and len(found['goal'][-1][1].data):
            run.goal = np.asarray(list(found['goal'][-1][1].data), dtype=float)
        else:
            run.goal = _param_goal(parameters, whatif)
        run.u_max = _u_max(parameters, whatif)
        runs.append(run)
    return runs


def _simulated_clock(states: List[Tuple[int, Any]]):
    """
    Return a map from log times [ns] to seconds of the run, on the simulator's time line.

    A lockstep run goes faster than real time, so the log (receive) time is not the plant's
    time: every message is dated by the stamp of the last state received before it (a command
    or metric of tick k follows state k), and time 0 is the first state's stamp. Without
    stamped states (or with stamps that go back) the log time since ``t0`` is used.
    """
    log_ns = np.array([t for t, _ in states], dtype=np.int64)
    stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                       for _, m in states], dtype=np.int64)
    simulated = len(stamps) > 1 and np.all(np.diff(stamps) >= 0) and stamps[-1] > stamps[0]

    def clock(times_ns: np.ndarray, t0: int) -> np.ndarray:
        if not simulated:
            return (times_ns - t0) * 1e-9
        index = np.clip(np.searchsorted(log_ns, times_ns, side='right') - 1, 0, None)
        return (stamps[index] - stamps[0]) * 1e-9
    return clock


#: Units of the built-in models' states and inputs (a user model's are drawn without).
UNITS = {
    'unicycle': (('m', 'm', 'rad'), ('m/s', 'rad/s')),
    'satellite': (('-', '-', '-'), ('rad/s', 'rad/s')),
    'double_chain': (('-',) * 5, ('-',) * 3),
    'grimm': (('-', '-'), ('-',)),
}
#: An error axis ends this far below the largest error drawn: lower values are rounding noise
#: of float64 (the lockstep runs reach 1e-30 and below), drawn on the floor.
ERROR_FLOOR = 1e-12
#: Runs whose durations differ by more than this factor get their own panels (time axes).
SHARED_AXIS_RATIO = 5.0
#: A line is broken where no sample came for this many periods ts (the node sent nothing).
GAP_PERIODS = 10.0


def _positive(values: np.ndarray) -> np.ndarray:
    """Return the values with non-positive entries hidden (for a log axis)."""
    values = np.asarray(values, dtype=float)
    return np.where(values > 0, values, np.nan)


def _model(run: Run) -> str:
    for node, params in run.parameters.items():
        if node.rstrip('/').split('/')[-1].endswith(('controller', 'sim')):
            if isinstance(params.get('model'), str):
                return params['model']
    return ''


def _period(run: Run) -> float:
    """Return the run's sampling period ts: the recorded parameter, else the state spacing."""
    for params in run.parameters.values():
        ts = params.get('ts')
        if isinstance(ts, (int, float)) and not isinstance(ts, bool) and ts > 0:
            return float(ts)
    for t in (run.state_t, run.input_t):
        if len(t) > 2:
            return float(np.median(np.diff(t)))
    return math.inf


def broken(t: np.ndarray, values: np.ndarray, max_gap: float) -> Series:
    """
    Return ``(t, values)`` with a NaN row inserted in every gap longer than ``max_gap``.

    Matplotlib breaks a line at NaN, so a stretch in which nothing was sent (a controller that
    was not commanding yet, a stalled node) shows as a gap, not as a straight ramp across it.
    """
    t = np.asarray(t, dtype=float)
    values = np.asarray(values, dtype=float)
    if len(t) < 2 or not math.isfinite(max_gap):
        return t, values
    gaps = np.nonzero(np.diff(t) > max_gap)[0] + 1
    if not len(gaps):
        return t, values
    blank = np.full((len(gaps),) + values.shape[1:], np.nan)
    return (np.insert(t, gaps, (t[gaps - 1] + t[gaps]) / 2.0),
            np.insert(values, gaps, blank, axis=0))


def _duration(run: Run) -> float:
    ends = [t[-1] for t in [run.state_t, run.input_t] + [s[0] for s in run.metrics.values()]
            if len(t)]
    return max(ends, default=0.0)


def panels(runs: Sequence[Run]) -> List[List[Run]]:
    """
    Group runs that share a time axis: durations within :data:`SHARED_AXIS_RATIO`.

    A 0.13 s run next to a 140 s one would be a vertical line at t = 0; each gets its own
    panel instead. A run and its what-if run (the same time line) stay together.
    """
    groups: List[List[Run]] = []
    for run in sorted(runs, key=_duration):
        if groups and _duration(run) <= SHARED_AXIS_RATIO * max(_duration(groups[-1][0]), 1e-9):
            groups[-1].append(run)
        else:
            groups.append([run])
    order = {id(run): i for i, run in enumerate(runs)}
    groups.sort(key=lambda group: min(order[id(r)] for r in group))
    return groups


def _time_axis(ax: Any, group: Sequence[Run]) -> None:
    """Make a panel's time axis the run's whole time line: from its start (0) to its end."""
    end = max([_duration(run) for run in group] + [0.0])
    ax.set_xlim(0.0, end * 1.02 if end > 0 else 1.0)
    ax.set_xlabel('time since the run started [s]')


def _grid(rows: int, columns: int, height: float = 2.0,
          sharex: bool = True) -> Tuple[Figure, np.ndarray]:
    width = 7.0 if columns == 1 else 5.2 * columns
    fig = Figure(figsize=(width, max(3.0, height * rows + 0.8)), layout='constrained')
    axes = fig.subplots(rows, columns, sharex='col' if sharex else False, squeeze=False)
    return fig, axes


def _colors(runs: Sequence[Run]) -> Dict[int, str]:
    return {id(run): f'C{i % 10}' for i, run in enumerate(runs)}


def _legend(fig: Figure, handles: List[Any]) -> None:
    """Put one short legend below the panels, where it covers no data."""
    if handles:
        fig.legend(handles=handles, loc='outside lower center', ncols=min(len(handles), 4),
                   fontsize='small', frameon=False)


def _run_handles(runs: Sequence[Run], colors: Dict[int, str]) -> List[Any]:
    """Return a legend entry per run, or none when every panel holds one run (its title)."""
    from matplotlib.lines import Line2D
    if all(len(group) == 1 for group in panels(runs)) and len(runs) > 1:
        return []
    return [Line2D([], [], color=colors[id(run)], label=run.name) for run in runs]


def _column_titles(axes: np.ndarray, groups: List[List[Run]]) -> None:
    if len(groups) > 1:
        for column, group in enumerate(groups):
            axes[0, column].set_title(', '.join(run.name for run in group), fontsize='medium')


def _label(name: str, unit: Optional[str]) -> str:
    return f'{name} [{unit}]' if unit else name


def error_floor(values: Sequence[np.ndarray]) -> Optional[float]:
    """Return the bottom of an error axis: :data:`ERROR_FLOOR` times the largest error."""
    finite = [v[np.isfinite(v) & (v > 0)] for v in values]
    finite = [v for v in finite if len(v)]
    if not finite:
        return None
    top = max(float(v.max()) for v in finite)
    low = min(float(v.min()) for v in finite)
    return max(low, ERROR_FLOOR * top)


def error_figure(runs: Sequence[Run]) -> Figure:
    """
    Draw predicted ``||e_{k,M}||`` (solid) vs actual state error (dashed), log scale.

    The paper's Figs. 2 and 4-6. One panel per group of runs of similar duration; the error
    axis is floored at :data:`ERROR_FLOOR` times the largest error (values below are drawn on
    the floor), and lines break where no sample came.
    """
    from matplotlib.lines import Line2D
    groups = panels(runs) or [[]]
    colors = _colors(runs)
    fig, axes = _grid(len(groups), 1, height=3.2, sharex=False)
    for ax, group in zip(axes[:, 0], groups):
        drawn = []
        for run in group:
            gap = GAP_PERIODS * _period(run)
            series = []
            if 'predicted_error' in run.metrics:
                series.append((run.metrics['predicted_error'], '-', 'predicted'))
            actual = run.state_error()
            if actual is not None:
                series.append((actual, '--', 'actual'))
            for (t, v), style, what in series:
                t, v = broken(t, _positive(v), gap)
                ax.plot(t, v, linestyle=style, color=colors[id(run)],
                        label=f'{run.name}: {what}')
                drawn.append(v)
        floor = error_floor(drawn)
        ax.set_yscale('log')
        if floor is not None:
            for line in ax.lines:
                line.set_ydata(np.where(np.asarray(line.get_ydata()) < floor, floor,
                                        line.get_ydata()))
            ax.set_ylim(bottom=floor / 2.0)
            if any(np.nanmin(v) < floor for v in drawn if np.isfinite(v).any()):
                ax.text(0.99, 0.97, f'floor {floor:.0e}: lower values are rounding noise, '
                        'drawn on it', transform=ax.transAxes, ha='right', va='top',
                        fontsize='x-small', color='0.35')
        ax.set_ylabel('error norm')
        _time_axis(ax, group)
        ax.grid(True, which='major', alpha=0.3)
        if len(groups) > 1:
            ax.set_title(', '.join(run.name for run in group), fontsize='medium')
    fig.suptitle('Predicted vs actual state error')
    handles = _run_handles(runs, colors) + [
        Line2D([], [], color='0.3', label='predicted ||e_k,M||'),
        Line2D([], [], color='0.3', linestyle='--', label='actual ||x - x_d||')]
    _legend(fig, handles if runs else [])
    return fig


def _component_figure(runs: Sequence[Run], title: str, count: int,
                      draw: Callable[[Any, Run, int, str], None],
                      ylabel: Callable[[int], str]) -> Tuple[Figure, np.ndarray]:
    """Draw one row per component and one column per group of runs (own time axes)."""
    groups = panels(runs) or [[]]
    colors = _colors(runs)
    fig, axes = _grid(count, len(groups))
    for column, group in enumerate(groups):
        for row in range(count):
            ax = axes[row, column]
            for run in group:
                draw(ax, run, row, colors[id(run)])
            if column == 0:
                ax.set_ylabel(ylabel(row))
            ax.grid(True, alpha=0.3)
            _time_axis(ax, group)
            if row < count - 1:
                ax.set_xlabel('')
    _column_titles(axes, groups)
    fig.suptitle(title)
    _legend(fig, _run_handles(runs, colors) if len(runs) > 1 else [])
    return fig, axes


def _units(runs: Sequence[Run], which: int) -> Tuple[str, ...]:
    for run in runs:
        if _model(run) in UNITS:
            return UNITS[_model(run)][which]
    return ()


def _input_labels(runs: Sequence[Run]) -> Tuple[str, ...]:
    """Return the input names of the runs' built-in model (a log holds no input names)."""
    from gradnmpc_ros.core.models import get_model, model_names
    for run in runs:
        if _model(run) in model_names():
            return tuple(get_model(_model(run)).input_labels)
    return ()


def input_figure(runs: Sequence[Run]) -> Figure:
    """Draw each input over time, with ``+-u_max`` dotted when a run was constrained (Fig. 3)."""
    m = max([r.inputs.shape[1] for r in runs if len(r.input_t)] + [1])
    names, units = _input_labels(runs), _units(runs, 1)

    def draw(ax, run, j, color):
        if len(run.input_t) and j < run.inputs.shape[1]:
            t, v = broken(run.input_t, run.inputs[:, j], GAP_PERIODS * _period(run))
            ax.plot(t, v, color=color, label=run.name)
            if run.u_max is not None and j < len(run.u_max):
                for sign in (1.0, -1.0):
                    ax.axhline(sign * run.u_max[j], color=color, linestyle=':', linewidth=1.0,
                               label=f'{run.name}: u_max' if sign > 0 else None)

    def ylabel(j):
        name = names[j] if j < len(names) else f'u{j + 1}'
        return _label(name, units[j] if j < len(units) else None)

    fig, axes = _component_figure(runs, 'Inputs (dotted: +-u_max)' if any(
        r.u_max is not None for r in runs) else 'Inputs', m, draw, ylabel)
    return fig


def state_figure(runs: Sequence[Run]) -> Figure:
    """
    Draw each state component over time, labelled by the JointState names and units.

    An angle (unit rad) is drawn as the controller sees it, unwrapped: the goal is theta = 0,
    not 0 modulo 2 pi. When it leaves [-2 pi, 2 pi] the panel says so and shows the turns on
    a second axis.
    """
    n = max([r.states.shape[1] for r in runs if len(r.state_t)] + [1])
    names = next((r.state_names for r in runs if len(r.state_names) == n), ())
    units = _units(runs, 0)

    def draw(ax, run, i, color):
        if len(run.state_t) and i < run.states.shape[1]:
            t, v = broken(run.state_t, run.states[:, i], GAP_PERIODS * _period(run))
            ax.plot(t, v, color=color, label=run.name)

    def ylabel(i):
        return _label(names[i] if i < len(names) else f'x{i + 1}',
                      units[i] if i < len(units) else None)

    fig, axes = _component_figure(runs, 'States', n, draw, ylabel)
    for i in range(n):
        if i < len(units) and units[i] == 'rad':
            for ax in axes[i]:
                values = np.concatenate([np.asarray(x.get_ydata(), dtype=float)
                                         for x in ax.lines] or [np.zeros(0)])
                if len(values) and np.nanmax(np.abs(values)) > 2.0 * math.pi:
                    turns = ax.secondary_yaxis(
                        'right', functions=(lambda r: r / (2.0 * math.pi),
                                            lambda k: k * 2.0 * math.pi))
                    turns.set_ylabel('turns')
                    ax.text(0.99, 0.97, 'unwrapped: the goal is 0 rad, not 0 mod 2π',
                            transform=ax.transAxes, ha='right', va='top',
                            fontsize='x-small', color='0.35')
    return fig


def _xy(run: Run) -> Optional[Series]:
    names = list(run.state_names)
    if len(run.state_t) and 'x' in names and 'y' in names:
        return run.states[:, names.index('x')], run.states[:, names.index('y')]
    return run.odom_xy


def path_figure(runs: Sequence[Run]) -> Optional[Figure]:
    """Return the x-y path of each unicycle run (from state x, y or odom), or None if none."""
    paths = [(run, _xy(run)) for run in runs]
    paths = [(run, xy) for run, xy in paths if xy is not None and len(xy[0])]
    if not paths:
        return None
    colors = _colors(runs)
    fig, axes = _grid(1, 1, height=5.0)
    ax = axes[0, 0]
    for run, (x, y) in paths:
        ax.plot(x, y, color=colors[id(run)], label=run.name)
        ax.plot(x[:1], y[:1], marker='o', color=colors[id(run)], linestyle='none')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_aspect('equal', adjustable='datalim')
    ax.grid(True, alpha=0.3)
    fig.suptitle('Path (o: start)')
    _legend(fig, _run_handles([run for run, _ in paths], colors) if len(paths) > 1 else [])
    return fig


def step_figure(runs: Sequence[Run]) -> Figure:
    """Draw the accepted step size h and sigma_min(D_k) per tick, log scale."""
    metric_names = ('step_size', 'sigma_min')

    def draw(ax, run, row, color):
        name = metric_names[row]
        if name in run.metrics:
            t, v = run.metrics[name]
            t, v = broken(t, _positive(v), GAP_PERIODS * _period(run))
            ax.plot(t, v, color=color, label=run.name)
        ax.set_yscale('log')

    fig, axes = _component_figure(runs, 'Step size and smallest singular value of D_k', 2, draw,
                                  lambda row: ('step size h', 'sigma_min(D_k)')[row])
    return fig


def distinct(runs: Sequence[Run]) -> List[Run]:
    """
    Drop a run that is drawn already (the original run of a what-if log given next to its log).

    Two runs are the same if they hold the same states and inputs; the first one is kept.
    """
    kept: List[Run] = []
    for run in runs:
        if not any(_same(run, other) for other in kept):
            kept.append(run)
    return kept


def _same(a: Run, b: Run) -> bool:
    if a.states.shape != b.states.shape or a.inputs.shape != b.inputs.shape:
        return False
    if not (len(a.state_t) or len(a.input_t)):
        return False
    return bool(np.array_equal(a.states, b.states, equal_nan=True)
                and np.array_equal(a.inputs, b.inputs, equal_nan=True))


def make_figures(runs: Sequence[Run]) -> Dict[str, Figure]:
    """Return every figure for the runs, by name (``path`` only for runs with x, y)."""
    runs = distinct(runs)
    figures = {'errors': error_figure(runs), 'inputs': input_figure(runs),
               'states': state_figure(runs), 'step': step_figure(runs)}
    path = path_figure(runs)
    if path is not None:
        figures['path'] = path
    return figures


def plot_runs(paths: Sequence, out_dir, fmt: str = 'png',
              allow_truncated: bool = False) -> List[Path]:
    """
    Write the figures of one or more logs (overlaid) into ``out_dir``; return the files.

    Parameters
    ----------
    paths : sequence of path-like
        MCAP logs; each contributes its run(s), labelled by file stem.
    out_dir : path-like
        Created if missing; files are ``<figure>.<fmt>``.
    fmt : {'png', 'svg', 'pdf'}
        Output format.
    allow_truncated : bool
        Use the complete chunks of logs without footer instead of failing.

    Raises
    ------
    LogError, PlotError

    """
    if fmt not in FORMATS:
        raise PlotError(f'format {fmt!r} is not one of {FORMATS}')
    if not paths:
        raise PlotError('no log given')
    runs = [run for path in paths for run in load_runs(path, allow_truncated)]
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PlotError(f'{out}: cannot create the output directory: {exc.strerror}') from None
    written = []
    for name, fig in make_figures(runs).items():
        target = out / f'{name}.{fmt}'
        try:
            fig.savefig(target, format=fmt, dpi=120)
        except OSError as exc:
            raise PlotError(f'{target}: cannot write: {exc.strerror}') from None
        written.append(target)
    return written


@dataclass
class Convergence:
    """One row of the convergence table of a run."""

    name: str
    ticks: int
    tolerance: float
    converged_tick: Optional[int]
    converged_time: Optional[float]
    initial_error: float
    max_error: float
    final_error: float


def convergence_table(path, tolerance: float = 1e-3,
                      allow_truncated: bool = False) -> List[Convergence]:
    """
    Return, per run of a log, the tick at which the state error stays below ``tolerance``.

    The rule of :mod:`~gradnmpc_ros.logs.timeline`, the one ``experiment`` reports: ticks are
    the run's states, the error is |x_k - x_d| of each state (the controller's recorded
    ``state_error`` only for a log without states), time is on the states' clock.
    """
    rows = []
    for run in load_runs(path, allow_truncated):
        series = run.distance_to_goal() or run.state_error()
        if series is None or not len(series[1]):
            continue
        t, errors = series
        tick = convergence_tick(errors, tolerance)
        rows.append(Convergence(run.name, len(errors), tolerance, tick,
                                None if tick is None else float(t[tick] - t[0]),
                                float(errors[0]), float(np.nanmax(errors)), float(errors[-1])))
    return rows


def format_convergence(rows: Sequence[Convergence]) -> str:
    """Return the rows as a Markdown table."""
    lines = ['| run | ticks | tolerance | converged at tick | time [s] | initial | max | final |',
             '| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |']
    for r in rows:
        tick = '-' if r.converged_tick is None else str(r.converged_tick)
        when = '-' if r.converged_time is None else f'{r.converged_time:.2f}'
        lines.append(f'| {r.name} | {r.ticks} | {r.tolerance:g} | {tick} | {when} | '
                     f'{r.initial_error:.3g} | {r.max_error:.3g} | {r.final_error:.3g} |')
    return '\n'.join(lines)


def build_parser() -> argparse.ArgumentParser:
    """Return the command line of ``plot``."""
    parser = argparse.ArgumentParser(
        prog='plot', description='Draw the figures of gradnmpc_ros runs from MCAP logs '
        '(errors, inputs, states, path, step). Several logs overlay; a what-if log draws the '
        'original and the what-if run. No ROS graph needed.',
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog='examples:\n'
        '  ros2 run gradnmpc_ros plot runs/unicycle.mcap -o figs\n'
        '  ros2 run gradnmpc_ros plot runs/a.mcap runs/b.mcap -o figs/ab --format svg\n'
        '  ros2 run gradnmpc_ros plot runs/unicycle.mcap -o figs --convergence 1e-3')
    parser.add_argument('logs', nargs='+', metavar='FILE.mcap', help='recorded runs')
    parser.add_argument('-o', '--output', required=True, metavar='DIR',
                        help='directory for the figures (created if missing)')
    parser.add_argument('--format', choices=FORMATS, default='png', help='default: png')
    parser.add_argument('--allow-truncated', action='store_true',
                        help='plot the complete chunks of a log whose writer was killed')
    parser.add_argument('--convergence', type=float, metavar='TOL',
                        help='also print the convergence table for this tolerance')
    return parser


def main(args: Optional[List[str]] = None) -> int:
    """Run ``plot``; exit 0, 2 with one error line for a bad log or output, 130/143 stopped."""
    from gradnmpc_ros.processes import interruptible
    options = build_parser().parse_args(sys.argv[1:] if args is None else args)
    return interruptible('plot', _plot, options)


def _plot(options) -> int:
    """Draw and tabulate what the command line asks for; return the exit status."""
    try:
        written = plot_runs(options.logs, options.output, options.format,
                            options.allow_truncated)
        if options.convergence is not None:
            rows = [row for path in options.logs
                    for row in convergence_table(path, options.convergence,
                                                 options.allow_truncated)]
            print(format_convergence(rows))
    except (LogError, PlotError) as exc:
        hint = ' (--allow-truncated plots its complete chunks)' \
            if isinstance(exc, LogTruncatedError) else ''
        print(f'plot: error: {exc}{hint}', file=sys.stderr)
        return 2
    for path in written:
        print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
