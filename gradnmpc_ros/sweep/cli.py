"""
``sweep``: run a sweep file's cases (locally or on a Dask cluster) and report them.

Run::

    ros2 run gradnmpc_ros sweep run unicycle_horizon_bound -o unicycle.csv   # installed sweeps/
    ros2 run gradnmpc_ros sweep run my_sweep.yaml --jobs 2                   # or a file
    ros2 run gradnmpc_ros sweep run my_sweep.yaml --scheduler tcp://host:8786
    ros2 run gradnmpc_ros sweep report unicycle.csv -o docs/sweeps/unicycle
    ros2 run gradnmpc_ros sweep docs --output docs/sweeps         # every shipped sweep

Running again with the same ``--output`` resumes: the cases already in the CSV are not run again.
Exit status: 0 every case has a row, 1 some cases were refused or failed, 2 a bad sweep file,
CSV or option (one line naming it), 130 interrupted by Ctrl-C, 143 by SIGTERM (the rows written
so far are kept; the cases under way are stopped).
"""

import argparse
import pathlib
import sys
import textwrap

from .spec import load_sweep, SweepError

__all__ = ['main', 'RERUN_SPREAD', 'rounding_note', 'sweep_dir']

# How far a rerun of a shipped row may move its ticks (a fraction): measured by rerunning rows
# of docs/sweeps under other rounding (test_sweep_docs's sample, issue 17: up to 39 %, the
# saturated satellite), then widened.
RERUN_SPREAD = 0.5


def sweep_dir():
    """Return the installed sweeps folder (share/gradnmpc_ros/sweeps), else the source one."""
    try:
        from ament_index_python.packages import get_package_share_directory
        installed = pathlib.Path(get_package_share_directory('gradnmpc_ros'), 'sweeps')
        if installed.is_dir():
            return installed
    except (ImportError, LookupError, ValueError):
        pass
    return pathlib.Path(__file__).resolve().parents[2] / 'sweeps'


def _resolve(name):
    """Return the sweep file: a path, or the name of a shipped sweep (with or without .yaml)."""
    path = pathlib.Path(name)
    if path.exists() or path.parent != pathlib.Path('.'):
        return path
    shipped = sweep_dir() / (name if name.endswith('.yaml') else name + '.yaml')
    return shipped if shipped.exists() else path


