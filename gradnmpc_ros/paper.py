"""
Reproduce Section III of Wen & Jung: every example over ROS, recorded, plotted, tabulated.

Run::

    ros2 run gradnmpc_ros paper --output docs        # --no-run re-plots the kept logs

For each example (unicycle, double chain, satellite: unconstrained and constrained; Grimm's
example: nominal and with state noise) it runs ``experiment <config> --lockstep`` (simulator,
controller and recorder as separate processes over DDS), keeps the MCAP logs under ``--runs``,
draws each pair overlaid with :func:`gradnmpc_ros.logs.plot.plot_runs` into
``<output>/figures/<example>/`` (each run alone into ``.../<example>/<run>/``) and writes
``<output>/convergence.md``: for each run the tick at which the state error stays below the
tolerance, measured from the log, next to the same number from the offline core
(:func:`gradnmpc_ros.closed_loop`), which lockstep reproduces.

Each experiment runs on a private ROS domain of its own (named in ``experiments.log``), and an
example whose log is incomplete (``experiment`` exit 3: messages lost, states missing, or a log
that does not show the convergence) fails, named with what it lost. Every run uses the paper's
Algorithm 1 as printed: the controller's ``reseed`` is set to
``off`` (the shipped configs keep the default ``auto``, which re-seeds a spent plan; of the
shipped examples it changes only the constrained double chain's run).

The table states what holds on any machine: the two saturated runs (thousands of ticks, chaotic
in their rounding) by the spread of their tick over floating-point perturbations
(:data:`ROUNDING_SPREAD`), the others by their exact tick, and the settled error as a bound
(:data:`ERROR_BOUNDS`). The exact ticks of this machine go to the output above the table.
"""

import pathlib
import subprocess
import sys
import time

from gradnmpc_ros import closed_loop, get_model, GradientNMPC, processes
from gradnmpc_ros.core.kernels import backend_label
from gradnmpc_ros.experiment import Config, ConfigError, EXIT_INCOMPLETE
from gradnmpc_ros.logs.mcap_io import LogError, LogReader
from gradnmpc_ros.logs.plot import convergence_table, plot_runs, PlotError
from gradnmpc_ros.ros.cli import config_dir, help_parser
import numpy as np
import yaml

STOP_TIMEOUT = 1.8  # [s] for an interrupted experiment to stop its nodes and itself
# Ticks (first, last) over which the saturated runs' convergence spreads with the rounding,
# widened: the numba or the numpy backend, each with each OPENBLAS_CORETYPE an x86-64 OpenBLAS
# offers, NUMBA_CPU_NAME=generic, a 1e-12 relative jitter of x0 (benchmarks/rounding.py;
# measured 2730-3909 and 13518-17485). A tick outside its spread is printed as it is and counts
# as a failure: the README's claim does not hold.
ROUNDING_SPREAD = {
    'unicycle_constrained': (2500, 5000),
    'double_chain_constrained': (12000, 20000),
}
# The error of a converged noise-free run once settled is rounding noise: stated as "< bound",
# the smallest of these above it (the last rung for a run that stops as soon as it settles).
ERROR_BOUNDS = (1e-20, 1e-12)

# (figure folder, paper figures, [(config stem, label)])
EXAMPLES = (
    ('unicycle', 'Figs. 2-3', ('unicycle', 'unicycle_constrained')),
    ('double_chain', 'Fig. 4', ('double_chain', 'double_chain_constrained')),
    ('satellite', 'Fig. 5', ('satellite', 'satellite_constrained')),
    ('grimm', 'Fig. 6', ('grimm', 'grimm_disturbed')),
)


def core_loop(config, ticks, shipped=False):
    """
    Run the core's closed loop on a config for ``ticks``; return its trajectory and controller.

    As `paper` runs it (Algorithm 1 as printed, ``reseed: off``), or ``shipped``: with the
    config's own ``reseed`` and ``reseed_threshold``.
    """
    sim, ctrl = config.sim, config.controller
    model = get_model(ctrl['model'], ts=ctrl['ts'])
    reseed = ({'reseed': ctrl['reseed'], 'reseed_threshold': ctrl['reseed_threshold']}
              if shipped else {'reseed': 'off'})
    controller = GradientNMPC(
        model, ctrl['horizon'], u_max=ctrl['u_max'] or None, goal=ctrl.get('goal') or None,
        h0=ctrl['h0'], h_min=ctrl['h_min'], refinement=ctrl['refinement'],
        initial_sequence=ctrl['initial_sequence'], seed=ctrl['seed'],
        error_tolerance=ctrl.get('error_tolerance', 0.0), **reseed)
    return closed_loop(model, controller, sim['x0'], ticks,
                       process_noise=sim['process_noise'], seed=sim['seed']), controller


