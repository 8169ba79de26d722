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
``off`` (the shipped configs keep the default ``auto``, which re-seeds a spent plan; it changes
only the constrained double chain's run here, 13755 -> 13144 ticks).
"""

import pathlib
import subprocess
import sys
import time

from gradnmpc_ros import closed_loop, get_model, GradientNMPC, processes
from gradnmpc_ros.core.kernels import backend_label
from gradnmpc_ros.experiment import Config, ConfigError, executable, EXIT_INCOMPLETE
from gradnmpc_ros.logs.mcap_io import LogError, LogReader
from gradnmpc_ros.logs.plot import convergence_table, plot_runs, PlotError
from gradnmpc_ros.ros.cli import config_dir, help_parser
import numpy as np
import yaml

STOP_TIMEOUT = 1.8  # [s] for an interrupted experiment to stop its nodes and itself
# (figure folder, paper figures, [(config stem, label)])
EXAMPLES = (
    ('unicycle', 'Figs. 2-3', ('unicycle', 'unicycle_constrained')),
    ('double_chain', 'Fig. 4', ('double_chain', 'double_chain_constrained')),
    ('satellite', 'Fig. 5', ('satellite', 'satellite_constrained')),
    ('grimm', 'Fig. 6', ('grimm', 'grimm_disturbed')),
)


def offline_tick(config, tolerance, ticks):
    """Return the core's convergence tick (None if not converged), max |u| and backend."""
    sim, ctrl = config.sim, config.controller
    model = get_model(ctrl['model'], ts=ctrl['ts'])
    controller = GradientNMPC(
        model, ctrl['horizon'], u_max=ctrl['u_max'] or None, goal=ctrl.get('goal') or None,
        h0=ctrl['h0'], h_min=ctrl['h_min'], refinement=ctrl['refinement'],
        initial_sequence=ctrl['initial_sequence'], seed=ctrl['seed'],
        error_tolerance=ctrl.get('error_tolerance', 0.0), reseed='off')
    traj = closed_loop(model, controller, sim['x0'], ticks,
                       process_noise=sim['process_noise'], seed=sim['seed'])
    return (traj.converged_tick(tolerance), float(np.abs(traj.inputs).max()),
            backend_label(controller.backend, model))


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
    argv = [str(executable('experiment')), str(paper_exact(configs / f'{stem}.yaml', runs)),
            '--lockstep',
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
                core_tick, core_u, core_backend = offline_tick(config, tolerance, ticks)
                backends['ROS'].add(logged_backend(path))
                backends['core'].add(core_backend)
                for row in convergence_table(path, tolerance):
                    rows.append((folder, figures, stem, config, row, core_tick, core_u))
            written = plot_runs(logs, output / 'figures' / folder)
            for log_path in logs:  # each run alone too: overlaid, the bounded inputs vanish
                plot_runs([log_path], output / 'figures' / folder / log_path.stem)
            print(f'  figures: {", ".join(p.name for p in written)}, and per run', file=out)
    table = format_table(rows, tolerance, backends)
    (output / 'convergence.md').write_text(table + '\n')
    print(table, file=out)
    return failures


def format_table(rows, tolerance, backends):
    """Return the convergence table as Markdown; ``backends``: {'ROS': set, 'core': set}."""
    said = {side: ', '.join(sorted(found)) or '-' for side, found in backends.items()}
    lines = [
        f"Convergence of the paper's examples (|x - x_d| < {tolerance:g} from then on), "
        'measured by `paper` over ROS in lockstep and by the offline core; time = tick x ts. '
        f"Backend: ROS {said['ROS']}; core {said['core']}.",
        '',
        '| example | paper | run | M | u_max | noise | ROS: tick | ROS: time [s] '
        '| core: tick | max abs u | final error |',
        '| --- | --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |',
    ]
    for folder, figures, stem, config, row, core_tick, core_u in rows:
        ctrl, sim = config.controller, config.sim
        bound = ', '.join(f'{u:g}' for u in ctrl['u_max']) or 'none'
        tick = '-' if row.converged_tick is None else str(row.converged_tick)
        when = '-' if row.converged_tick is None else f'{row.converged_tick * ctrl["ts"]:.2f}'
        lines.append(
            f'| {folder} | {figures} | {stem} | {ctrl["horizon"]} | {bound} | '
            f'{sim["process_noise"]:g} | {tick} | {when} | '
            f'{"-" if core_tick is None else core_tick} | {core_u:.3g} | '
            f'{row.final_error:.2g} |')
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
