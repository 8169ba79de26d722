"""
The recorder node: subscribe to a run's topics as raw CDR and write them to an MCAP log.

Run it as its own process, so that writing never delays the control loop::

    ros2 run gradnmpc_ros record --output runs/demo.mcap
    ros2 run gradnmpc_ros record --topics state cmd --ros-args -r __ns:=/robot1
    ros2 run gradnmpc_ros record --ros-args -p output:=runs/ -p compression:=lz4

Subscription callbacks only put the received bytes on a queue; a writer thread writes them (see
:class:`LogSink`). Topics are found by polling the ROS graph, so a topic that appears later is
recorded from then on. SIGINT, SIGTERM and a normal exit finalize the file; after a SIGKILL the
chunks written so far (at least one per second) stay readable. An unwritable output is an error
at start (exit 1, one line); a write failure during the run is logged and ends the process with
exit code 1. Messages the middleware reports lost (a keep-last writer overwrote them before the
recorder took them in) are counted per topic and said: at once, and per topic at the end.
"""

import argparse
import datetime
import importlib
import math
from pathlib import Path
import queue
import signal
import sys
import textwrap
import threading
import time
from typing import Any, Dict, List, Optional, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from gradnmpc_ros.core.watchdog import Throttle
from gradnmpc_ros.logs import mcap_io
from gradnmpc_ros.logs.mcap_io import LogWriteError, LogWriter
from gradnmpc_ros.ros import cli, PROGRESS_QOS, PROGRESS_TOPIC
from gradnmpc_ros.ros.conversions import header_stamp_ns
from gradnmpc_ros.ros.params import ParameterError
from gradnmpc_ros.ros.spin import init_ros
from rcl_interfaces.msg import ParameterDescriptor, ParameterEvent, ParameterType
from rcl_interfaces.srv import GetParameters, ListParameters
import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Int64MultiArray

