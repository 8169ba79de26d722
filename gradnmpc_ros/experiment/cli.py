"""
Run one example end to end: simulator, controller and recorder, then a one-screen summary.

    experiment unicycle.yaml                        # real time, recorded to runs/
    experiment config/unicycle.yaml --lockstep --no-record --tolerance 1e-3

A config that is not a path to a file is looked up by name in the installed
``share/gradnmpc_ros/config`` (``unicycle.yaml`` or ``unicycle``), as launch's ``config:=`` is.

The three nodes run as separate processes (the installed executables, found through the ament
index the way ``ros2 run`` finds them), each in its own process group with the config as
``--params-file``. A small watcher node follows ``state``, the command and the controller's
``~/compute_time`` and stops the run when the state error |x - x_d| has stayed below the
tolerance for ``settle_time`` simulated seconds, or when ``max_time`` simulated seconds passed.
The recorder is stopped last, with SIGINT, so it finalizes its file.

A config with a ``reference`` section (``tracking/unicycle_figure8`` and the other shipped
``config/tracking`` files) is a tracking run (:mod:`.track`): the reference is sent to the
controller on ``plan`` (unicycle) or ``reference`` before the first state, the run stops no
earlier than the reference's end plus ``settle_time``, and the summary adds the RMS and max
tracking error after the first lap and the reference's end (doc/tracking.md).

Every run is on a private ROS domain of its own (:mod:`gradnmpc_ros.ros.isolation`, printed
first), or on ``--domain ID``, where a second publisher of ``state``, ``cmd`` or ``/clock`` (a
node of another run) stops it, refused. A recorded run's log is checked after it
(:func:`~gradnmpc_ros.experiment.verdict.log_losses`): what it lost is on the summary's ``log
lost`` line, and a log that lost anything, or does not show the convergence the watcher saw, is
INCOMPLETE LOG, never CONVERGED.

Exit status: 0 converged, 1 not converged (or a node failed), 2 bad config, missing executable,
an existing ``--output`` (without ``--overwrite``) or a refused shared domain, 3 an incomplete
log, 130 interrupted by Ctrl-C (SIGINT), 143 by SIGTERM (every child is stopped
within 2 s).
"""

import datetime
import math
import pathlib
import sys
import tempfile
import textwrap

from gradnmpc_ros import processes
from gradnmpc_ros.experiment.config import (Config, ConfigError, EXPERIMENT_DEFAULTS,
                                            EXPERIMENT_HELP)
from gradnmpc_ros.experiment.run import run
from gradnmpc_ros.experiment.verdict import EXIT_BAD_CONFIG
from gradnmpc_ros.processes import executable


def default_output(config_path, output=None, now=None):
    """Where the recording goes: ``output`` if it names an .mcap, else DIR/<stem>-<time>.mcap."""
    now = now or datetime.datetime.now()
    name = f'{pathlib.Path(config_path).stem}-{now:%Y%m%d-%H%M%S}.mcap'
    if output is None:
        return pathlib.Path('runs') / name
    output = pathlib.Path(output)
    return output if output.suffix == '.mcap' else output / name


def _tracking_configs():
    """Return the shipped tracking configs by the names that find them (tracking/NAME)."""
    from gradnmpc_ros.ros import cli
    return sorted(f'tracking/{p.stem}' for p in (cli.config_dir() / 'tracking').glob('*.yaml'))


def main(argv=None):
    """Parse the command line, run the experiment and exit with its status."""
    # (an interrupt during the run is the run's own: it stops the nodes and prints the summary)
    return processes.interruptible('experiment', _main, argv, note='before the run started')


