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

Every run is on a private ROS domain of its own (:mod:`gradnmpc_ros.ros.isolation`, printed
first), or on ``--domain ID``, where a second publisher of ``state``, ``cmd`` or ``/clock`` (a
node of another run) stops it, refused. A recorded run's log is checked after it
(:func:`log_losses`): what it lost is on the summary's ``log lost`` line, and a log that lost
anything, or does not show the convergence the watcher saw, is INCOMPLETE LOG, never CONVERGED.

Exit status: 0 converged, 1 not converged (or a node failed), 2 bad config, missing executable,
an existing ``--output`` (without ``--overwrite``) or a refused shared domain, 3 an incomplete
log, 130 interrupted by Ctrl-C (SIGINT), 143 by SIGTERM (every child is stopped
within 2 s).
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

from gradnmpc_ros import get_model, processes
import numpy as np
import yaml

PACKAGE = 'gradnmpc_ros'
EXIT_CONVERGED, EXIT_NOT_CONVERGED, EXIT_BAD_CONFIG = 0, 1, 2
EXIT_INCOMPLETE = 3  # the run's log lost part of it, or does not show what the watcher saw
INTERRUPT_TIMEOUT = 1.5  # [s] for every child to stop after Ctrl-C (then SIGKILL)
REFUSED = 'refused: '  # how the reason of a refused run starts (exit 2)
#: [s, wall] a real-time run's longest wait at its end for the recorder to store the last state
RECORDER_CATCH_UP = 10.0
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


class Refused(RuntimeError):
    """The run's topics have a publisher that is not the run's: its results would be another's."""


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
    """One node process in its own process group (:func:`gradnmpc_ros.processes.start`)."""

    def __init__(self, name, argv, log_dir):
        self.name = name
        self.log_path = pathlib.Path(log_dir, f'{name}.log')
        self._log = open(self.log_path, 'wb')
        self.process = processes.start(argv, stdout=self._log, stderr=subprocess.STDOUT,
                                       stdin=subprocess.DEVNULL)

    def alive(self):
        """Whether the process still runs."""
        return self.process.poll() is None

    def stop(self, timeout=10.0):
        """SIGINT the group, wait, then SIGKILL; return the exit code."""
        return stop_children([self], timeout)[0]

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
    codes = processes.stop([child.process for child in children], timeout)
    for child in children:
        child._log.close()
    return codes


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
        self.last_stamp_ns = None  # the stamp of the last state seen, as sent [ns]
        self.stored_stamp_ns = -1  # the last state's stamp the recorder has stored [ns]
        self.diagnostics = {}
        self.foreign = None  # why a state seen is not the run's (another model's)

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


