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

Exit status: 0 converged, 1 not converged (or a node failed), 2 bad config, missing executable
or an existing ``--output`` (without ``--overwrite``), 130 interrupted (Ctrl-C or SIGTERM: every
child is stopped within 2 s).
"""

import datetime
import math
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import textwrap
import time

from gradnmpc_ros import get_model
import numpy as np
import yaml

PACKAGE = 'gradnmpc_ros'
EXIT_CONVERGED, EXIT_NOT_CONVERGED, EXIT_BAD_CONFIG, EXIT_INTERRUPTED = 0, 1, 2, 130
INTERRUPT_TIMEOUT = 1.5  # [s] for every child to stop after Ctrl-C (then SIGKILL)
WATCH_DEPTH = 10000  # states the watcher's reader holds between two drains
EXPERIMENT_DEFAULTS = {'tolerance': 0.01, 'settle_time': 0.5, 'max_time': 30.0,
                       'startup_timeout': 30.0, 'stall_timeout': 10.0}
EXPERIMENT_HELP = {
    'tolerance': 'state error |x - x_d| that counts as converged (--tolerance)',
    'settle_time': 'simulated seconds the error must stay below the tolerance',
    'max_time': 'simulated seconds after which the run stops, not converged (--duration)',
    'startup_timeout': 'wall-clock seconds for the nodes to come up',
    'stall_timeout': 'wall-clock seconds without a state after which the run is stopped',
}


class ConfigError(ValueError):
    """A config file that cannot drive an experiment (the message names the problem)."""


class Config:
    """
    The parts of a params file an experiment needs.

    Parameters
    ----------
    path : path-like
        ROS params file with ``/**/sim``, ``/**/controller`` and ``experiment`` sections.

    Raises
    ------
    ConfigError
        Missing file, not YAML, a missing section, or a value the shared table refuses.

    """

    def __init__(self, path):
        from gradnmpc_ros.ros.params import CONTROLLER_PARAMS, SIM_PARAMS
        self.path = pathlib.Path(path)
        if not self.path.is_file():
            raise ConfigError(f'{self.path}: no such file')
        try:
            data = yaml.safe_load(self.path.read_text())
        except yaml.YAMLError as error:
            raise ConfigError(f'{self.path}: not valid YAML ({error})') from None
        if not isinstance(data, dict):
            raise ConfigError(f'{self.path}: expected a mapping of node sections')
        self.sim = self._section(data, 'sim', SIM_PARAMS)
        self.controller = self._section(data, 'controller', CONTROLLER_PARAMS)
        extra = data.get('experiment', {}) or {}
        extra = extra.get('ros__parameters', extra) if isinstance(extra, dict) else None
        if not isinstance(extra, dict):
            raise ConfigError(f'{self.path}: the experiment section must be a mapping')
        unknown = sorted(set(extra) - set(EXPERIMENT_DEFAULTS))
        if unknown:
            raise ConfigError(f'{self.path}: unknown experiment keys {unknown} '
                              f'(known: {sorted(EXPERIMENT_DEFAULTS)})')
        self.experiment = {**EXPERIMENT_DEFAULTS, **extra}
        for key, value in self.experiment.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise ConfigError(f'{self.path}: experiment {key} must be a number > 0 '
                                  f'(got {value!r})')
        self._check(None)  # kinds and ranges first: the model is built from model and ts
        if self.sim['model'] != self.controller['model']:
            raise ConfigError(f"{self.path}: sim model {self.sim['model']!r} and controller "
                              f"model {self.controller['model']!r} differ")
        try:
            self.model = get_model(self.controller['model'], ts=self.controller['ts'])
        except ValueError as error:
            raise ConfigError(f'{self.path}: {error}') from None
        self._check({'n': self.model.state_dim, 'm': self.model.input_dim})
        goal = self.controller['goal']
        self.goal = np.asarray(goal, dtype=float) if goal else self.model.default_goal

    def _check(self, dims):
        """Raise ConfigError for the first value the shared table refuses (lengths with dims)."""
        from gradnmpc_ros.ros.params import CONTROLLER_PARAMS, SIM_PARAMS
        for name, table, values in (('sim', SIM_PARAMS, self.sim),
                                    ('controller', CONTROLLER_PARAMS, self.controller)):
            problem = table.check_values(values, dims)
            if problem is not None:
                raise ConfigError(f'{self.path}: {name}: {problem}')

    def _section(self, data, node, table):
        """Merge the node's sections (``/**/node``, ``node``, ...) over the table defaults."""
        from gradnmpc_ros.ros.params import plain_value
        values = table.defaults()
        found = False
        for key, section in data.items():
            if str(key).rstrip('/').split('/')[-1] != node:
                continue
            params = (section or {}).get('ros__parameters') if isinstance(section, dict) else None
            if not isinstance(params, dict):
                raise ConfigError(f'{self.path}: section {key!r} has no ros__parameters mapping')
            found = True
            for name, value in params.items():
                if name == 'use_sim_time':
                    continue
                if name not in table.by_name:
                    raise ConfigError(f'{self.path}: {key}: unknown parameter {name!r}')
                values[name] = plain_value(table[name].type, value)
        if not found:
            raise ConfigError(f'{self.path}: no /**/{node} section')
        return values


