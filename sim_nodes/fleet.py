"""
The `fleet` executable: N simulated robots (a `sim` and a `controller` each) in few processes.

Run (after ``colcon build`` and ``source install/setup.bash``)::

    ros2 run gradnmpc_ros fleet --robots 10 --ros-args --params-file config/unicycle.yaml
    ros2 run gradnmpc_ros fleet --robots 4 --nodes controller --ros-args --params-file my.yaml
    ros2 launch gradnmpc_ros unicycle.launch.py robots:=10

Robot i (1..N) lives in the namespace ``/<prefix><i>`` (``/robot1``, ...): its nodes are
``/robot1/sim`` and ``/robot1/controller``, with the topics, services, parameters and
/diagnostics status of the one-robot nodes under that namespace, exactly as if each had been
started with ``ros2 run ... --ros-args -r __ns:=/robot1``. The params file applies the way it
does to separate processes: ``/**/sim`` and ``/**/controller`` sections to every robot, and a
section such as ``/robot2/sim`` only to that robot (later sections override earlier ones).

Why: one rclpy process per node costs about 130 MB and a share of a core in the executor
alone, so ten robots as twenty processes saturate a 2-core machine. Here the nodes of a
process share one EventsExecutor (see :mod:`gradnmpc_ros.ros.spin`), and with ``--processes
P`` the robots are dealt round-robin over P processes, so a fleet can use every core (one
Python process runs on one core at a time; by default one process per ROBOTS_PER_PROCESS robots).
"""

import argparse
import os
import pathlib
import re
import signal
import sys
import tempfile
import threading

from gradnmpc_ros.ros import cli

NODE_KINDS = ('sim', 'controller')
# Robots one process is given by default: one process kept five unicycles at 100 Hz with room
# to spare and fell behind near ten on a 2-core machine (README, Measured).
ROBOTS_PER_PROCESS = 5
STOP_TIMEOUT = 1.5  # [s] for the processes of a fleet to stop after a signal (then SIGKILL)


