"""
What the recorder records, and how it is set.

The run's topics and their types, the QoS of its subscriptions, the output file, the node's
parameters and their command line.

No node here: ``recorder_node`` builds on it, and the what-if mode of ``replay`` subscribes to
its controller's topics with the same rules (:func:`subscription_qos`, :func:`offered_profile`).
"""

import argparse
import datetime
import importlib
from pathlib import Path
import signal
import textwrap
import threading
from typing import Any, List, Sequence

from gradnmpc_ros.logs import mcap_io
from gradnmpc_ros.ros import cli
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


#: Topics of a run (relative names resolve in the recorder's namespace).
DEFAULT_TOPICS = (
    'state', 'cmd', 'odom', 'cmd_vel', 'goal', 'goal_pose', 'plan', 'reference',
    'controller/predicted_error', 'controller/predicted_error_before', 'controller/state_error',
    'controller/tracking_error',
    'controller/step_size', 'controller/sigma_min', 'controller/compute_time',
    'controller/open_loop', 'controller/command', 'controller/predicted_path',
    'controller/predicted_states', '/diagnostics', '/parameter_events', '/clock',
)
#: Types the contract fixes; these topics are subscribed at start (before a publisher exists) so
#: that the first messages of a run are not lost to discovery. ``cmd_vel`` is left out (Twist or
#: TwistStamped).
KNOWN_TYPES = {
    'state': 'sensor_msgs/msg/JointState', 'cmd': 'std_msgs/msg/Float64MultiArray',
    'odom': 'nav_msgs/msg/Odometry', 'goal': 'std_msgs/msg/Float64MultiArray',
    'goal_pose': 'geometry_msgs/msg/PoseStamped', 'plan': 'nav_msgs/msg/Path',
    'reference': 'trajectory_msgs/msg/JointTrajectory',
    'controller/tracking_error': 'std_msgs/msg/Float64',
    'controller/predicted_error': 'std_msgs/msg/Float64',
    'controller/predicted_error_before': 'std_msgs/msg/Float64',
    'controller/state_error': 'std_msgs/msg/Float64',
    'controller/step_size': 'std_msgs/msg/Float64',
    'controller/sigma_min': 'std_msgs/msg/Float64',
    'controller/compute_time': 'std_msgs/msg/Float64',
    'controller/open_loop': 'std_msgs/msg/Bool',
    'controller/command': 'std_msgs/msg/Float64MultiArray',
    'controller/predicted_path': 'nav_msgs/msg/Path',
    'controller/predicted_states': 'std_msgs/msg/Float64MultiArray',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/parameter_events': 'rcl_interfaces/msg/ParameterEvent',
    '/clock': 'rosgraph_msgs/msg/Clock',
}
#: Topics the run's nodes publish transient local (their per-tick outputs, see
#: ``gradnmpc_ros.ros.OUTPUT_QOS``, ``controller/command`` among them): subscribed transient
#: local at start, so that a recorder started before or after the nodes is sent their history
#: from the first sample on. The other known topics (inputs a user publishes, the commands and
#: the predicted trajectories, which are volatile: ``COMMAND_QOS``, ``PREDICTED_QOS``) are
#: subscribed volatile: a transient-local reader does not match a volatile writer, and what it
#: sends before the recorder resubscribes is lost.
NODE_OUTPUTS = frozenset(('state', 'odom', '/clock') + tuple(
    t for t in KNOWN_TYPES if t.startswith('controller/')
    and t not in ('controller/predicted_path', 'controller/predicted_states')))
DEFAULT_PARAMETER_NODES = ('sim', 'controller')
#: Why the middleware loses a message of a reliable writer: its keep-last history (10 commands,
#: ``COMMAND_QOS``) dropped it before this reader, busy or starved of CPU, took it in.
LOST_CAUSE = "the writer's history overwrote them while the recorder fell behind"
DISCOVERY_PERIOD = 0.25
#: The controller's latched history of the commands it sent (the u of each tick).
COMMAND_HISTORY = 'controller/command'
QUEUE_DEPTH = 1000