#: Topics of a run (relative names resolve in the recorder's namespace).
DEFAULT_TOPICS = (
    'state', 'cmd', 'odom', 'cmd_vel', 'goal', 'goal_pose',
    'controller/predicted_error', 'controller/predicted_error_before', 'controller/state_error',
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
    'goal_pose': 'geometry_msgs/msg/PoseStamped',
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

_NODE_PARAMETERS = (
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

_TYPE_NAMES = {ParameterType.PARAMETER_STRING: 'string',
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


def _same_kind(a: QoSProfile, b: QoSProfile) -> bool:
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


class LogSink:
    """
    Own a :class:`LogWriter` on a writer thread fed by a queue; the callers never block.

    Parameters
    ----------
    writer : LogWriter
        An open writer; the sink closes it.
    logger : rclpy logger
        Where a write failure is reported (once, as an error).

    """

    _STOP = object()
    #: Messages written between two progress reports while the queue is not empty.
    PROGRESS_BATCH = 32

    def __init__(self, writer: LogWriter, logger, progress=None):
        self.writer = writer
        self.error: Optional[LogWriteError] = None
        self.dropped = 0
        self._logger = logger
        self._progress = progress
        self._queue: 'queue.SimpleQueue' = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name='mcap-writer', daemon=True)
        self._thread.start()

    def channel(self, topic: str, type_name: str, offered: Sequence[mcap_io.QosProfile]) -> None:
        """Queue the registration of a topic."""
        self._queue.put(('channel', topic, type_name, tuple(offered)))

    def message(self, topic: str, log_time_ns: int, data: bytes,
                publish_time_ns: Optional[int] = None) -> None:
        """Queue one received payload."""
        self._queue.put(('message', topic, log_time_ns, data, publish_time_ns))

    def parameters(self, node: str, values: Dict[str, Any], log_time_ns: int) -> None:
        """Queue a parameter snapshot of a node."""
        self._queue.put(('parameters', node, dict(values), log_time_ns))

    def metadata(self, name: str, data: Dict[str, str]) -> None:
        """Queue a metadata record."""
        self._queue.put(('metadata', name, dict(data)))

    def _handle(self, item) -> None:
        kind = item[0]
        if kind == 'message':
            self.writer.write(item[1], item[2], item[3], item[4])
        elif kind == 'channel':
            self.writer.add_channel(item[1], item[2], item[3])
        elif kind == 'parameters':
            self.writer.add_parameters(item[1], item[2], item[3])
        elif kind == 'metadata':
            self.writer.add_metadata(item[1], item[2])

    def _run(self) -> None:
        unreported = 0
        while True:
            try:
                item = self._queue.get(timeout=0.2)
            except queue.Empty:
                item = None
            if item is self._STOP:
                break
            if self.error is not None:
                self.dropped += item is not None and item[0] == 'message'
                continue
            try:
                if item is not None:
                    self._handle(item)
                    if item[0] == 'message' and self._progress is not None:
                        unreported += self._progress.stored(item[1], item[3])
                if unreported and (unreported >= self.PROGRESS_BATCH or self._queue.empty()):
                    self._progress.report()  # once written: what the loop may go on from
                    unreported = 0
                self.writer.flush_if_due()
            except LogWriteError as exc:
                self.error = exc
                self._logger.error(f'recording failed, no more messages are stored: {exc}')
            except (ValueError, KeyError, mcap_io.SchemaError) as exc:
                self._logger.error(f'cannot record {item[1]!r}: {exc}')
        try:
            self.writer.close()
        except LogWriteError as exc:
            if self.error is None:
                self.error = exc
                self._logger.error(f'finalizing the log failed: {exc}')

    def close(self, timeout: float = 30.0) -> bool:
        """Write what is queued, finalize the file; return True if nothing was lost."""
        if self._thread.is_alive():
            self._queue.put(self._STOP)
            self._thread.join(timeout)
        return self.error is None and not self._thread.is_alive()


class StoredProgress:
    """
    What the recorder has written of a lockstep loop's streams, reported on ``recorder/stored``.

    The report (``std_msgs/Int64MultiArray``, data = [stamp of the last stored ``state``
    [ns], or -1; commands stored on ``cmd``/``cmd_vel``]) is published by the writer thread once
    the messages are written, so a lockstep simulator that waits for it before its next step
    (``sim`` in lockstep does when a recorder is matched) never outruns the log: nothing of the
    loop is dropped by a writer's history while the recorder is busy or starved of CPU.
    """

    def __init__(self, publisher, state_topic: str, command_topics: Sequence[str]):
        self._publisher = publisher
        self._state_topic = state_topic
        self._command_topics = frozenset(command_topics)
        self.state_stamp_ns = -1
        self.commands = 0

    def stored(self, topic: str, data: bytes) -> int:
        """Count one written message; return 1 if it is one of the loop's streams, else 0."""
        if topic == self._state_topic:
            stamp = header_stamp_ns(data)
            if stamp is not None and stamp > self.state_stamp_ns:
                self.state_stamp_ns = stamp
            return 1
        if topic in self._command_topics:
            self.commands += 1
            return 1
        return 0

    def report(self) -> None:
        """Publish the progress to its readers, if any (a failure at shutdown is ignored)."""
        try:
            if self._publisher.get_subscription_count() == 0:
                return  # no lockstep loop follows: the writer thread spends nothing on it
            msg = Int64MultiArray()
            msg.data = [int(self.state_stamp_ns), int(self.commands)]
            self._publisher.publish(msg)
        except Exception:  # noqa: BLE001 - the context is shutting down
            pass


class Recorder(Node):
    """
    Node ``recorder``: record the wanted topics (raw CDR) and the parameters of the run's nodes.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (e.g. ``parameter_overrides``, ``namespace``).

    Raises
    ------
    LogWriteError
        If the output file cannot be created.
    ValueError
        If a parameter value is invalid (compression, chunk size).

    """

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        for name, kind, default, text in _NODE_PARAMETERS:
            descriptor = ParameterDescriptor(description=text, type=kind, read_only=True)
            given = self._parameter_overrides.get(name)
            if given is not None and given.type_ == Parameter.Type.NOT_SET and \
                    kind != ParameterType.PARAMETER_STRING_ARRAY:  # rcl reads [] as no value
                raise ParameterError(name, f'must be of type {_TYPE_NAMES[kind]} (got empty '
                                           'list [])')
            try:
                if default is None:
                    self.declare_parameter(name, Parameter.Type.STRING_ARRAY, descriptor)
                else:
                    self.declare_parameter(name, default, descriptor)
            except ParameterException:
                given = self._parameter_overrides[name]
                raise ParameterError(name, f'must be of type {_TYPE_NAMES[kind]} (got '
                                           f'{given.type_.name.lower()} {given.value!r})') \
                    from None
        for name in cli.unknown_parameters(list(self._parameter_overrides),
                                           [n for n in self._parameter_overrides
                                            if self.has_parameter(n)]):
            raise ParameterError(name, 'no such parameter of record')
        topics = list(self._param('topics') or []) or list(DEFAULT_TOPICS)
        self.wanted = set()
        for topic in topics:
            try:
                self.wanted.add(self.resolve_topic_name(topic))
            except Exception as exc:  # noqa: BLE001 - rclpy raises its own name errors
                raise ValueError(f'topic {topic!r} is not a valid topic name ({exc})') from None
        self.path = resolve_output(self._param('output') or '')
        chunk_size = int(self._param('chunk_size'))
        compression = str(self._param('compression'))
        writer = LogWriter(self.path, chunk_size=chunk_size, compression=compression,
                           library='gradnmpc_ros recorder')
        self.progress = StoredProgress(
            self.create_publisher(Int64MultiArray, PROGRESS_TOPIC, PROGRESS_QOS),
            self.resolve_topic_name('state'),
            [self.resolve_topic_name(t) for t in ('cmd', 'cmd_vel')])
        self.sink = LogSink(writer, self.get_logger(), self.progress)
        try:
            self._setup()
        except BaseException:
            self.sink.close()
            raise

    def _setup(self) -> None:
        self._recording: Dict[str, Any] = {}
        self._param_nodes = [self._node_name(n) for n in self._param('parameter_nodes') or [] if n]
        self._param_cache: Dict[str, Dict[str, Any]] = {}
        self._param_clients: Dict[str, Any] = {}
        for target in self._param_nodes:
            self._param_clients[target] = (
                self.create_client(ListParameters, f'{target}/list_parameters'),
                self.create_client(GetParameters, f'{target}/get_parameters'))
        self._param_pending: set = set()
        if self._param_nodes:
            self.create_subscription(ParameterEvent, '/parameter_events', self._on_event,
                                     QoSProfile(depth=1000))
        self.get_logger().info(f'recording to {self.path}')
        self._types: Dict[str, str] = {}
        self._qos: Dict[str, QoSProfile] = {}
        self._recorded_type: Dict[str, str] = {}
        self._conflicts: set = set()
        #: Messages the middleware reported lost (never received), by topic.
        self.lost: Dict[str, int] = {}
        #: Send times of the controller's ticks (its latched state_error) and of the first
        #: command received, for what a late recorder missed of the volatile commands.
        self._tick_times: List[int] = []
        #: Commands sent before the recorder matched (see _count_missed_commands), by topic.
        self.missed: Dict[str, int] = {}
        self._first_command: Dict[str, int] = {}
        self._follow = {self.resolve_topic_name('controller/state_error'): self._tick_times.append}
        for name in ('cmd', 'cmd_vel', COMMAND_HISTORY):
            topic = self.resolve_topic_name(name)
            self._follow[topic] = lambda sent, topic=topic: self._first_command.setdefault(
                topic, sent)
        #: The backend each controller reported on /diagnostics, by node.
        self.backends: Dict[str, str] = {}
        self._lost_throttle = Throttle(1.0)
        for name, type_name in KNOWN_TYPES.items():
            topic = self.resolve_topic_name(name)
            if topic in self.wanted:
                self._subscribe(topic, type_name, None, name in NODE_OUTPUTS)
        self._discover()
        self.create_timer(DISCOVERY_PERIOD, self._discover)

    def _param(self, name: str):
        try:
            return self.get_parameter(name).value
        except ParameterUninitializedException:
            return None

    def _node_name(self, name: str) -> str:
        if name.startswith('/'):
            return name
        namespace = self.get_namespace().rstrip('/')
        return f'{namespace}/{name}'

    @property
    def error(self) -> Optional[LogWriteError]:
        """Return the write failure that stopped recording, if any."""
        return self.sink.error

    @property
    def recorded_topics(self) -> List[str]:
        """Return the topics subscribed to so far."""
        return sorted(self._recording)

    def _discover(self) -> None:
        for topic, _types in self.get_topic_names_and_types():
            if topic not in self.wanted:
                continue
            known = self._types.get(topic)
            infos = self.get_publishers_info_by_topic(topic)
            # The publishers' types (the graph's list also holds our own subscription's).
            types = sorted({mcap_io.normalize_type(i.topic_type) for i in infos})
            if topic in self._recording and known is None:
                self._check_late_types(topic, types)
                continue
            if not infos:
                continue
            if known is not None and types == [known]:
                # Subscribed at start: keep it if it matches every offer as rosbag2 would
                # request (reliable and transient local only when all publishers are).
                del self._types[topic]
                if _same_kind(self._qos[topic], subscription_qos(
                        [i.qos_profile for i in infos])):
                    continue
                self.get_logger().info(f'{topic}: resubscribing with the QoS its publishers '
                                       f'offer')
                self._drop(topic)
                known = None
            if len(types) != 1:
                self._drop(topic)
                self._recording[topic] = None
                self.get_logger().error(f'not recording {topic}: publishers disagree on the '
                                        f'type ({", ".join(types)})')
                continue
            if known is not None:
                self.get_logger().warning(f'{topic} is {types[0]}, not {known}: resubscribing')
                self._drop(topic)
            self._subscribe(topic, types[0], [i.qos_profile for i in infos])
        for target in self._param_nodes:
            if target not in self._param_cache and target not in self._param_pending:
                list_client, _get = self._param_clients[target]
                if list_client.service_is_ready():
                    self._fetch(target)

    def _check_late_types(self, topic: str, types: List[str]) -> None:
        """Say once that a publisher of another type joined a recorded topic (not recorded)."""
        recorded = self._recorded_type.get(topic)
        if recorded is None or topic in self._conflicts or types in ([], [recorded]):
            return
        self._conflicts.add(topic)
        self.get_logger().error(f'{topic}: publishers disagree on the type '
                                f'({", ".join(types)}); recording only {recorded}')

    def _drop(self, topic: str) -> None:
        subscription = self._recording.pop(topic, None)
        self._types.pop(topic, None)
        self._recorded_type.pop(topic, None)
        if subscription is not None:
            self.destroy_subscription(subscription)

    def _subscribe(self, topic: str, type_name: str, offered, latched: bool = False) -> None:
        """
        Subscribe (raw) to a topic; ``offered`` None means no publisher is known yet.

        Without offers the subscription is reliable, transient local if ``latched`` (a node
        output) else volatile, and the channel is registered, with the publishers' offered QoS,
        at the first message. Each message is stored with the middleware's receive time as its
        log time and the writer's send time as its publish time (as rosbag2 stores them), not
        the time the callback ran.
        """
        try:
            cls = message_class(type_name)
            mcap_io.message_definition(type_name)
        except (ValueError, mcap_io.SchemaError) as exc:
            self._recording[topic] = None
            self.get_logger().error(f'not recording {topic}: {exc}')
            return
        sink = self.sink
        registered = [False]

        def register() -> None:
            found = offered
            if found is None:
                found = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)
                         if i.topic_type == type_name]
            sink.channel(topic, type_name, [offered_profile(q) for q in found])
            registered[0] = True
            self.get_logger().info(f'recording {topic} [{type_name}]')

        if offered is not None:
            register()

        follow = self._follow.get(topic)
        backends = self._note_backends if topic == '/diagnostics' else None

        def on_message(data: bytes, info: Dict[str, Any]) -> None:
            if not registered[0]:
                register()
            received = info.get('received_timestamp') or time.time_ns()
            sent = info.get('source_timestamp') or received
            sink.message(topic, received, data, sent)
            if follow is not None:
                follow(sent)
            if backends is not None:
                backends(data)

        qos = subscription_qos(offered) if offered is not None else QoSProfile(
            depth=RECORD_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else
            DurabilityPolicy.VOLATILE)
        self._qos[topic] = qos
        self._recorded_type[topic] = mcap_io.normalize_type(type_name)
        self._recording[topic] = self.create_subscription(
            cls, topic, on_message, qos, raw=True, event_callbacks=SubscriptionEventCallbacks(
                message_lost=lambda info: self._on_lost(topic, info.total_count_change)))
        if offered is None:
            self._types[topic] = type_name

    def _note_backends(self, data: bytes) -> None:
        """
        Store the backend each controller says on /diagnostics it computes with, as metadata.

        The controller's own statement (its ``backend`` key-value), recorded as it comes: a
        :data:`~gradnmpc_ros.logs.mcap_io.BACKEND_METADATA` record {node: backend} whenever a
        node's is new or changed (a handful per run, at about 1 Hz of parsing).
        """
        try:
            array = deserialize_message(data, DiagnosticArray)
        except Exception:  # noqa: BLE001 - bytes that do not parse: stored as they are anyway
            return
        for status in array.status:
            value = next((kv.value for kv in status.values if kv.key == 'backend'), None)
            node = status.name.split(':')[0]
            if value is not None and self.backends.get(node) != value:
                self.backends[node] = value
                self.sink.metadata(mcap_io.BACKEND_METADATA, dict(self.backends))

    def _on_lost(self, topic: str, count: int) -> None:
        """Count and say (once a second per topic) messages the middleware lost for us."""
        self.lost[topic] = self.lost.get(topic, 0) + int(count)
        if self._lost_throttle.ready(topic, time.monotonic()):
            self.get_logger().warning(f'{topic}: {_messages(self.lost[topic])} lost so far '
                                      f'before the recorder received them ({LOST_CAUSE})')

    def _count_missed_commands(self) -> None:
        """
        Count as lost, and say, the commands of ticks sent before the first command received.

        The commands are volatile (``COMMAND_QOS``): a recorder that matched after the
        controller acted has none of the first ones on ``cmd``/``cmd_vel``, while it has the
        controller's latched ``state_error`` of every tick and, from our controller, the
        latched ``controller/command`` history (the same u each tick): the commands it holds
        there are not lost. A tick's command goes out just before its outputs, so each tick
        sent before the first command recorded on either is a command this log misses.
        """
        if not self._tick_times:
            return
        first = min(self._first_command.values(), default=math.inf)
        history = self.resolve_topic_name(COMMAND_HISTORY)
        topic = min((t for t in self._first_command if t != history),
                    key=self._first_command.get, default=None)
        topic = topic or self.resolve_topic_name('cmd')
        missed = sum(1 for sent in self._tick_times if sent < first)
        if missed:
            self.missed[topic] = missed
            self.get_logger().warning(
                f'{topic}: the commands of the first {missed} controller ticks were sent '
                'before the recorder matched (commands are volatile; start the recorder '
                f'before the controller, or record {history}, to keep them)')
        elif self._first_command.get(topic, math.inf) > self._first_command.get(history, 0):
            self.get_logger().info(
                f'{topic}: the first commands were sent before the recorder matched; '
                f'{history} holds them all')

    def _fetch(self, target: str) -> None:
        list_client, get_client = self._param_clients[target]
        self._param_pending.add(target)

        def on_values(names: List[str], future) -> None:
            self._param_pending.discard(target)
            result = future.result()
            if result is None:
                return
            self._param_cache[target] = {
                n: parameter_value(v) for n, v in zip(names, result.values)}
            self.sink.parameters(target, self._param_cache[target], time.time_ns())

        def on_names(future) -> None:
            result = future.result()
            if result is None:
                self._param_pending.discard(target)
                return
            names = list(result.result.names)
            request = GetParameters.Request(names=names)
            get_client.call_async(request).add_done_callback(
                lambda f: on_values(names, f))

        list_client.call_async(ListParameters.Request(depth=0)).add_done_callback(on_names)

    def _on_event(self, event: ParameterEvent) -> None:
        target = event.node
        if target not in self._param_clients:
            return
        cache = self._param_cache.get(target)
        if cache is None:
            if target not in self._param_pending and \
                    self._param_clients[target][0].service_is_ready():
                self._fetch(target)
            return
        for item in list(event.new_parameters) + list(event.changed_parameters):
            cache[item.name] = parameter_value(item.value)
        for item in event.deleted_parameters:
            cache.pop(item.name, None)
        self.sink.parameters(target, cache, time.time_ns())

    def close(self) -> bool:
        """
        Stop recording and finalize the file; return True if nothing was lost.

        What the middleware lost, and the commands sent before the recorder matched, are said
        per topic and stored in the log too, as the metadata record
        :data:`~gradnmpc_ros.logs.mcap_io.LOST_METADATA` ({topic: count}; ``{}`` when
        nothing was lost: a log without it is one whose recorder did not finish).
        """
        self._count_missed_commands()
        gone = {topic: self.lost.get(topic, 0) + self.missed.get(topic, 0)
                for topic in set(self.lost) | set(self.missed)}
        self.sink.metadata(mcap_io.LOST_METADATA,
                           {topic: str(count) for topic, count in sorted(gone.items())})
        ok = self.sink.close()
        for topic, count in sorted(self.lost.items()):
            self.get_logger().warning(f'{topic}: {_messages(count)} lost before the recorder '
                                      f'received them ({LOST_CAUSE})')
        if self.sink.dropped:
            self.get_logger().error(f'{_messages(self.sink.dropped)} not stored after the '
                                    f'write failure')
        self.get_logger().info(f'log {"finalized" if ok else "INCOMPLETE"}: {self.path} '
                               f'({_messages(self.sink.writer.message_count)})')
        return ok