def package_prefix(env=None):
    """Return the AMENT_PREFIX_PATH entry that holds the package marker, as ros2 run does."""
    env = os.environ if env is None else env
    for prefix in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        marker = pathlib.Path(prefix, 'share', 'ament_index', 'resource_index', 'packages',
                              PACKAGE)
        if prefix and marker.is_file():
            return pathlib.Path(prefix)
    raise FileNotFoundError(f'package {PACKAGE} not found on AMENT_PREFIX_PATH (build it and '
                            'source install/setup.bash)')


def executable(name, env=None):
    """Return ``<prefix>/lib/gradnmpc_ros/<name>`` (FileNotFoundError naming it if missing)."""
    path = package_prefix(env) / 'lib' / PACKAGE / name
    if not os.access(path, os.X_OK):
        raise FileNotFoundError(f'executable {path} is missing (rebuild the package)')
    return path


class Child:
    """One node process in its own process group, its output in a log file."""

    def __init__(self, name, argv, log_dir):
        self.name = name
        self.log_path = pathlib.Path(log_dir, f'{name}.log')
        self._log = open(self.log_path, 'wb')
        self.process = subprocess.Popen([str(a) for a in argv], stdout=self._log,
                                        stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                        start_new_session=True)

    def alive(self):
        """Whether the process still runs."""
        return self.process.poll() is None

    def stop(self, timeout=10.0):
        """SIGINT the group, wait, then SIGKILL; return the exit code."""
        return stop_children([self], timeout)[0]

    def send_signal(self, sig):
        """Send ``sig`` to the child's process group (nothing if it is gone)."""
        try:
            os.killpg(self.process.pid, sig)
        except ProcessLookupError:
            pass

    def tail(self, lines=5):
        """Return the last lines of the process output."""
        try:
            text = self.log_path.read_text(errors='replace').splitlines()
        except OSError:
            return ''
        return '\n'.join(text[-lines:])


def stop_children(children, timeout=10.0):
    """
    SIGINT every child's group at once, wait up to ``timeout`` s in all, SIGKILL the rest.

    Returns their exit codes in order.
    """
    for child in children:
        if child.alive():
            child.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout
    for child in children:
        try:
            child.process.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            child.send_signal(signal.SIGKILL)
            child.process.wait(5.0)
        child._log.close()
    return [child.process.returncode for child in children]