def offline_tick(config, tolerance, ticks):
    """
    Run the core as `paper` does to ``ticks``; return its tick, max |u|, settled error, backend.

    The tick is the convergence tick, the settled error the largest from ``settle_time`` after
    it on (both None if the run does not converge).
    """
    traj, controller = core_loop(config, ticks)
    tick = traj.converged_tick(tolerance)
    settled = None
    if tick is not None:
        settle = int(round(config.experiment['settle_time'] / config.controller['ts']))
        settled = float(traj.errors()[tick + settle:].max(initial=0.0))
    return (tick, float(np.abs(traj.inputs).max()), settled,
            backend_label(controller.backend, controller.model))


def logged_backend(path):
    """Return the backend the run's controller reported, as its log recorded it."""
    return LogReader(path).backends().get('/controller', 'not recorded')


def paper_exact(config, runs):
    """Write a copy of ``config`` into ``runs`` with the controller's ``reseed: off``."""
    data = yaml.safe_load(config.read_text())
    for key, section in data.items():
        if key.endswith('controller'):
            section.setdefault('ros__parameters', {})['reseed'] = 'off'
    copy = runs / config.name
    copy.write_text(yaml.safe_dump(data, sort_keys=False))
    return copy


def run_example(stem, configs, runs, tolerance, log):
    """
    Run one config in lockstep with the recorder; return (mcap path, exit code, seconds, verdict).

    ``verdict`` is the experiment's own first summary line (``experiment x.yaml: ...``).
    """
    target = runs / f'{stem}.mcap'
    if target.exists():
        target.unlink()
    started = time.monotonic()
    argv = [str(processes.executable('experiment')),
            str(paper_exact(configs / f'{stem}.yaml', runs)), '--lockstep',
            '--tolerance', f'{tolerance:g}', '--output', str(target)]
    child = processes.start(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, text=True)
    try:
        output, _ = child.communicate()
    except processes.Interrupted as stop:
        # the experiment stops its own children (within INTERRUPT_TIMEOUT) on the same signal
        processes.ignore_signals()
        processes.stop([child], STOP_TIMEOUT, stop.signum)
        raise
    log.write(output)
    said = [line for line in output.splitlines()
            if line.startswith('experiment ') and not line.startswith('experiment: ')]
    return target, child.returncode, time.monotonic() - started, (said or [''])[0]


def expected(config, code):
    """
    Whether an experiment's exit code is what the example should give.

    A noise-free example converges (exit 0). Under state noise (``process_noise`` > 0, Grimm's
    disturbed case, Fig. 6) the error stays at the noise level, above the tolerance, so "not
    converged" (exit 1) is the expected outcome there, not a failure.
    """
    disturbed = config.sim['process_noise'] > 0.0
    return code == 0 or (code == 1 and disturbed)


def verdict(config, code, tolerance, said=''):
    """
    Return the one-line outcome of an example's experiment (see :func:`expected`).

    ``said`` is the experiment's first summary line: an incomplete log (exit 3) is named
    with what it lost.
    """
    if code == EXIT_INCOMPLETE:
        lost = said.split(': ', 1)[-1] if said else 'INCOMPLETE LOG'
        return f'FAILED, the log is incomplete: {lost}'
    if code == 0:
        return 'converged'
    if code == 1 and expected(config, code):
        return (f'not converged to {tolerance:g}, as expected: state noise '
                f"{config.sim['process_noise']:g} keeps the error at the noise level")
    return f'FAILED (experiment exit {code}; see experiments.log)'


def reproduce(output, runs, tolerance=1e-3, only=None, out=sys.stdout, rerun=True):
    """Run (unless ``rerun`` is false: reuse the logs), plot and tabulate; return the failures."""
    configs = config_dir()
    output, runs = pathlib.Path(output), pathlib.Path(runs)
    runs.mkdir(parents=True, exist_ok=True)
    rows, failures, backends = [], 0, {'ROS': set(), 'core': set()}
    with open(runs / 'experiments.log', 'a') as log:
        for folder, figures, stems in EXAMPLES:
            if only and folder not in only:
                continue
            logs = []
            for stem in stems:
                config = Config(configs / f'{stem}.yaml')
                if rerun:
                    path, code, seconds, said = run_example(stem, configs, runs, tolerance,
                                                            log)
                    print(f'{stem}: {verdict(config, code, tolerance, said)} in '
                          f'{seconds:.0f} s (backend '
                          f'{logged_backend(path) if path.exists() else "-"}) -> {path}',
                          file=out, flush=True)
                    failures += not expected(config, code)
                else:
                    path = runs / f'{stem}.mcap'
                logs.append(path)
                ticks = int(round(config.experiment['max_time'] / config.controller['ts']))
                *core, core_backend = offline_tick(config, tolerance, ticks)
                backends['ROS'].add(logged_backend(path))
                backends['core'].add(core_backend)
                for row in convergence_table(path, tolerance):
                    rows.append((folder, figures, stem, config, row, *core))
                    failures += not spread_holds(stem, row.converged_tick, core[0], out)
            written = plot_runs(logs, output / 'figures' / folder)
            for log_path in logs:  # each run alone too: overlaid, the bounded inputs vanish
                plot_runs([log_path], output / 'figures' / folder / log_path.stem)
            print(f'  figures: {", ".join(p.name for p in written)}, and per run', file=out)
    table = format_table(rows, tolerance, backends)
    (output / 'convergence.md').write_text(table + '\n')
    print(table, file=out)
    return failures