NODE_PARAMETERS = (
    ('output', ParameterType.PARAMETER_STRING, '',
     'log file (a path ending in .mcap), else a directory for a timestamped file; empty = '
     './runs/run-<timestamp>.mcap; a missing directory is created, an existing file is never '
     'overwritten'),
    ('topics', ParameterType.PARAMETER_STRING_ARRAY, None,
     'topics to record (relative names resolve in the namespace); empty = the run set '
     '(state, cmd, odom, cmd_vel, goal, goal_pose, controller/*, /diagnostics, '
     '/parameter_events, /clock)'),
    ('parameter_nodes', ParameterType.PARAMETER_STRING_ARRAY, list(DEFAULT_PARAMETER_NODES),
     'nodes whose parameters are stored as metadata at start and on every change; '
     'empty = none'),
    ('chunk_size', ParameterType.PARAMETER_INTEGER, mcap_io.DEFAULT_CHUNK_SIZE,
     'uncompressed bytes per MCAP chunk [B]; a chunk is also closed after 1 s'),
    ('compression', ParameterType.PARAMETER_STRING, 'zstd',
     'chunk compression: zstd, lz4 or none'),
)

TYPE_NAMES = {ParameterType.PARAMETER_STRING: 'string',
              ParameterType.PARAMETER_INTEGER: 'integer',
              ParameterType.PARAMETER_STRING_ARRAY: 'string_array'}

# Messages a subscription may hold while the recorder is busy: a lockstep run produces about a
# dozen messages per step at over 1000 steps per second, and a keep-last reader that falls
# behind by more than its depth loses the oldest ones. As deep as the nodes' output history
# (OUTPUT_DEPTH): deeper transient-local readers (10000) made discovery of the run's dozen
# writers stall for tens of seconds on a loaded 2-core machine.
RECORD_DEPTH = 2000


def default_output(directory: Path = Path('runs')) -> Path:
    """Return a fresh ``<directory>/run-YYYYmmdd-HHMMSS.mcap`` path (``-N`` added if taken)."""
    stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    candidate = directory / f'run-{stamp}.mcap'
    index = 1
    while candidate.exists():
        candidate = directory / f'run-{stamp}-{index}.mcap'
        index += 1
    return candidate


def resolve_output(output: str) -> Path:
    """
    Return the file to write for the ``output`` parameter.

    The rule of every gradnmpc_ros output (``experiment --output``, ``plot -o``): a path ending
    in ``.mcap`` is the file, anything else a directory for a timestamped file, ``runs/`` when
    empty; a missing directory is created (by :class:`LogWriter`).
    """
    path = Path(output).expanduser() if output else Path('runs')
    if path.suffix == '.mcap' and not path.is_dir():
        return path
    return default_output(path)


def message_class(type_name: str):
    """Import the Python class of ``pkg/msg/Type``; ValueError if the package is not built."""
    package, namespace, name = mcap_io.normalize_type(type_name).split('/')
    try:
        return getattr(importlib.import_module(f'{package}.{namespace}'), name)
    except (ImportError, AttributeError):
        raise ValueError(f'message type {type_name} is not importable') from None


def offered_profile(qos) -> mcap_io.QosProfile:
    """Convert an rclpy QoS profile of a publisher to the log's :class:`QosProfile`."""
    def ns(duration) -> int:
        value = getattr(duration, 'nanoseconds', duration)
        return mcap_io.INFINITE_NS if value is None or value >= mcap_io.INFINITE_NS else \
            int(value)
    return mcap_io.QosProfile(
        history=qos.history.name.lower(), depth=int(qos.depth),
        reliability=qos.reliability.name.lower(), durability=qos.durability.name.lower(),
        deadline_ns=ns(qos.deadline), lifespan_ns=ns(qos.lifespan),
        liveliness=qos.liveliness.name.lower(),
        liveliness_lease_duration_ns=ns(qos.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions))


