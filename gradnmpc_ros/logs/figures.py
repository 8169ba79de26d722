"""
The figures of ``plot``, each built by a function that returns its matplotlib Figure.

``errors`` (predicted error ``e_{k,M}`` vs actual state error on a log scale, the paper's Figs. 2
and 4-6), ``inputs`` (each input over time with its bounds ``u_max`` when the run was
constrained, Fig. 3), ``states`` (each state, labelled by the JointState names), ``path`` (x-y
path, unicycle only) and ``step`` (step size and sigma_min(D_k)); a tracking run adds its
reference (dashed, black: on ``path`` for the unicycle, on ``states`` when the reference is
timed) and ``tracking`` (the controller's ``|x_k - r(t_k)|``). Tests and ``paper`` check what
was drawn on the returned figures.
"""

import math
from typing import Any, Callable, Dict, Optional, Sequence, Tuple

from gradnmpc_ros.logs.layout import (
    axis_label, broken, colors_of, column_titles, error_floor, GAP_PERIODS, grid, input_labels,
    legend_below, panels, partner_colors_of, positive, run_handles, time_axis, units_of)
from gradnmpc_ros.logs.runs import distinct, Run, run_period, Series
from matplotlib.figure import Figure
import numpy as np


#: How the errors are drawn: the actual error as a wide light band, the predicted one as a thin
#: line on top of it, so that both show where they coincide (a constrained run).
PREDICTED = {'linestyle': '-', 'linewidth': 1.2, 'zorder': 3}
ACTUAL = {'linestyle': '--', 'linewidth': 2.6, 'zorder': 2}
#: How a reference r(t) is drawn under the runs that follow it.
REFERENCE = {'color': 'black', 'linestyle': '--', 'linewidth': 1.0, 'zorder': 1}


def error_figure(runs: Sequence[Run]) -> Figure:
    """
    Draw predicted ``||e_{k,M}||`` (thin, solid) on actual state error (wide, dashed), log scale.

    The paper's Figs. 2 and 4-6. One panel per group of runs of similar duration; the error
    axis is floored at :data:`ERROR_FLOOR` times the largest error (values below are drawn on
    the floor), and lines break where no sample came.
    """
    from matplotlib.lines import Line2D
    groups = panels(runs) or [[]]
    colors, partners = colors_of(runs), partner_colors_of(runs)
    fig, axes = grid(len(groups), 1, height=3.2, sharex=False)
    for ax, group in zip(axes[:, 0], groups):
        drawn = []
        for run in group:
            gap = GAP_PERIODS * run_period(run)
            series = []
            if 'predicted_error' in run.metrics:
                series.append((run.metrics['predicted_error'], PREDICTED, colors, 'predicted'))
            actual = run.state_error()
            if actual is not None:
                series.append((actual, ACTUAL, partners, 'actual'))
            for (t, v), style, color, what in series:
                t, v = broken(t, positive(v), gap)
                ax.plot(t, v, **style, color=color[id(run)], label=f'{run.name}: {what}')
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
        time_axis(ax, group)
        ax.grid(True, which='major', alpha=0.3)
        if len(groups) > 1:
            ax.set_title(', '.join(run.name for run in group), fontsize='medium')
    fig.suptitle('Predicted vs actual state error')
    handles = []
    for run in runs:
        name = f'{run.name}: ' if len(runs) > 1 else ''
        handles += [Line2D([], [], **PREDICTED, color=colors[id(run)],
                           label=f'{name}predicted ||e_k,M||'),
                    Line2D([], [], **ACTUAL, color=partners[id(run)],
                           label=f'{name}actual ||x - x_d||')]
    legend_below(fig, handles, columns=2)
    return fig


def _component_figure(runs: Sequence[Run], title: str, count: int,
                      draw: Callable[[Any, Run, int, str], None],
                      ylabel: Callable[[int], str],
                      extra_handles: Sequence[Any] = ()) -> Tuple[Figure, np.ndarray]:
    """Draw one row per component and one column per group of runs (own time axes)."""
    groups = panels(runs) or [[]]
    colors = colors_of(runs)
    fig, axes = grid(count, len(groups))
    for column, group in enumerate(groups):
        for row in range(count):
            ax = axes[row, column]
            for run in group:
                draw(ax, run, row, colors[id(run)])
            if column == 0:
                ax.set_ylabel(ylabel(row))
            ax.grid(True, alpha=0.3)
            time_axis(ax, group)
            if row < count - 1:
                ax.set_xlabel('')
    column_titles(axes, groups)
    fig.suptitle(title)
    legend_below(fig, (run_handles(runs, colors) if len(runs) > 1 else []) +
                 list(extra_handles))
    return fig, axes