def spread_holds(stem, ros_tick, core_tick, out):
    """Print the exact ticks of a run the table states by its spread; whether both lie in it."""
    if stem not in ROUNDING_SPREAD:
        return True
    first, last = ROUNDING_SPREAD[stem]
    inside = all(tick is not None and first <= tick <= last for tick in (ros_tick, core_tick))
    print(f'  {stem}: ROS tick {"none in the log" if ros_tick is None else ros_tick}, '
          f'core tick {core_tick} '
          f'({"within" if inside else "OUTSIDE"} the stated {first}-{last})', file=out)
    return inside


def tick_cells(stem, tick, ts):
    """Return a run's (tick, time [s]) cells: the stated spread when the tick lies in it."""
    if tick is None:
        return '-', '-'
    first, last = ROUNDING_SPREAD.get(stem, (tick, tick))
    if first < last and first <= tick <= last:
        return f'{first}-{last}', f'{first * ts:.0f}-{last * ts:.0f}'
    return str(tick), f'{tick * ts:.2f}'


def error_cell(final, settled):
    """Return the final-error cell: a bound once the run has settled, else 2 digits."""
    worst = final if settled is None else max(final, settled)
    bound = None if settled is None else next((b for b in ERROR_BOUNDS if worst < b), None)
    return f'{final:.2g}' if bound is None else f'< {bound:g}'


def format_table(rows, tolerance, backends):
    """Return the convergence table as Markdown; ``backends``: {'ROS': set, 'core': set}."""
    said = {side: ', '.join(sorted(found)) or '-' for side, found in backends.items()}
    lines = [
        f"Convergence of the paper's examples (|x - x_d| < {tolerance:g} from then on), "
        'measured by `paper` over ROS in lockstep and by the offline core; time = tick x ts; '
        'a range of ticks is the spread over rounding of a saturated run, an error "< b" a bound '
        f"on the error once settled. Backend: ROS {said['ROS']}; core {said['core']}.",
        '',
        '| example | paper | run | M | u_max | noise | ROS: tick | ROS: time [s] '
        '| core: tick | max abs u | final error |',
        '| --- | --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |',
    ]
    for folder, figures, stem, config, row, core_tick, core_u, settled in rows:
        ctrl, sim = config.controller, config.sim
        bound = ', '.join(f'{u:g}' for u in ctrl['u_max']) or 'none'
        tick, when = tick_cells(stem, row.converged_tick, ctrl['ts'])
        lines.append(
            f'| {folder} | {figures} | {stem} | {ctrl["horizon"]} | {bound} | '
            f'{sim["process_noise"]:g} | {tick} | {when} | '
            f'{tick_cells(stem, core_tick, ctrl["ts"])[0]} | {core_u:.3g} | '
            f'{error_cell(row.final_error, settled)} |')
    return '\n'.join(lines)


def main(argv=None):
    """Parse the command line and reproduce the examples; exit 0, 1 (a run failed) or 2."""
    parser = help_parser(
        'paper', __doc__.strip().splitlines()[0] + ' Exit 0 when every example behaves as '
        'expected (the noisy grimm_disturbed is expected not to reach the tolerance), 1 if one '
        'does not, 2 on a bad argument, 130 interrupted by Ctrl-C (143: SIGTERM; the running '
        'experiment and its nodes are stopped).',
        ['ros2 run gradnmpc_ros paper --output docs                # all examples, ~5 min',
         'ros2 run gradnmpc_ros paper --only grimm --output /tmp/paper --runs /tmp/paper/runs',
         'ros2 run gradnmpc_ros paper --no-run                      # re-plot the kept logs'])
    parser.add_argument('--output', default='docs', help='figures and table (default docs; '
                        'created if missing)')
    parser.add_argument('--runs', default='runs/paper', help='MCAP logs (default runs/paper; '
                        'created if missing)')
    parser.add_argument('--tolerance', type=float, default=1e-3,
                        help='state error that counts as converged (default 1e-3)')
    parser.add_argument('--only', nargs='+', choices=[e[0] for e in EXAMPLES],
                        help='run only these examples')
    parser.add_argument('--no-run', action='store_true',
                        help='do not run the experiments: plot and tabulate the logs in --runs')
    args = parser.parse_args(argv)
    return processes.interruptible('paper', _reproduce, args,
                                   note=f'the logs of the finished runs are kept in {args.runs}')


def _reproduce(args):
    """Reproduce what the command line asks for; return the exit status."""
    try:
        failures = reproduce(args.output, args.runs, args.tolerance, args.only,
                             rerun=not args.no_run)
    except (ConfigError, FileNotFoundError, LogError, PlotError, OSError) as error:
        print(f'paper: error: {error}', file=sys.stderr)
        return 2
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
