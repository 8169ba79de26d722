"""
Measure sweeps: cases per second on 1 and 2 local cores and on a 2-worker Dask LocalCluster.

Run (after ``scripts/bootstrap``; dask[distributed] for the cluster row)::

    .venv/bin/python benchmarks/sweep_rate.py                  # 24 unicycle cases per run
    .venv/bin/python benchmarks/sweep_rate.py --cases 48 --max-time 20

The workload is a unicycle sweep from random starts in a 5 m box (M = 100, u_max = 1, random
initial sequence, up to ``--max-time`` simulated seconds each; most park in 3-10 s). Each way runs
the same cases into a fresh CSV; the table gives the wall time, the cases per second, and the
cost of one case (median ``case_seconds`` of the rows: one closed loop, from model build to row)
with its ticks and mean tick time. The start-up of the worker processes (spawn, imports, numba's
cached kernels) is inside the wall time of the pool row; the cluster's own start-up is printed
apart, since a user's cluster is already running.
"""

import argparse
import statistics
import sys
import tempfile
import time

from gradnmpc_ros.sweep import parse_sweep, read_rows, run_sweep
import machine


def workload(cases, max_time):
    """Return the benchmark sweep: ``cases`` unicycle cases from random starts."""
    return parse_sweep({'name': 'sweep_rate', 'model': 'unicycle', 'max_time': max_time,
                        'axes': {'horizon': 100, 'u_max': 1.0, 'initial_sequence': 'random',
                                 'x0': {'box': [[-5, 5], [-5, 5], [-3.14, 3.14]],
                                        'count': cases}}})


def measure(sweep, folder, label, **options):
    """Run the sweep once into a fresh CSV; return a table row."""
    path = f'{folder}/{label.replace(" ", "_")}.csv'
    started = time.perf_counter()
    summary = run_sweep(sweep, path, fresh=True, progress='none', log=open('/dev/null', 'w'),
                        **options)
    wall = time.perf_counter() - started
    rows = read_rows(path)
    assert summary.complete and len(rows) == len(sweep.cases), summary
    cost = statistics.median(row['case_seconds'] for row in rows)
    tick = statistics.mean(row['tick_mean_ms'] for row in rows)
    ticks = statistics.mean(row['ticks'] for row in rows)
    return label, len(rows), wall, len(rows) / wall, cost, ticks, tick


def main(argv=None):
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--cases', type=int, default=24, help='cases per run (default 24)')
    parser.add_argument('--max-time', type=float, default=15.0,
                        help='simulated seconds cap per case (default 15)')
    args = parser.parse_args(argv)
    sweep = workload(args.cases, args.max_time)
    results = []
    with tempfile.TemporaryDirectory() as folder:
        results.append(measure(sweep, folder, '1 core (in-process)', jobs=1))
        results.append(measure(sweep, folder, '2 local processes', jobs=2))
        try:
            from distributed import LocalCluster
        except ImportError:
            print('(no dask.distributed: the cluster row is skipped)', file=sys.stderr)
        else:
            started = time.perf_counter()
            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                              dashboard_address=None, silence_logs=40) as cluster:
                startup = time.perf_counter() - started
                results.append(measure(sweep, folder, '2-worker LocalCluster',
                                       scheduler=cluster.scheduler_address))
            print(f'(LocalCluster start-up, not in its row: {startup:.1f} s)', file=sys.stderr)
    print(f'sweep rate: {len(sweep.cases)} unicycle cases from random starts, M = 100, '
          f'u_max = 1, cap {args.max_time:g} s simulated')
    print('| way | cases | wall [s] | cases/s | one case [s] | ticks/case | mean tick [ms] |')
    print('| --- | ---: | ---: | ---: | ---: | ---: | ---: |')
    for label, count, wall, rate, cost, ticks, tick in results:
        print(f'| {label} | {count} | {wall:.2f} | {rate:.2f} | {cost:.3f} | {ticks:.0f} | '
              f'{tick:.3f} |')
    return 0


if __name__ == '__main__':
    sys.exit(machine.measured(main))