class Watch:
    """What the watcher saw: state errors by simulated time, commands, compute times."""

    def __init__(self, goal, ts, tolerance, settle_time, max_time=math.inf):
        self.goal = np.asarray(goal, dtype=float)
        self.ts = float(ts)
        self.tolerance = float(tolerance)
        self.settle_time = float(settle_time)
        self.max_time = float(max_time)
        self.restart()
        self.last_state_wall = None
        self.diagnostics = {}

    def restart(self):
        """Start the run afresh: the next state is tick 0."""
        self.t0 = None
        self.time = None
        self.error = math.nan
        self.states = 0
        self.below_since = None
        self.times = []
        self.errors = []

    def on_state(self, stamp_s, x):
        """
        Record a state stamped ``stamp_s`` [s]; times count from the run's first state.

        States after ``max_time`` are not taken: the verdict is the one at the limit, however
        late the caller looks (a lockstep run outpaces a polling loop).
        """
        if self.time is not None and self.time >= self.max_time:
            return
        if self.t0 is None:
            self.t0 = stamp_s
        stamp_s -= self.t0
        self.states += 1
        self.last_state_wall = time.monotonic()
        self.time = stamp_s
        self.error = float(np.linalg.norm(np.asarray(x, dtype=float) - self.goal))
        self.times.append(stamp_s)
        self.errors.append(self.error)
        if self.error < self.tolerance:
            if self.below_since is None:
                self.below_since = stamp_s
        else:
            self.below_since = None

    def on_diagnostics(self, values):
        """Record the controller's latest /diagnostics key-values."""
        self.diagnostics = values

    def stat(self, prefix):
        """Return the controller's diagnostics value whose key starts with ``prefix``."""
        for key, value in self.diagnostics.items():
            if key.startswith(prefix):
                return value
        return '-'

    @property
    def converged(self):
        """Whether the error has stayed below the tolerance for ``settle_time`` (stop rule)."""
        return (self.below_since is not None
                and self.time - self.below_since >= self.settle_time - 1e-9)

    def convergence(self):
        """
        Return (tick, time [s]) of convergence by the rule ``plot --convergence`` uses, or None.

        Tick k is the k-th state seen (state 0 = x0), its time the state's stamp since state
        0: :func:`gradnmpc_ros.logs.timeline.convergence_tick` over the errors seen.
        """
        from gradnmpc_ros.logs.timeline import convergence_tick
        tick = convergence_tick(self.errors, self.tolerance)
        return None if tick is None else (tick, self.times[tick])


def _watcher(watch, labels, controller_name='/controller'):
    """
    Make the rclpy node that feeds ``watch`` (imported lazily: no rclpy at import).

    Returns ``(node, drain)``. The node subscribes to ``state`` (every message: the convergence
    test; raw, the simulator's layout for the model's state ``labels`` read in place) and to
    ``/diagnostics`` (about 1 Hz: the controller's own compute-time and input statistics), and
    to nothing at the tick rate besides. No executor spins it: ``drain()`` takes what has
    arrived (the middleware's threads receive and acknowledge meanwhile), a batch at a time,
    so that the watcher costs a lockstep run on a small machine no wake-up per step: as a
    callback per state it took 0.3 ms of the two cores for every step of the loop.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    from gradnmpc_ros.ros import conversions, OUTPUT_QOS

    node = Node('experiment', start_parameter_services=False)
    reader = conversions.JointStateReader(labels)
    # Transient local: state 0 arrives even if this reader's side of the match completes late.
    # The history holds what arrives between two drains (WATCH_DEPTH states; a drain every
    # 20 ms, or after a stop, while lockstep runs up to a few thousand steps a second).
    state_qos = QoSProfile(depth=WATCH_DEPTH, reliability=OUTPUT_QOS.reliability,
                           durability=OUTPUT_QOS.durability)
    states = node.create_subscription(JointState, 'state', _taken_only, state_qos, raw=True)
    diagnostics = node.create_subscription(DiagnosticArray, '/diagnostics', _taken_only, 100)

    def drain():
        for raw in _take_all(states):
            try:
                stamp_ns, position, _ = reader.read(raw)
            except Exception:  # bytes that do not deserialize: not a state of this run
                continue
            watch.on_state(stamp_ns * 1e-9, position)
        for msg in _take_all(diagnostics):
            for status in msg.status:
                if status.name.startswith(controller_name + ':'):
                    watch.on_diagnostics({kv.key: kv.value for kv in status.values})

    return node, drain


def _taken_only(msg):
    """Refuse a callback: the watcher's subscriptions are taken from by ``drain`` alone."""
    raise AssertionError('the watcher is not spun')


def _take_all(subscription):
    """Return every message waiting in ``subscription`` (raw bytes for a raw one), in order."""
    taken = []
    with subscription.handle:
        while True:
            item = subscription.handle.take_message(subscription.msg_type, subscription.raw)
            if item is None:
                return taken
            taken.append(item[0])


def default_output(config_path, output=None, now=None):
    """Where the recording goes: ``output`` if it names an .mcap, else DIR/<stem>-<time>.mcap."""
    now = now or datetime.datetime.now()
    name = f'{pathlib.Path(config_path).stem}-{now:%Y%m%d-%H%M%S}.mcap'
    if output is None:
        return pathlib.Path('runs') / name
    output = pathlib.Path(output)
    return output if output.suffix == '.mcap' else output / name