def subscription_qos(offered: Sequence[Any]) -> QoSProfile:
    """
    Return a QoS that matches every offered publisher profile and loses as little as possible.

    Reliable if every publisher is reliable, transient local if every publisher is (then the
    latched history arrives), keep-last with a depth of at least RECORD_DEPTH.
    """
    reliable = bool(offered) and all(
        q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = bool(offered) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    depth = max([RECORD_DEPTH] + [int(q.depth) for q in offered])
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def same_kind(a: QoSProfile, b: QoSProfile) -> bool:
    """Whether two profiles agree on the policies that decide matching and history."""
    return a.reliability == b.reliability and a.durability == b.durability


def parameter_value(value) -> Any:
    """Return the Python value of an ``rcl_interfaces/ParameterValue`` (None if not set)."""
    kind = value.type
    table = {
        ParameterType.PARAMETER_BOOL: lambda: bool(value.bool_value),
        ParameterType.PARAMETER_INTEGER: lambda: int(value.integer_value),
        ParameterType.PARAMETER_DOUBLE: lambda: float(value.double_value),
        ParameterType.PARAMETER_STRING: lambda: str(value.string_value),
        ParameterType.PARAMETER_BYTE_ARRAY: lambda: [int(b[0]) if isinstance(b, bytes) else int(b)
                                                     for b in value.byte_array_value],
        ParameterType.PARAMETER_BOOL_ARRAY: lambda: [bool(v) for v in value.bool_array_value],
        ParameterType.PARAMETER_INTEGER_ARRAY: lambda: [int(v)
                                                        for v in value.integer_array_value],
        ParameterType.PARAMETER_DOUBLE_ARRAY: lambda: [float(v)
                                                       for v in value.double_array_value],
        ParameterType.PARAMETER_STRING_ARRAY: lambda: [str(v) for v in value.string_array_value],
    }
    return table[kind]() if kind in table else None


def parameter_help() -> str:
    """Render the recorder's parameters for ``--help``."""
    lines = []
    for name, kind, default, text in NODE_PARAMETERS:
        kind_name = TYPE_NAMES[kind]
        shown = '[]' if default is None else (
            '[' + ', '.join(default) + ']' if isinstance(default, list) else default)
        lines.append(f'  {name} ({kind_name}, read-only, default {shown!s})')
        lines += textwrap.wrap(text, 92, initial_indent=' ' * 6, subsequent_indent=' ' * 6)
    return '\n'.join(lines)


def build_parser(prog: str = 'record') -> argparse.ArgumentParser:
    """Return the command line of ``record`` (a thin layer over the node's parameters)."""
    parser = cli.help_parser(
        prog, 'Record a gradnmpc_ros run to an MCAP file (ros2 bag format). Options set the '
        'node parameters of the same name; --ros-args -p works as well. SIGINT or SIGTERM '
        'finalizes the file.',
        ['ros2 run gradnmpc_ros record -o runs/unicycle.mcap',
         'ros2 run gradnmpc_ros record -o runs/ --topics state cmd --ros-args -r __ns:=/robot1',
         'ros2 run gradnmpc_ros record --ros-args -p output:=runs/ -p compression:=lz4'],
        [('parameters (set with the options, -p NAME:=VALUE or --params-file)',
          parameter_help())],
        usage=f'ros2 run gradnmpc_ros {prog} [-h] [-o OUTPUT] [--topics TOPIC ...] '
        f'[--parameter-nodes [NODE ...]] [--compression {{{",".join(mcap_io.COMPRESSIONS)}}}] '
        f'[--chunk-size BYTES] {cli.ROS_USAGE}')
    parser.add_argument('-o', '--output', help='log file (ending in .mcap) or directory '
                        '(default: ./runs/run-<timestamp>.mcap); a missing directory is '
                        'created, an existing file is never overwritten')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC',
                        help='topics to record (default: the run set)')
    parser.add_argument('--parameter-nodes', nargs='*', metavar='NODE',
                        help='nodes whose parameters are stored (default: sim controller)')
    parser.add_argument('--compression', choices=mcap_io.COMPRESSIONS)
    parser.add_argument('--chunk-size', type=int, metavar='BYTES')
    return parser


def overrides(args: argparse.Namespace) -> List[Parameter]:
    """Return the parameter overrides for the options given on the command line."""
    found = []
    if args.output is not None:
        found.append(Parameter('output', Parameter.Type.STRING, args.output))
    if args.topics:
        found.append(Parameter('topics', Parameter.Type.STRING_ARRAY, list(args.topics)))
    if args.parameter_nodes is not None:
        found.append(Parameter('parameter_nodes', Parameter.Type.STRING_ARRAY,
                               list(args.parameter_nodes) or ['']))
    if args.compression is not None:
        found.append(Parameter('compression', Parameter.Type.STRING, args.compression))
    if args.chunk_size is not None:
        found.append(Parameter('chunk_size', Parameter.Type.INTEGER, args.chunk_size))
    return found


def install_stop_handlers(stop: threading.Event) -> None:
    """Make SIGINT and SIGTERM set ``stop`` (the spin loop then finalizes the log)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