def build_parser():
    """Return the command line of ``sweep``."""
    # The --help layout of every executable (gradnmpc_ros.ros.cli.help_parser), built here with
    # argparse alone: importing gradnmpc_ros.ros imports rclpy, and the sweep tool must run
    # where ROS is not installed (a Dask cluster's machines).
    folder = sweep_dir()
    shipped = sorted(p.stem for p in folder.glob('*.yaml')) if folder.is_dir() else []
    examples = ['ros2 run gradnmpc_ros sweep run unicycle_horizon_bound -o unicycle.csv',
                'ros2 run gradnmpc_ros sweep run my_sweep.yaml --jobs 2',
                'ros2 run gradnmpc_ros sweep report unicycle.csv -o docs/sweeps/unicycle',
                'ros2 run gradnmpc_ros sweep docs --output docs/sweeps']
    parts = [f'shipped sweeps ({folder}):\n' + textwrap.fill(
        ', '.join(shipped), 92, initial_indent='  ', subsequent_indent='  ')] if shipped else []
    parts.append('examples:\n' + '\n'.join(f'  {line}' for line in examples))
    parser = argparse.ArgumentParser(
        prog='sweep', description='Sweep horizon, saturation, start, noise and seeds over the '
        "core's offline closed loop; one CSV row per case; figures and tables. No ROS graph. "
        '`sweep run -h`, `sweep report -h` give the options of each command.',
        epilog='\n\n'.join(parts), formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', required=True)
    run = sub.add_parser('run', help='run the cases of a sweep file (resumes an existing CSV)')
    run.add_argument('sweep', help='sweep file (YAML), or the name of a shipped sweep')
    run.add_argument('-o', '--output', metavar='CSV',
                     help='results table (default: <sweep name>.csv here)')
    run.add_argument('-j', '--jobs', type=int, help='local worker processes (default: cores)')
    run.add_argument('--scheduler', metavar='ADDRESS',
                     help='run on this Dask distributed scheduler (tcp://host:8786)')
    run.add_argument('--fresh', action='store_true', help='replace an existing CSV')
    run.add_argument('--progress', choices=('auto', 'bar', 'plain', 'none'), default='auto',
                     help='progress display (auto: tqdm if installed, else plain lines)')
    run.add_argument('--dry-run', action='store_true', help='check the file, print the cases')
    report = sub.add_parser('report', help='tables and figures from sweep CSVs')
    report.add_argument('csv', nargs='+', help='results tables (one model; rows are pooled)')
    report.add_argument('-o', '--output', required=True, metavar='DIR',
                        help='directory for summary.md and the figures')
    report.add_argument('--format', choices=('png', 'svg', 'pdf'), default='png')
    docs = sub.add_parser('docs', help='run (or resume) the shipped sweeps and report each')
    docs.add_argument('--output', default='docs/sweeps', metavar='DIR',
                      help='one folder per sweep and index.md (default: docs/sweeps)')
    docs.add_argument('--only', nargs='+', metavar='NAME', help='only these shipped sweeps')
    docs.add_argument('-j', '--jobs', type=int, help='local worker processes (default: cores)')
    return parser


def _interrupted(error):
    """
    Return the Ctrl-C (or SIGTERM) that ``error`` is or was caused by, else None.

    A KeyboardInterrupt raised while numba's dispatcher runs (loading a compiled kernel)
    comes out as a SystemError caused by it.
    """
    while error is not None:
        if isinstance(error, KeyboardInterrupt):
            return error
        error = error.__cause__ or error.__context__
    return None


def main(args=None):
    """Run ``sweep``; see the module docstring for the exit status."""
    from gradnmpc_ros import processes
    previous = processes.raise_on_signals()  # SIGTERM too: stop the workers, keep the rows
    try:
        return _main(args)
    finally:
        processes.restore_signals(previous)


def _main(args):
    """Run the sweep command of a command line; return the exit status."""
    options = build_parser().parse_args(sys.argv[1:] if args is None else args)
    try:
        if options.command == 'report':
            from .figures import report
            for path in report(options.csv, options.output, options.format):
                print(path)
            return 0
        if options.command == 'docs':
            return publish(options.output, options.only, options.jobs)
        sweep = load_sweep(_resolve(options.sweep))
        if options.dry_run:
            print(f'sweep {sweep.name}: {len(sweep.cases)} cases of model {sweep.model}')
            for name, values in sweep.axes.items():
                print(f'  {name}: {len(values)} value(s): {_short(values)}')
            return 0
        from .runner import run_sweep
        output = options.output or f'{sweep.name}.csv'
        summary = run_sweep(sweep, output, options.jobs, options.scheduler, options.fresh,
                            options.progress)
    except SweepError as exc:
        print(f'sweep: error: {exc}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, SystemError) as exc:
        interrupt = _interrupted(exc)
        if interrupt is None:
            raise
        print('sweep: interrupted; the rows written so far are kept (run again to resume)',
              file=sys.stderr)
        return getattr(interrupt, 'exit_code', 130)
    print(f'sweep {sweep.name}: {summary.ran} cases run in {summary.seconds:.1f} s, '
          f'{summary.already_done} were done before; {summary.refused} refused, '
          f'{summary.failed} failed; rows in {output}')
    return 0 if summary.complete else 1


def publish(output, only=None, jobs=None):
    """Run (resuming) every shipped sweep into ``output``/<name>/results.csv and report it."""
    from .figures import choosing_table, horizon_table, report, summary_table
    from .results import read_rows
    from .runner import run_sweep
    files = sorted(sweep_dir().glob('*.yaml'))
    names = [path.stem for path in files]
    unknown = sorted(set(only or ()) - set(names))
    if unknown:
        raise SweepError(f"--only {unknown[0]}: no such shipped sweep ({', '.join(names)})")
    index = ['# Sweeps', '', 'Made by `sweep docs` (each sweep file in `sweeps/`, run on the '
             "core's offline closed loop; one folder per sweep with its CSV, tables and "
             'figures).', '', rounding_note(), '']
    status = 0
    for path in files:
        folder = pathlib.Path(output, path.stem)
        if only is None or path.stem in only:
            sweep = load_sweep(path)
            summary = run_sweep(sweep, folder / 'results.csv', jobs)
            status = status or (0 if summary.complete else 1)
            report([folder / 'results.csv'], folder)
        if not (folder / 'results.csv').exists():
            continue
        rows = read_rows(folder / 'results.csv')
        description = load_sweep(path).settings['description'] or path.stem
        index += [f'## [{path.stem}]({path.stem}/summary.md): {description}', '',
                  horizon_table(rows) or summary_table(rows), '']
    choosing = choosing_table(output)
    if choosing:
        index[6:6] = [
            "Time to |x| < 1e-3 from the paper's starts against the horizon M, per bound; beside "
            'it Algorithm 1 and the IPOPT NMPC on the same cases, with the mean tick time (the '
            "README's section Choosing M and u_max):", '', choosing, '']
    pathlib.Path(output, 'index.md').write_text('\n'.join(index) + '\n')
    print(pathlib.Path(output, 'index.md'))
    return status


def rounding_note():
    """Return the index's paragraph on what a rerun on another machine keeps."""
    return (
        'Rounding: a row is what one machine computed (the `backend` column says which path). '
        'A rerun elsewhere, or with `GRADNMPC_BACKEND=numpy`, agrees on which cases converge '
        'and, without a bound, on the tick (M + 2 to M + 4); a run that spends many ticks '
        f'saturated moves by up to {RERUN_SPREAD:.0%} of its ticks, as the last bits decide its '
        'Armijo halvings (the satellite at u_max 5, M = 10: 3.4-5.8 s over OpenBLAS kernels and '
        'backends, a chain start 12.8-16.6 s). Final errors far below the tolerance are '
        'rounding noise: read them as bounds.')


def _short(values, limit=6):
    text = ', '.join(map(str, values[:limit]))
    return text + (', ...' if len(values) > limit else '')


if __name__ == '__main__':
    sys.exit(main())