def summary(config, mode, watch, converged, log_path, reason):
    """Format the one-screen summary."""
    ctrl = config.controller
    found = watch.convergence() if converged else None
    verdict = 'CONVERGED' if converged else (
        'INTERRUPTED' if reason == 'interrupted' else f'NOT CONVERGED ({reason})')
    lines = [
        f'experiment {config.path.name}: {verdict}',
        f'  model            {config.model.name} (n={config.model.state_dim}, '
        f'm={config.model.input_dim}), ts {ctrl["ts"]:g} s, {mode}',
        f'  backend          {watch.stat("backend")}',
        f'  horizon M        {ctrl["horizon"]}',
        f'  u_max            {ctrl["u_max"] or "unconstrained"}',
        f'  tolerance        |x - x_d| < {watch.tolerance:g} for {watch.settle_time:g} s',
        '  convergence      ' + ('-' if found is None else
                                 f'tick {found[0]}, t = {found[1]:.2f} s'),
        f'  final error      {watch.error:.3g} at t = {(watch.time or 0.0):.2f} s '
        f'({watch.states} states seen)',
        f'  max |u|          {watch.stat("max |u|")}',
        f'  tick compute     mean {watch.stat("mean compute time, last")} ms, '
        f'p99 {watch.stat("p99 compute time, last")} ms over {watch.stat("ticks")} ticks '
        f'({watch.stat("overruns")} overran ts, {watch.stat("halvings")} halvings)',
        f'  log              {log_path or "not recorded"}',
    ]
    return '\n'.join(lines)


def _pair_parameters(work_dir, lockstep, sim_readers, controller_readers):
    """Write the per-node settings of a one-process run to a params file; return its path."""
    path = pathlib.Path(work_dir, 'pair.yaml')
    path.write_text(yaml.safe_dump({
        '/sim': {'ros__parameters': {'lockstep': lockstep, 'wait_for_readers': sim_readers}},
        '/controller': {'ros__parameters': {'tick_on_state': lockstep,
                                            'wait_for_readers': controller_readers}}}))
    return str(path)