def default_processes(robots, cpus=None):
    """Return the default number of processes: one per ROBOTS_PER_PROCESS robots, one per core."""
    cpus = cpus or os.cpu_count() or 1
    return max(1, min(robots, cpus, -(-robots // ROBOTS_PER_PROCESS)))


def robot_namespaces(robots, prefix='robot', processes=1, slot=0, namespace=''):
    """Return the namespaces of the robots that process ``slot`` of ``processes`` hosts."""
    base = '/'.join(part for part in namespace.split('/') if part)
    base = f'/{base}' if base else ''
    if not prefix:  # one robot at the namespace itself, as `sim` and `controller` run alone
        return [base] if slot == 0 else []
    return [f'{base}/{prefix}{i}' for i in range(1 + slot, robots + 1, processes)]


def _make_nodes(namespaces, kinds, managed=False):
    """
    Return a ``factory(nodes)`` for :func:`run_nodes` that builds every robot's nodes.

    ``managed``: each node a lifecycle node (:func:`gradnmpc_ros.ros.lifecycle.managed`), with
    its own ``/robot1/controller/change_state`` and the other lifecycle services.
    """
    def factory(nodes):
        # Imported here: a fleet of controllers only does not load the simulator, and back.
        makers = []
        if 'sim' in kinds:
            from sim_nodes.simulator_node import Simulator
            makers.append(Simulator)
        if 'controller' in kinds:
            from gradnmpc_ros.controller_node import ControllerNode
            makers.append(ControllerNode)
        if managed:
            from gradnmpc_ros.ros.lifecycle import managed as lifecycle_node
            makers = [lifecycle_node(make) for make in makers]
        for namespace in namespaces:
            for make in makers:
                nodes.append(make(namespace=namespace))
    return factory


EXAMPLES = (
    'ros2 run gradnmpc_ros fleet --robots 10 --ros-args --params-file {config}/unicycle.yaml',
    'ros2 run gradnmpc_ros fleet --robots 10 --processes 2 --ros-args --params-file '
    '{config}/unicycle.yaml -p horizon:=20',
    'ros2 run gradnmpc_ros fleet --robots 3 --nodes controller --ros-args --params-file my.yaml',
    'ros2 launch gradnmpc_ros unicycle.launch.py robots:=10',
)


def parse_args(argv):
    """Parse the fleet's own options (``argv`` without the ROS arguments)."""
    parser = cli.help_parser(
        'fleet', __doc__.strip().split('\n\n')[0].replace('`', ''),
        [line.format(config=cli.config_dir()) for line in EXAMPLES],
        [('parameters', "  those of `sim --help` and `controller --help`; a params file's "
          '/**/sim and /**/controller\n  sections reach every robot, /robot2/sim only robot 2')],
        usage=f'ros2 run {cli.PACKAGE} fleet [-h] [--robots N] [--processes P] [--nodes NODES] '
              f'[--prefix PREFIX] [--managed] {cli.ROS_USAGE}')
    parser.add_argument('--robots', type=int, default=1, help='number of robots N (>= 1)')
    parser.add_argument('--prefix', default='robot',
                        help='namespace prefix: robot i lives in /<prefix><i> (default robot); '
                        "'' with --robots 1: the robot's nodes at the namespace itself")
    parser.add_argument('--namespace', default='',
                        help='namespace above the robots: /<namespace>/<prefix><i>')
    parser.add_argument('--nodes', choices=('both',) + NODE_KINDS, default='both',
                        help='which nodes each robot runs here (default both)')
    parser.add_argument('--processes', type=int, default=None,
                        help='spread the robots over this many processes (default: one per '
                        f'{ROBOTS_PER_PROCESS} robots, at most one per core)')
    parser.add_argument('--managed', action='store_true',
                        help='every node a managed (lifecycle) node, unconfigured at start: '
                        '`ros2 lifecycle set /robot1/controller configure`, ... (doc/nodes.md)')
    parser.add_argument('--slot', type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.robots < 1:
        parser.error(f'--robots must be >= 1 (got {args.robots})')
    if args.processes is None:
        args.processes = default_processes(args.robots)
    if not 1 <= args.processes <= args.robots:
        parser.error(f'--processes must be in 1..{args.robots} (got {args.processes})')
    if args.prefix and not args.prefix.isidentifier():
        parser.error(f'--prefix must be a valid name token (got {args.prefix!r})')
    if not args.prefix and args.robots != 1:
        parser.error(f"--prefix '' needs --robots 1 (got {args.robots})")
    return args


# Numbers PyYAML (YAML 1.1) reads as strings but rcl as doubles: an exponent without a dot or
# without a sign (1e-9, 1.0e5), and inf or nan without the leading dot.
_RCL_DOUBLE = re.compile(r'[-+]?((\d+\.?\d*|\.\d+)[eE][-+]?\d+|inf|infinity|nan)', re.I)


def _as_rcl_reads(value):
    """Return a PyYAML value as rcl types it (``1e-9`` is a double there, a string here)."""
    if isinstance(value, str) and _RCL_DOUBLE.fullmatch(value):
        return float(value)
    if isinstance(value, list):
        return [_as_rcl_reads(item) for item in value]
    return value


def _tables():
    """Return the parameter tables of the fleet's node kinds."""
    from gradnmpc_ros.ros.params import CONTROLLER_PARAMS, SIM_PARAMS
    return {'sim': SIM_PARAMS, 'controller': CONTROLLER_PARAMS}


def _check_value(kinds, name, value, source):
    """
    Raise StartupError if ``value`` is of the wrong kind or out of range for a node of ``kinds``.

    Checked before any node starts, so that the one line of the refusal is all a bad value
    prints (a node built earlier would log its start first) and names where the value came
    from; the nodes check again.
    """
    value = _as_rcl_reads(value)
    if isinstance(value, list) and {type(item) for item in value} == {int, float}:
        raise cli.StartupError(
            f'bad configuration: {name}: rcl takes a list of one type only, such as '
            f'[{", ".join(repr(float(item)) for item in value)}] (got {value!r}; {source})')
    for kind in kinds:
        spec = _tables()[kind].by_name.get(name)
        problem = spec.refusal(value) if spec is not None else None
        if problem is not None:
            raise cli.StartupError(f'bad configuration: {problem} ({source}; `fleet --help` '
                                   'lists the parameters)')


def check_params_files(ros_args):
    """
    Check the values of the sim and controller sections of the params files (StartupError).

    A section reaches a node kind when its last name component is the kind or a wildcard
    (``/**/sim``, ``/robot2/controller``, ``/**``); a file that cannot be read is left to
    :func:`~gradnmpc_ros.ros.cli.check_params_file`.
    """
    import yaml
    for path in cli.params_files(ros_args):
        try:
            data = yaml.safe_load((cli.find_params_file(path) or pathlib.Path(path)).read_text())
        except (OSError, UnicodeDecodeError, yaml.YAMLError):
            continue
        for key, section in (data.items() if isinstance(data, dict) else ()):
            last = str(key).rstrip('/').split('/')[-1]
            kinds = NODE_KINDS if last in ('*', '**') else [k for k in NODE_KINDS if k == last]
            params = section.get('ros__parameters') if isinstance(section, dict) else None
            for name, value in (params.items() if kinds and isinstance(params, dict) else ()):
                _check_value(kinds, name, value, f'in {path}')


def _param_rules_to_file(argv, directory):
    """
    Return ``argv`` with each global ``-p NAME:=VALUE`` moved into a params file in ``directory``.

    rcl gives a ``-p`` to every node of the process, but a simulator has no ``horizon`` and a
    controller no ``x0``: each node refuses a name it does not know. The rules go to a
    ``/**/sim`` or ``/**/controller`` section (both for ``model``, ``ts``, ...) of a params file
    put last, so they still override the earlier files; a name neither node has stays a ``-p``
    and is refused as usual. A value that is not YAML, or of the wrong kind, raises StartupError
    naming the rule.
    """
    import yaml
    tables = _tables()
    sections = {kind: {} for kind in tables}
    out, inside, index = [], False, 0
    while index < len(argv):
        item = argv[index]
        inside = item == '--ros-args' or (inside and item != '--')
        rule = argv[index + 1] if inside and index + 1 < len(argv) else ''
        name, _, text = rule.partition(':=')
        kinds = [kind for kind, table in tables.items() if name in table.by_name]
        if item in ('-p', '--param') and ':=' in rule and kinds:
            try:
                value = yaml.safe_load(text)
            except yaml.YAMLError as error:
                raise cli.StartupError(f"bad ROS arguments: '-p {rule}': the value is not YAML "
                                       f"({' '.join(str(error).split())})") from None
            _check_value(kinds, name, value, f'-p {rule}')
            for kind in kinds:
                sections[kind][name] = value
            index += 2
            continue
        out.append(item)
        index += 1
    if not any(sections.values()):
        return out
    path = pathlib.Path(directory, 'fleet_parameters.yaml')
    path.write_text(yaml.safe_dump({f'/**/{kind}': {'ros__parameters': values}
                                    for kind, values in sections.items() if values}))
    return out + ['--ros-args', '--params-file', str(path)]


def _run_processes(args, argv):
    """
    Start one child per slot, pass SIGINT/SIGTERM on, return the worst exit code (or 0).

    Each child runs in its own process group (:func:`gradnmpc_ros.processes.start`: a Ctrl-C
    in the terminal reaches this process, which passes it on once) and is SIGKILLed if it has
    not stopped within ``STOP_TIMEOUT`` s. A child that fails (a bad configuration: exit 2)
    stops the others: half a fleet is not what was asked for.
    """
    from gradnmpc_ros import processes
    own = [a for a in argv if not a.startswith('--slot')]  # a later --processes wins
    children = [processes.start([sys.executable, '-m', 'sim_nodes.fleet', f'--slot={slot}',
                                 f'--processes={args.processes}', *own])
                for slot in range(args.processes)]
    stop = threading.Event()
    signals = processes.SignalFlag(stop).install()
    while any(child.poll() is None for child in children) and not stop.is_set():
        if any(child.poll() not in (None, 0) for child in children):
            break
        stop.wait(0.1)
    codes = processes.stop(children, STOP_TIMEOUT, signals.signum or signal.SIGINT)
    return max((code for code in codes if code > 0), default=0)  # < 0: stopped by a signal


def main(argv=None):
    """Run the fleet until Ctrl-C or SIGTERM; exit 2 on a bad configuration."""
    from gradnmpc_ros.processes import end_program
    from gradnmpc_ros.ros.spin import run_nodes
    as_program = argv is None
    argv = list(sys.argv if argv is None else argv)
    args = parse_args(cli.split_ros_args(argv[1:])[0])
    with tempfile.TemporaryDirectory(prefix='fleet-') as directory:
        try:
            check_params_files(cli.split_ros_args(argv[1:])[1])
            argv = _param_rules_to_file(argv, directory)
        except cli.StartupError as error:
            print(f'fleet: {error}', file=sys.stderr)
            return cli.EXIT_BAD_ARGUMENTS
        if args.processes > 1 and args.slot is None:
            return _run_processes(args, argv[1:])
        slot = args.slot or 0
        processes = args.processes if args.slot is not None else 1
        kinds = NODE_KINDS if args.nodes == 'both' else (args.nodes,)
        namespaces = robot_namespaces(args.robots, args.prefix, processes, slot, args.namespace)
        if args.managed:
            from gradnmpc_ros.ros.lifecycle import lifecycle_available, MISSING
            if not lifecycle_available():
                print(f'fleet: {MISSING}', file=sys.stderr)
                return end_program(cli.EXIT_BAD_ARGUMENTS, as_program)
        code = run_nodes(_make_nodes(namespaces, kinds, args.managed), argv, 'fleet', ValueError)
    return end_program(code, as_program)


if __name__ == '__main__':
    sys.exit(main())