def _messages(count: int) -> str:
    """Say ``count`` messages: '1 message', '2 messages'."""
    return f'{count} message' + ('' if count == 1 else 's')


def _parameter_help() -> str:
    """Render the recorder's parameters for ``--help``."""
    lines = []
    for name, kind, default, text in _NODE_PARAMETERS:
        kind_name = _TYPE_NAMES[kind]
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
          _parameter_help())],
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


def main(args: Optional[List[str]] = None) -> int:
    """Run the recorder until SIGINT/SIGTERM; 0: the log is complete, 2: a bad setting, else 1."""
    argv = list(sys.argv if args is None else args)
    options = build_parser().parse_args(cli.split_ros_args(argv[1:])[0])
    stop = threading.Event()
    install_stop_handlers(stop)
    try:
        init_ros(argv, 'record')
    except cli.StartupError as exc:
        print(f'record: error: {exc}', file=sys.stderr)
        return cli.EXIT_BAD_ARGUMENTS
    try:
        node = Recorder(parameter_overrides=overrides(options))
    except ParameterError as exc:
        source = cli.source_of(exc.name, cli.split_ros_args(argv[1:])[1])
        print(f'record: error: {exc} ({source}; `record --help` lists the parameters)',
              file=sys.stderr)
        rclpy.try_shutdown()
        return cli.EXIT_BAD_ARGUMENTS
    except (LogWriteError, ValueError) as exc:
        hint = ' (record never overwrites a log: choose another --output, or delete it)' \
            if isinstance(exc, mcap_io.LogExistsError) else ''
        print(f'record: error: {exc}{hint}', file=sys.stderr)
        rclpy.try_shutdown()
        # a value refused (compression, chunk size, a topic name) is a bad configuration
        return 1 if isinstance(exc, LogWriteError) else cli.EXIT_BAD_ARGUMENTS
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop.is_set() and node.error is None and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        ok = node.close()
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