def run(config, mode, record_path, work_dir, out=sys.stdout, one_process=False):
    """
    Bring the nodes up, watch to convergence or the limit, stop them; return the exit code.

    ``one_process`` runs the simulator and the controller in one ``fleet --robots 1 --prefix
    ''`` process (same node names, topics and parameters; still over DDS, without the hop
    between processes, which makes lockstep about twice as fast).
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    lockstep = mode == 'lockstep'
    exp = config.experiment
    params = ['--ros-args', '--params-file', config.path.resolve()]
    sim_args = params + ['-p', f'lockstep:={str(lockstep).lower()}']
    ctrl_args = params + ['-p', f'tick_on_state:={str(lockstep).lower()}']
    exes = {name: executable(name) for name in ('sim', 'controller')
            + (('fleet',) if one_process else ()) + (('record',) if record_path else ())}
    watch = Watch(config.goal, config.controller['ts'], exp['tolerance'], exp['settle_time'],
                  exp['max_time'])
    # Our own handlers: Ctrl-C (or SIGTERM) interrupts the main thread, which stops the
    # children; rclpy's handler would only shut the watcher down and leave them running.
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    previous = {sig: signal.signal(sig, _interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    node, drain = _watcher(watch, config.model.state_labels)
    children = {}
    reason = 'time limit'
    converged = False
    try:
        def wait(predicate, timeout, what):
            deadline = time.monotonic() + timeout
            while True:
                drain()
                if predicate():
                    return
                for child in children.values():
                    if not child.alive():
                        raise RuntimeError(f'{child.name} exited ({child.process.returncode}): '
                                           f'{child.tail()}')
                if time.monotonic() > deadline:
                    raise RuntimeError(f'timed out waiting for {what}')
                time.sleep(0.02)

        def start(name, argv):
            children[name] = Child(name, argv, work_dir)

        if record_path:
            record_path.parent.mkdir(parents=True, exist_ok=True)
            start('recorder', [exes['record'], '--output', record_path,
                               '--ros-args', '-r', '__node:=recorder'])
            wait(lambda: 'recorder' in node.get_node_names(), exp['startup_timeout'],
                 'the recorder')
        # The controller (and the recorder) come up first (the controller compiles its kernels
        # before it subscribes); the simulator publishes state 0 (and, in real time, starts
        # stepping) only once the controller, the watcher and the recorder all follow `state`,
        # so state 0 = x0 is the first state of the log and of the summary: one time line.
        readers = 2 + bool(record_path)
        if one_process:
            start('fleet', [exes['fleet'], '--robots', '1', '--prefix', ''] + params
                  + ['--params-file', _pair_parameters(work_dir, lockstep, readers,
                                                       int(bool(record_path)))])
        else:
            start('controller', [exes['controller']] + ctrl_args
                  + ['-p', f'wait_for_readers:={int(bool(record_path))}'])
            wait(lambda: node.count_subscribers('state') >= readers, exp['startup_timeout'],
                 'the controller')
            start('sim', [exes['sim']] + sim_args + ['-p', f'wait_for_readers:={readers}'])
        wait(lambda: watch.states > 0, exp['startup_timeout'], 'the first state of the run')
        while True:
            time.sleep(0.02)
            drain()
            if watch.converged:
                # the controller's statistics of the whole run come with its final /diagnostics
                # report, published as it stops (ControllerNode.final_report) and drained after
                converged, reason = True, ''
                break
            if watch.time is not None and watch.time >= exp['max_time']:
                reason = f'time limit {exp["max_time"]:g} s reached'
                break
            if time.monotonic() - watch.last_state_wall > exp['stall_timeout']:
                reason = f'no state for {exp["stall_timeout"]:g} s'
                break
            dead = [c for c in children.values() if not c.alive()]
            if dead:
                reason = f'{dead[0].name} exited ({dead[0].process.returncode}): {dead[0].tail()}'
                break
    except RuntimeError as error:
        reason = str(error)
    except KeyboardInterrupt:
        reason = 'interrupted'
    finally:
        # Interrupted: every child at once, within INTERRUPT_TIMEOUT. Otherwise the nodes
        # first, then the recorder, so it stores what they sent last.
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        nodes = [children[n] for n in ('sim', 'controller', 'fleet') if n in children]
        recorder = [children['recorder']] if 'recorder' in children else []
        if reason == 'interrupted':
            stop_children(nodes + recorder, INTERRUPT_TIMEOUT)
        else:
            stop_children(nodes)
            stop_children(recorder)
        drain()  # what came before and as the nodes stopped (the controller's final report)
        node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(summary(config, mode, watch, converged, record_path, reason), file=out)
    if reason == 'interrupted':
        return EXIT_INTERRUPTED
    return EXIT_CONVERGED if converged else EXIT_NOT_CONVERGED


def _interrupt(signum, frame):
    """SIGINT/SIGTERM handler: end the watch loop in the main thread."""
    raise KeyboardInterrupt


def main(argv=None):
    """Parse the command line, run the experiment and exit with its status."""
    from gradnmpc_ros.ros import cli
    experiment_keys = '\n'.join(
        f'  {key} (default {value:g}): {EXPERIMENT_HELP[key]}'
        for key, value in EXPERIMENT_DEFAULTS.items())
    parser = cli.help_parser(
        'experiment', __doc__.split('\n')[1].strip() + ' Exit 0 converged, 1 not converged, '
        '2 bad config or an existing --output, 130 interrupted.',
        ['ros2 run gradnmpc_ros experiment unicycle.yaml            # a shipped config, by name',
         'ros2 run gradnmpc_ros experiment double_chain --lockstep --output runs/',
         'ros2 run gradnmpc_ros experiment my_robot.yaml --realtime --duration 60 --no-record'],
        [('config', '  a params file with /**/sim and /**/controller sections (their parameters: '
                    '`sim --help`,\n  `controller --help`) and an optional experiment section; '
                    'a name that is not a file\n  is taken from the installed share/gradnmpc_ros/'
                    "config, as launch's config:= does.\n"
                    + textwrap.fill('Shipped: ' + ', '.join(cli.shipped_configs()), 92,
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
    args = parser.parse_args(argv)
    try:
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
        return run(config, mode, record_path, work_dir, one_process=args.one_process)


if __name__ == '__main__':
    sys.exit(main())
