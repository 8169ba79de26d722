"""
The layout shared by the figures of ``plot``: panels, time axes, colours, legends, gaps, floors.

Runs of similar duration share a panel (a time axis), others get their own; a legend goes below
the panels, where it covers no data; a line breaks where no sample came; an error axis ends
above the rounding noise of float64.
"""

import math
from typing import Any, Dict, List, Optional, Sequence, Tuple

from gradnmpc_ros.logs.runs import Run, run_duration, run_model, run_period, Series
from gradnmpc_ros.logs.timeline import action_end
from matplotlib.figure import Figure
import numpy as np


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


def positive(values: np.ndarray) -> np.ndarray:
    """Return the values with non-positive entries hidden (for a log axis)."""
    values = np.asarray(values, dtype=float)
    return np.where(values > 0, values, np.nan)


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


def panels(runs: Sequence[Run]) -> List[List[Run]]:
    """
    Group runs that share a time axis: durations within :data:`SHARED_AXIS_RATIO`.

    A 0.13 s run next to a 140 s one would be a vertical line at t = 0; each gets its own
    panel instead. A run and its what-if run (the same time line) stay together.
    """
    groups: List[List[Run]] = []
    for run in sorted(runs, key=run_duration):
        if groups and run_duration(run) <= \
                SHARED_AXIS_RATIO * max(run_duration(groups[-1][0]), 1e-9):
            groups[-1].append(run)
        else:
            groups.append([run])
    order = {id(run): i for i, run in enumerate(runs)}
    groups.sort(key=lambda group: min(order[id(r)] for r in group))
    return groups


def time_axis(ax: Any, group: Sequence[Run]) -> None:
    """Make a panel's time axis the runs' window: by default their whole time line from 0."""
    left = min([run.window[0] for run in group if run.window is not None], default=0.0)
    right = max([run.window[1] if run.window is not None else run_duration(run)
                 for run in group] + [left])
    span = right - left
    ax.set_xlim(left, right + 0.02 * span if span > 0 else left + 1.0)
    ax.set_xlabel('time since the run started [s]')


def windowed(runs: Sequence[Run], start: Optional[float] = None,
             end: Optional[float] = None) -> List[Run]:
    """
    Return the runs cut to a time window: the one given, else the action of each panel.

    With ``start`` or ``end`` given, every run keeps ``[start, end]`` (a missing bound: the
    run's start or end). With neither, each panel (:func:`panels`) ends where its runs' action
    ends (:func:`~gradnmpc_ros.logs.timeline.action_end`, the latest of the panel; the whole
    panel when one of its runs never settles).
    """
    if start is not None or end is not None:
        lo = 0.0 if start is None else float(start)
        hi = math.inf if end is None else float(end)
        return [run.within(lo, hi) for run in runs]
    ends: Dict[int, float] = {}
    for group in panels(runs):
        found = [_action_end(run) for run in group]
        if all(e is not None for e in found):
            ends.update({id(run): max(found) for run in group})
    return [run.within(0.0, ends[id(run)]) if id(run) in ends else run for run in runs]


def _action_end(run: Run) -> Optional[float]:
    series = run.distance_to_goal() or run.state_error()
    if series is None:
        return None
    return action_end(series[0], series[1], run_period(run))


def grid(rows: int, columns: int, height: float = 2.0,
         sharex: bool = True) -> Tuple[Figure, np.ndarray]:
    """Return a figure and its (rows, columns) axes, sized for the panels it holds."""
    width = 7.0 if columns == 1 else 5.2 * columns
    fig = Figure(figsize=(width, max(3.0, height * rows + 0.8)), layout='constrained')
    axes = fig.subplots(rows, columns, sharex='col' if sharex else False, squeeze=False)
    return fig, axes


def colors_of(runs: Sequence[Run]) -> Dict[int, str]:
    """Return the colour of each run, by ``id``: matplotlib's cycle in the runs' order."""
    return {id(run): f'C{i % 10}' for i, run in enumerate(runs)}


def partner_colors_of(runs: Sequence[Run]) -> Dict[int, str]:
    """
    Return a second colour of each run, by ``id``: the light partner of its colour in tab20.

    The actual error is drawn in it next to the predicted error in the run's colour, so that
    the two stay apart where they overlap (tab20's even entries are the colours of the cycle).
    """
    from matplotlib import colormaps
    from matplotlib.colors import to_hex
    tab20 = colormaps['tab20']
    return {id(run): to_hex(tab20(2 * (i % 10) + 1)) for i, run in enumerate(runs)}


def legend_below(fig: Figure, handles: List[Any], columns: int = 4) -> None:
    """Put one short legend below the panels, where it covers no data."""
    if handles:
        fig.legend(handles=handles, loc='outside lower center', ncols=min(len(handles), columns),
                   fontsize='small', frameon=False)


def run_handles(runs: Sequence[Run], colors: Dict[int, str]) -> List[Any]:
    """Return a legend entry per run, or none when every panel holds one run (its title)."""
    from matplotlib.lines import Line2D
    if all(len(group) == 1 for group in panels(runs)) and len(runs) > 1:
        return []
    return [Line2D([], [], color=colors[id(run)], label=run.name) for run in runs]


def column_titles(axes: np.ndarray, groups: List[List[Run]]) -> None:
    """Title each column with its runs' names when there are several columns."""
    if len(groups) > 1:
        for column, group in enumerate(groups):
            axes[0, column].set_title(', '.join(run.name for run in group), fontsize='medium')


def axis_label(name: str, unit: Optional[str]) -> str:
    """Return ``name [unit]``, or the name alone without a unit."""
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


def units_of(runs: Sequence[Run], which: int) -> Tuple[str, ...]:
    """Return the units of the runs' built-in model: states (``which`` 0) or inputs (1)."""
    for run in runs:
        if run_model(run) in UNITS:
            return UNITS[run_model(run)][which]
    return ()


def input_labels(runs: Sequence[Run]) -> Tuple[str, ...]:
    """Return the input names of the runs' built-in model (a log holds no input names)."""
    from gradnmpc_ros.core.models import get_model, model_names
    for run in runs:
        if run_model(run) in model_names():
            return tuple(get_model(run_model(run)).input_labels)
    return ()
