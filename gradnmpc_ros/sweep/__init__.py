"""
Sweeps over horizon, saturation, start, noise and seeds: one closed-loop case per CSV row.

The ROS-free API of the ``sweep`` tool: it imports the core, never rclpy. A sweep file (YAML, see
:mod:`gradnmpc_ros.sweep.spec`) names a model and its axes; :func:`load_sweep` expands it into
cases, :func:`run_case` runs one with the core's :func:`~gradnmpc_ros.closed_loop` (or the
CasADi + IPOPT baseline) and :func:`run_sweep` runs them all, on local processes or a Dask
cluster, into a resumable CSV; :func:`report` draws the figures and tables.

Example::

    from gradnmpc_ros.sweep import load_sweep, run_sweep, read_rows
    sweep = load_sweep('sweeps/unicycle_horizon_bound.yaml')
    run_sweep(sweep, 'unicycle.csv', jobs=2)
    rows = read_rows('unicycle.csv')
"""

from .case import BaselineUnavailable, columns, run_case, TIMING
from .results import read_rows, ResultsFile
from .runner import run_sweep, SweepSummary
from .spec import load_sweep, parse_sweep, Sweep, SweepError

__all__ = ['BaselineUnavailable', 'columns', 'load_sweep', 'parse_sweep', 'read_rows', 'report',
           'ResultsFile', 'run_case', 'run_sweep', 'Sweep', 'SweepError', 'SweepSummary',
           'TIMING']


def report(paths, output, fmt='png'):
    """Write summary.md and the figures of sweep CSVs into ``output``; see :mod:`.figures`."""
    from .figures import report as _report
    return _report(paths, output, fmt)