def _main(argv):
    """Run the experiment of a command line; return the exit status."""
    from gradnmpc_ros.ros import cli
    experiment_keys = '\n'.join(
        f'  {key} (default {value:g}): {EXPERIMENT_HELP[key]}'
        for key, value in EXPERIMENT_DEFAULTS.items())
    parser = cli.help_parser(
        'experiment', __doc__.split('\n')[1].strip() + ' Each run on a private ROS domain of '
        'its own (printed). Exit 0 converged, 1 not converged, 2 bad config, an existing '
        '--output or a refused --domain, 3 an incomplete log, 130 interrupted (143: SIGTERM).',
        ['ros2 run gradnmpc_ros experiment unicycle.yaml            # a shipped config, by name',
         'ros2 run gradnmpc_ros experiment double_chain --lockstep --output runs/',
         'ros2 run gradnmpc_ros experiment my_robot.yaml --realtime --duration 60 --no-record',
         'ros2 run gradnmpc_ros experiment tracking/unicycle_figure8 --lockstep  # tracking'],
        [('config', '  a params file with /**/sim and /**/controller sections (their parameters: '
                    '`sim --help`,\n  `controller --help`) and an optional experiment section; '
                    'a name that is not a file\n  is taken from the installed share/gradnmpc_ros/'
                    "config, as launch's config:= does. A reference\n  section makes it a "
                    'tracking run (doc/tracking.md).\n'
                    + textwrap.fill('Shipped: ' + ', '.join(cli.shipped_configs()) + '; '
                                    + ', '.join(_tracking_configs()), 92,
                                    initial_indent='  ', subsequent_indent='  ')),
         ('experiment section (ros__parameters)', experiment_keys)])
    parser.add_argument('config', help='params file, or the name of a shipped config '
                        '(unicycle.yaml, unicycle, ...)')
    parser.add_argument('--output', help='recording: an .mcap path, or a directory; a missing '
                        'directory is created (default runs/<config-stem>-<timestamp>.mcap)')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace an existing --output file (default: refuse, exit 2)')
    parser.add_argument('--no-record', action='store_true', help='run without the recorder')
    parser.add_argument('--duration', type=float,
                        help="time limit [simulated s] (default: the config's max_time)")
    parser.add_argument('--tolerance', type=float,
                        help='state error |x - x_d| that counts as converged')
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument('--lockstep', dest='mode', action='store_const', const='lockstep',
                      help='simulator steps when the command arrives (deterministic, fast)')
    mode.add_argument('--realtime', dest='mode', action='store_const', const='real time',
                      help='simulator steps on a timer at 1/ts (default unless the config '
                      'sets lockstep)')
    parser.add_argument('--one-process', action='store_true',
                        help='run sim and controller in one `fleet` process (same topics; '
                        'lockstep about twice as fast; with --no-record)')
    parser.add_argument('--managed', action='store_true',
                        help='run the nodes as managed (lifecycle) nodes and bring each up '
                        'through its lifecycle services (configure, activate)')
    parser.add_argument('--domain', type=int, metavar='ID',
                        help='run on this ROS_DOMAIN_ID (e.g. yours, to watch the run live) '
                        'instead of a private one; refused if another node publishes state, '
                        'cmd or /clock there')
    args = parser.parse_args(argv)
    try:
        if args.managed:
            from gradnmpc_ros.ros.lifecycle import lifecycle_available, MISSING
            if not lifecycle_available():
                raise ConfigError(MISSING)
        if args.domain is not None and not 0 <= args.domain <= 232:
            raise ConfigError(f'--domain must be a ROS domain ID 0..232 (got {args.domain})')
        config = Config(cli.resolve_config(args.config))
        for key, option, value in (('max_time', '--duration', args.duration),
                                   ('tolerance', '--tolerance', args.tolerance)):
            if value is not None:
                if not math.isfinite(value) or value <= 0:
                    raise ConfigError(f'{option} must be a number > 0 (got {value})')
                config.experiment[key] = value
        for name in ('sim', 'controller') + (('fleet',) if args.one_process else ()) \
                + (() if args.no_record else ('record',)):
            executable(name)
    except (ConfigError, FileNotFoundError, cli.StartupError) as error:
        print(f'experiment: {error}', file=sys.stderr)
        return EXIT_BAD_CONFIG
    mode = args.mode or ('lockstep' if config.sim['lockstep'] else 'real time')
    if args.one_process and config.reference is not None:
        print('experiment: --one-process does not send a reference (the simulator starts with '
              'the controller); run a tracking config without it', file=sys.stderr)
        return EXIT_BAD_CONFIG
    if args.one_process and not args.no_record:
        # measured: a one-process lockstep loop of the satellite ran 847 steps while the
        # recorder kept 688 commands and 450 of the per-tick outputs
        print('experiment: --one-process runs faster than the recorder keeps up (it would lose '
              'messages); add --no-record, or run without --one-process', file=sys.stderr)
        return EXIT_BAD_CONFIG
    record_path = None if args.no_record else default_output(config.path, args.output)
    if record_path is not None and record_path.exists():
        if not args.overwrite or not record_path.is_file():
            print(f'experiment: {record_path} exists already (--overwrite replaces it)',
                  file=sys.stderr)
            return EXIT_BAD_CONFIG
        record_path.unlink()
    with tempfile.TemporaryDirectory(prefix='experiment-') as work_dir:
        return run(config, mode, record_path, work_dir, one_process=args.one_process,
                   domain_id=args.domain, managed=args.managed)


if __name__ == '__main__':
    sys.exit(main())
