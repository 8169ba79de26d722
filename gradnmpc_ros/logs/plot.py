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
from dataclasses import dataclass
import math
from pathlib import Path
import sys
from typing import List, Optional, Sequence

from gradnmpc_ros.logs.figures import make_figures
from gradnmpc_ros.logs.layout import windowed
from gradnmpc_ros.logs.mcap_io import LogError, LogTruncatedError
from gradnmpc_ros.logs.runs import distinct, load_runs, PlotError, Run
from gradnmpc_ros.logs.timeline import (
    ACTION_MIN_TICKS, ACTION_SPAN, convergence_tick, SETTLED_FRACTION)
import numpy as np

__all__ = ['Convergence', 'convergence_table', 'format_convergence', 'load_runs', 'main',
           'make_figures', 'plot_runs', 'PlotError', 'Run']


FORMATS = ('png', 'svg', 'pdf')


def plot_runs(paths: Sequence, out_dir, fmt: str = 'png', allow_truncated: bool = False,
              start: Optional[float] = None, end: Optional[float] = None) -> List[Path]:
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
    start, end : float, optional
        The time window [s since the run started]; a missing bound is the run's start or end.
        With neither, each panel zooms to its runs' action (see
        :func:`~gradnmpc_ros.logs.layout.windowed`): up to three settling times.

    Raises
    ------
    LogError, PlotError

    """
    if fmt not in FORMATS:
        raise PlotError(f'format {fmt!r} is not one of {FORMATS}')
    if not paths:
        raise PlotError('no log given')
    check_window(start, end)
    runs = [run for path in paths for run in load_runs(path, allow_truncated)]
    runs = windowed(distinct(runs), start, end)
    if all(run.empty for run in runs):
        raise PlotError(f'nothing to plot between --from {start or 0:g} s and --to '
                        f'{"the end" if end is None else f"{end:g} s"}')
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


def check_window(start: Optional[float], end: Optional[float]) -> None:
    """Raise :class:`PlotError` unless the window bounds are finite, >= 0 and in order."""
    for flag, value in (('--from', start), ('--to', end)):
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise PlotError(f'{flag} {value:g} is not a time >= 0 s')
    if start is not None and end is not None and not start < end:
        raise PlotError(f'--from {start:g} s is not before --to {end:g} s')


def build_parser() -> argparse.ArgumentParser:
    """Return the command line of ``plot``."""
    parser = argparse.ArgumentParser(
        prog='plot', description='Draw the figures of gradnmpc_ros runs from MCAP logs '
        '(errors, inputs, states, path, step). Several logs overlay; a what-if log draws the '
        'original and the what-if run. No ROS graph needed.',
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog='examples:\n'
        '  ros2 run gradnmpc_ros plot runs/unicycle.mcap -o figs\n'
        '  ros2 run gradnmpc_ros plot runs/a.mcap runs/b.mcap -o figs/ab --format svg\n'
        '  ros2 run gradnmpc_ros plot runs/unicycle.mcap -o figs --convergence 1e-3\n'
        '  ros2 run gradnmpc_ros plot runs/unicycle.mcap -o figs --from 0   # the whole run\n'
        f'\ntime window: by default each panel zooms to the action, up to {ACTION_SPAN:g} times\n'
        f'the time at which the state error settles (stays below {SETTLED_FRACTION:g} of its\n'
        f'largest value), at least {ACTION_MIN_TICKS} ticks; a run that never settles is drawn\n'
        "whole. --from/--to set the window instead (a missing bound is the run's start or\n"
        'end), so --from 0 draws the whole run.')
    parser.add_argument('logs', nargs='+', metavar='FILE.mcap', help='recorded runs')
    parser.add_argument('-o', '--output', required=True, metavar='DIR',
                        help='directory for the figures (created if missing)')
    parser.add_argument('--format', choices=FORMATS, default='png', help='default: png')
    parser.add_argument('--allow-truncated', action='store_true',
                        help='plot the complete chunks of a log whose writer was killed')
    parser.add_argument('--convergence', type=float, metavar='TOL',
                        help='also print the convergence table for this tolerance')
    parser.add_argument('--from', dest='start', type=float, metavar='S',
                        help='draw from S seconds after the run started (default: the action)')
    parser.add_argument('--to', dest='end', type=float, metavar='S',
                        help='draw up to S seconds after the run started')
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
                            options.allow_truncated, options.start, options.end)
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