def input_figure(runs: Sequence[Run]) -> Figure:
    """Draw each input over time, with ``+-u_max`` dotted when a run was constrained (Fig. 3)."""
    m = max([r.inputs.shape[1] for r in runs if len(r.input_t)] + [1])
    names, units = input_labels(runs), units_of(runs, 1)

    def draw(ax, run, j, color):
        if len(run.input_t) and j < run.inputs.shape[1]:
            t, v = broken(run.input_t, run.inputs[:, j], GAP_PERIODS * run_period(run))
            ax.plot(t, v, color=color, label=run.name)
            if run.u_max is not None and j < len(run.u_max):
                for sign in (1.0, -1.0):
                    ax.axhline(sign * run.u_max[j], color=color, linestyle=':', linewidth=1.0,
                               label=f'{run.name}: u_max' if sign > 0 else None)

    def ylabel(j):
        name = names[j] if j < len(names) else f'u{j + 1}'
        return axis_label(name, units[j] if j < len(units) else None)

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
    units = units_of(runs, 0)

    def draw(ax, run, i, color):
        if len(run.state_t) and i < run.states.shape[1]:
            t, v = broken(run.state_t, run.states[:, i], GAP_PERIODS * run_period(run))
            ax.plot(t, v, color=color, label=run.name)
            reference = run.reference
            if reference is not None and reference.t is not None and \
                    i < len(run.state_names) and run.state_names[i] in reference.names:
                column = reference.names.index(run.state_names[i])
                ax.plot(reference.t, reference.states[:, column], **REFERENCE, label='reference')

    def ylabel(i):
        return axis_label(names[i] if i < len(names) else f'x{i + 1}',
                          units[i] if i < len(units) else None)

    from matplotlib.lines import Line2D
    extra = [Line2D([], [], **REFERENCE, label='reference')] if any(
        r.reference is not None and r.reference.t is not None for r in runs) else []
    fig, axes = _component_figure(runs, 'States', n, draw, ylabel, extra)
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


def _goal_xy(run: Run) -> Optional[Tuple[float, float]]:
    """Return the x, y of the run's goal (recorded topic or parameter), or None."""
    goal, names = run.goal, list(run.state_names)
    if goal is None:
        return None
    if 'x' in names and 'y' in names and len(goal) == len(names):
        return float(goal[names.index('x')]), float(goal[names.index('y')])
    return (float(goal[0]), float(goal[1])) if not names and len(goal) >= 2 else None


def path_figure(runs: Sequence[Run]) -> Optional[Figure]:
    """
    Return the x-y path of each unicycle run (from state x, y or odom), or None if none.

    Each path starts at a dot and its goal (the one the log recorded) is a star; a legend
    below names the runs when several are overlaid.
    """
    from matplotlib.lines import Line2D
    paths = [(run, _xy(run)) for run in runs]
    paths = [(run, xy) for run, xy in paths if xy is not None and len(xy[0])]
    if not paths:
        return None
    colors = colors_of(runs)
    fig, axes = grid(1, 1, height=5.0)
    ax = axes[0, 0]
    goals = 0
    references = [run.reference for run, _ in paths if run.reference is not None
                  and run.reference.names[:2] == ('x', 'y')]
    for reference in references[:1]:
        ax.plot(reference.states[:, 0], reference.states[:, 1], **REFERENCE, label='reference')
    for run, (x, y) in paths:
        ax.plot(x, y, color=colors[id(run)], label=run.name)
        ax.plot(x[:1], y[:1], marker='o', color=colors[id(run)], linestyle='none')
        goal = _goal_xy(run)
        if goal is not None:
            goals += 1
            ax.plot([goal[0]], [goal[1]], marker='*', markersize=14, color=colors[id(run)],
                    markeredgecolor='black', linestyle='none', label=f'{run.name}: goal')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_aspect('equal', adjustable='datalim')
    ax.grid(True, alpha=0.3)
    fig.suptitle('Path')
    handles = [Line2D([], [], color=colors[id(run)], label=run.name) for run, _ in paths] \
        if len(paths) > 1 else []
    handles.append(Line2D([], [], color='0.3', marker='o', linestyle='none', label='start'))
    if references:
        handles.append(Line2D([], [], **REFERENCE, label='reference'))
    if goals:
        handles.append(Line2D([], [], color='0.7', marker='*', markersize=12,
                              markeredgecolor='black', linestyle='none', label='goal'))
    legend_below(fig, handles)
    return fig