def _watcher(watch, labels, controller_name='/controller', config_name='the model',
             follow_recorder=False):
    """
    Make the rclpy node that feeds ``watch`` (imported lazily: no rclpy at import).

    Returns ``(node, drain)``. The node subscribes to ``state`` (every message: the convergence
    test; raw, the simulator's layout for the model's state ``labels`` read in place) and to
    ``/diagnostics`` (about 1 Hz: the controller's own compute-time and input statistics), and
    to nothing at the tick rate besides. No executor spins it: ``drain()`` takes what has
    arrived (the middleware's threads receive and acknowledge meanwhile), a batch at a time,
    so that the watcher costs a lockstep run on a small machine no wake-up per step: as a
    callback per state it took 0.3 ms of the two cores for every step of the loop.
    ``follow_recorder`` also takes the recorder's reports of what it has stored
    (``recorder/stored``) into ``watch.stored_stamp_ns``.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    from std_msgs.msg import Int64MultiArray

    from gradnmpc_ros.ros import conversions, OUTPUT_QOS, PROGRESS_QOS, PROGRESS_TOPIC

    node = Node('experiment', start_parameter_services=False)
    reader = conversions.JointStateReader(labels)
    # Transient local: state 0 arrives even if this reader's side of the match completes late.
    # The history holds what arrives between two drains (WATCH_DEPTH states; a drain every
    # 20 ms, or after a stop, while lockstep runs up to a few thousand steps a second).
    state_qos = QoSProfile(depth=WATCH_DEPTH, reliability=OUTPUT_QOS.reliability,
                           durability=OUTPUT_QOS.durability)
    states = node.create_subscription(JointState, 'state', _taken_only, state_qos, raw=True)
    diagnostics = node.create_subscription(DiagnosticArray, '/diagnostics', _taken_only, 100)
    stored = node.create_subscription(Int64MultiArray, PROGRESS_TOPIC, _taken_only,
                                      PROGRESS_QOS) if follow_recorder else None

    def drain():
        for raw in _take_all(states):
            try:
                stamp_ns, position, _ = reader.read(raw)
            except Exception:  # bytes that do not deserialize: not a state of this run
                continue
            if len(position) != len(watch.goal):  # another model's simulator
                watch.foreign = (f'another node publishes /state on this domain (a state '
                                 f'of {len(position)} values, where {config_name} has '
                                 f'{len(watch.goal)})')
                continue
            watch.on_state(stamp_ns * 1e-9, position)
            watch.last_stamp_ns = stamp_ns
        for msg in _take_all(stored) if stored is not None else ():
            watch.stored_stamp_ns = max(watch.stored_stamp_ns, int(msg.data[0]))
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


def summary(config, mode, watch, converged, log_path, reason, lost=None):
    """
    Format the one-screen summary.

    ``lost`` is what the log lost (:func:`log_losses`; None: not checked): anything in it but
    commands kept in the controller's history makes the verdict INCOMPLETE LOG, whatever the
    watcher saw.
    """
    ctrl = config.controller
    found = watch.convergence() if converged else None
    if incomplete(lost):
        seen = 'converged as the watcher saw it' if converged else \
            f'did not converge ({reason})'
        verdict = f'INCOMPLETE LOG ({"; ".join(lost)}): the run {seen}, its log does not hold it'
    elif converged:
        verdict = 'CONVERGED'
    elif reason == 'interrupted':
        verdict = 'INTERRUPTED'
    elif reason.startswith(REFUSED):
        verdict = f'REFUSED ({reason[len(REFUSED):]})'
    else:
        verdict = f'NOT CONVERGED ({reason})'
    if reason.startswith(REFUSED):  # what was seen may be the other run's: not shown
        return f'experiment {config.path.name}: {verdict}\n  log              ' + (
            f'{log_path} (not this run alone)' if log_path else 'not recorded')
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
    if lost is not None:
        lines.append(f'  log lost         {"; ".join(lost) or "nothing"}')
    return '\n'.join(lines)


def _pair_parameters(work_dir, lockstep, sim_readers, controller_readers):
    """Write the per-node settings of a one-process run to a params file; return its path."""
    path = pathlib.Path(work_dir, 'pair.yaml')
    path.write_text(yaml.safe_dump({
        '/sim': {'ros__parameters': {'lockstep': lockstep, 'wait_for_readers': sim_readers}},
        '/controller': {'ros__parameters': {'tick_on_state': lockstep,
                                            'wait_for_readers': controller_readers}}}))
    return str(path)


def foreign_publishers(node, expected):
    """
    Return why the run's topics are not the run's own, or None.

    ``expected`` maps a topic to how many publishers the run has on it so far; one more (a
    ``sim`` or ``controller`` of another run on the same domain) is named with its node.
    """
    for topic, count in expected.items():
        infos = node.get_publishers_info_by_topic(topic)
        if len(infos) > count:
            names = sorted({f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos})
            return (f'another node publishes /{topic.lstrip("/")} on this domain (publishers: '
                    f'{", ".join(names)}; the run has {count})')
    return None


def _join_domain(domain_id):
    """
    Put this process and its children on the run's domain; return (description, restore).

    ``domain_id`` None holds a private domain (:mod:`gradnmpc_ros.ros.isolation`), else the
    given ID is used as it is (shared: the foreign-publisher check guards it).
    """
    from gradnmpc_ros.ros import isolation
    saved = {key: os.environ.get(key) for key in
             ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS')}
    if domain_id is None:
        private = isolation.private_domain()
        private.apply()
        where = private.describe()
    else:
        private = None
        os.environ['ROS_DOMAIN_ID'] = str(domain_id)
        where = (f'ROS_DOMAIN_ID {domain_id} (shared: refused if another node publishes the '
                 "run's topics)")

    def restore():
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        if private is not None:
            private.release()
    return where, restore


def run(config, mode, record_path, work_dir, out=sys.stdout, one_process=False,
        domain_id=None):
    """
    Bring the nodes up, watch to convergence or the limit, stop them; return the exit code.

    ``one_process`` runs the simulator and the controller in one ``fleet --robots 1 --prefix
    ''`` process (same node names, topics and parameters; still over DDS, without the hop
    between processes, which makes lockstep about twice as fast).

    The run is on a private domain of its own (printed first), or on ``domain_id`` if given;
    either way a second publisher of ``state``, ``cmd`` or ``/clock`` (another run's node)
    stops it, refused with the reason (exit 2).
    """
    from gradnmpc_ros.ros.isolation import NoFreeDomain
    try:
        where, restore_domain = _join_domain(domain_id)
    except NoFreeDomain as error:
        print(f'experiment: {error}', file=sys.stderr)
        return EXIT_BAD_CONFIG
    print(f'experiment: running on {where}', file=out, flush=True)
    try:
        return _run_nodes(config, mode, record_path, work_dir, out, one_process)
    finally:
        restore_domain()


def _run_nodes(config, mode, record_path, work_dir, out, one_process):
    """Run the experiment on the domain joined (:func:`run`); return the exit code."""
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
    previous = processes.raise_on_signals()
    # In real time the recorder is not in the loop: the run waits at its end until the
    # recorder has stored the last state seen (at most RECORDER_CATCH_UP s), then stops.
    catch_up = bool(record_path) and not lockstep
    node, drain = _watcher(watch, config.model.state_labels,
                           config_name=config.model.name, follow_recorder=catch_up)
    children = {}
    reason = 'time limit'
    converged = False
    signum = None
    try:
        def check_foreign():
            expected = {'state': int('sim' in children or 'fleet' in children),
                        'cmd': int('controller' in children or 'fleet' in children),
                        '/clock': int(lockstep and ('sim' in children or 'fleet' in children))}
            problem = watch.foreign or foreign_publishers(node, expected)
            if problem is not None:
                raise Refused(REFUSED + problem)

        def wait(predicate, timeout, what):
            deadline = time.monotonic() + timeout
            while True:
                check_foreign()
                drain()
                check_foreign()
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
            start('sim', [exes['sim']] + sim_args + ['-p', f'wait_for_readers:={readers}',
                                                     '-p', 'wait_for_recorder:='
                                                     f'{str(bool(record_path)).lower()}'])
        wait(lambda: watch.states > 0, exp['startup_timeout'], 'the first state of the run')
        while True:
            time.sleep(0.02)
            drain()
            check_foreign()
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
        started, target = time.monotonic(), watch.last_stamp_ns or 0
        said = False
        while catch_up and watch.stored_stamp_ns < target and \
                time.monotonic() < started + RECORDER_CATCH_UP and children['recorder'].alive():
            if not said and time.monotonic() > started + 0.5:
                said = True
                print(f'experiment: waiting for the recorder to store the last state (at most '
                      f'{RECORDER_CATCH_UP:g} s)', file=out, flush=True)
            time.sleep(0.02)
            drain()
    except RuntimeError as error:  # Refused too
        reason = str(error)
    except KeyboardInterrupt as stop:
        reason = 'interrupted'
        signum = getattr(stop, 'signum', signal.SIGINT)
    finally:
        # Interrupted: every child at once, within INTERRUPT_TIMEOUT. Otherwise the nodes
        # first, then the recorder, so it stores what they sent last.
        processes.ignore_signals()
        nodes = [children[n] for n in ('sim', 'controller', 'fleet') if n in children]
        recorder = [children['recorder']] if 'recorder' in children else []
        recorded = []
        if reason == 'interrupted':
            stop_children(nodes + recorder, INTERRUPT_TIMEOUT)
        else:
            stop_children(nodes)
            recorded = stop_children(recorder)
        drain()  # what came before and as the nodes stopped (the controller's final report)
        node.destroy_node()
        rclpy.try_shutdown()
        processes.restore_signals(previous)
    lost = None
    if recorder and reason != 'interrupted' and not reason.startswith(REFUSED):
        lost = log_losses(record_path, lockstep, config.controller['ts'],
                          watch if converged else None)
        if recorded and recorded[0] != 0:
            lost.insert(0, f'the recorder exited {recorded[0]}')
    print(summary(config, mode, watch, converged, record_path, reason, lost), file=out)
    if signum is not None:
        return processes.exit_code(signum)
    if reason.startswith(REFUSED):
        return EXIT_BAD_CONFIG
    if incomplete(lost):
        return EXIT_INCOMPLETE
    return EXIT_CONVERGED if converged else EXIT_NOT_CONVERGED


def log_losses(path, lockstep, ts, watch=None):
    """
    Return what a run's log lost, as short phrases (an empty list: nothing).

    Read from the log alone: its ``gradnmpc_ros/lost_messages`` record (what the middleware
    dropped before the recorder took it in; the recorder writes it, ``{}`` if nothing, as it
    finalizes, so a log without it is one whose recorder did not finish), and in lockstep the
    state stamps (k * ts from 0: a missing k is a lost state) and the commands (one per state
    but the last). Given the ``watch`` of a converged run, a log whose states do not converge
    at the tick the watcher saw (the rule of ``plot --convergence``) is named too.
    """
    from gradnmpc_ros.logs.mcap_io import LogError, LogReader, LOST_METADATA
    from gradnmpc_ros.logs.timeline import convergence_tick
    from gradnmpc_ros.ros.conversions import header_stamp_ns
    try:
        log = LogReader(path)
    except LogError as error:
        return [f'the log is not readable in full ({error})']
    records = [data for name, data in log.metadata if name == LOST_METADATA]
    found = [] if records else ['no lost_messages record (the recorder did not finish)']
    # commands the middleware dropped on the volatile cmd are in the log all the same when the
    # controller's latched history of them (controller/command) lost nothing
    history = next((t for t in log.channels if t.endswith('/controller/command')), None)
    kept = history is not None and not any(data.get(history, '0') != '0' for data in records)
    for data in records:
        found += [f'{topic}: {count} lost' + (f' (kept in {history})' if kept and
                                              topic.endswith(('/cmd', '/cmd_vel')) else '')
                  for topic, count in sorted(data.items()) if count != '0']
    states, commands = {}, 0
    for raw in log.raw_messages(['/state', '/cmd', '/cmd_vel']):
        if raw.topic != '/state':
            commands += 1
            continue
        stamp = header_stamp_ns(raw.data)
        if stamp is not None and stamp not in states:  # state 0 may be offered twice
            states[stamp] = raw
    if not states:
        return found + ['/state: no state']
    if lockstep:
        ticks = {int(round(stamp / (ts * 1e9))) for stamp in states}
        gaps = max(ticks) + 1 - len(ticks)
        if gaps:
            found.append(f'/state: {gaps} of {max(ticks) + 1} states missing')
        if commands < len(ticks) - 1:
            found.append(f'/cmd: {len(ticks) - 1 - commands} of {len(ticks) - 1} commands '
                         'missing')
    if watch is not None and not incomplete(found) and watch.convergence() is not None:
        positions = [log.decode(raw).position for _, raw in sorted(states.items())]
        errors = [float(np.linalg.norm(np.asarray(x, dtype=float) - watch.goal))
                  if len(x) == len(watch.goal) else math.inf for x in positions]
        logged, seen = convergence_tick(errors, watch.tolerance), watch.convergence()[0]
        if logged is None:
            found.append('the log does not show the convergence')
        elif logged != seen:
            found.append(f'the log converges at tick {logged}, the watcher saw tick {seen}')
    return found


def incomplete(lost):
    """Say whether the phrases of :func:`log_losses` name a loss not kept elsewhere in the log."""
    return any(not phrase.endswith('/controller/command)') for phrase in lost or ())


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
    parser.add_argument('--domain', type=int, metavar='ID',
                        help='run on this ROS_DOMAIN_ID (e.g. yours, to watch the run live) '
                        'instead of a private one; refused if another node publishes state, '
                        'cmd or /clock there')
    args = parser.parse_args(argv)
    try:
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
                   domain_id=args.domain)


if __name__ == '__main__':
    sys.exit(main())