def open_loop_times(run: Run) -> np.ndarray:
    """
    Return the times of the run's open-loop ticks (h = 0: no Armijo step decreased the error).

    From the controller's ``open_loop`` topic, else the ticks whose step size is 0.
    """
    if 'open_loop' in run.metrics:
        t, v = run.metrics['open_loop']
        return np.asarray(t)[np.asarray(v) > 0.5]
    if 'step_size' in run.metrics:
        t, v = run.metrics['step_size']
        return np.asarray(t)[np.asarray(v) == 0]
    return np.zeros(0)


def step_figure(runs: Sequence[Run]) -> Figure:
    """
    Draw the accepted step size h and sigma_min(D_k) per tick, log scale.

    An open-loop tick (h = 0) has no point on the log axis: it is marked by an ``x`` at the
    bottom of the step-size panel, and the legend says how many there were.
    """
    from matplotlib.lines import Line2D
    metric_names = ('step_size', 'sigma_min')
    open_loop = {id(run): open_loop_times(run) for run in runs}

    def draw(ax, run, row, color):
        name = metric_names[row]
        if name in run.metrics:
            t, v = run.metrics[name]
            t, v = broken(t, positive(v), GAP_PERIODS * run_period(run))
            ax.plot(t, v, color=color, label=run.name)
        ticks = open_loop[id(run)]
        if row == 0 and len(ticks):
            ax.plot(ticks, np.full(len(ticks), 0.04), transform=ax.get_xaxis_transform(),
                    marker='x', color=color, linestyle='none', clip_on=False,
                    label=f'{run.name}: open loop (h = 0)')
        ax.set_yscale('log')

    count = sum(len(t) for t in open_loop.values())
    extra = [Line2D([], [], color='0.3', marker='x', linestyle='none',
                    label=f'open loop, h = 0 ({count} ticks)')] if count else []
    fig, axes = _component_figure(runs, 'Step size and smallest singular value of D_k', 2, draw,
                                  lambda row: ('step size h', 'sigma_min(D_k)')[row], extra)
    return fig


def tracking_figure(runs: Sequence[Run]) -> Optional[Figure]:
    """
    Return the tracking error ``|x_k - r(t_k)|`` per tick of the runs that followed a reference.

    The controller's ``tracking_error`` (angles modulo 2 pi, the whole state), on a linear axis
    (it is zero where a run sits on its reference); None if no run has it.
    """
    tracked = [run for run in runs if 'tracking_error' in run.metrics]
    if not tracked:
        return None

    def draw(ax, run, row, color):
        if run in tracked:
            t, v = broken(*run.metrics['tracking_error'], GAP_PERIODS * run_period(run))
            ax.plot(t, v, color=color, label=run.name)

    fig, _ = _component_figure(runs, 'Tracking error', 1, draw,
                               lambda row: '|x_k - r(t_k)|')
    return fig


def make_figures(runs: Sequence[Run]) -> Dict[str, Figure]:
    """
    Return every figure for the runs, by name.

    ``path`` only for runs with x, y; ``tracking`` only for runs that followed a reference.
    """
    runs = distinct(runs)
    figures = {'errors': error_figure(runs), 'inputs': input_figure(runs),
               'states': state_figure(runs), 'step': step_figure(runs)}
    for name, make in (('path', path_figure), ('tracking', tracking_figure)):
        figure = make(runs)
        if figure is not None:
            figures[name] = figure
    return figures
