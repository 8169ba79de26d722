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

import math
import sys
import threading
import time
from typing import Any, Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray
from gradnmpc_ros.core.watchdog import Throttle
from gradnmpc_ros.logs import mcap_io
from gradnmpc_ros.logs.mcap_io import LogWriteError, LogWriter
from gradnmpc_ros.logs.recording import (
    build_parser, COMMAND_HISTORY, DEFAULT_TOPICS, DISCOVERY_PERIOD, install_stop_handlers,
    KNOWN_TYPES, LOST_CAUSE, message_class, NODE_OUTPUTS, NODE_PARAMETERS, offered_profile,
    overrides, parameter_value, RECORD_DEPTH, resolve_output, same_kind, subscription_qos,
    TYPE_NAMES)
from gradnmpc_ros.logs.sink import LogSink, StoredProgress
from gradnmpc_ros.ros import cli, PROGRESS_QOS, PROGRESS_TOPIC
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
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Int64MultiArray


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
        for name, kind, default, text in NODE_PARAMETERS:
            descriptor = ParameterDescriptor(description=text, type=kind, read_only=True)
            given = self._parameter_overrides.get(name)
            if given is not None and given.type_ == Parameter.Type.NOT_SET and \
                    kind != ParameterType.PARAMETER_STRING_ARRAY:  # rcl reads [] as no value
                raise ParameterError(name, f'must be of type {TYPE_NAMES[kind]} (got empty '
                                           'list [])')
            try:
                if default is None:
                    self.declare_parameter(name, Parameter.Type.STRING_ARRAY, descriptor)
                else:
                    self.declare_parameter(name, default, descriptor)
            except ParameterException:
                given = self._parameter_overrides[name]
                raise ParameterError(name, f'must be of type {TYPE_NAMES[kind]} (got '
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
                if same_kind(self._qos[topic], subscription_qos(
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
        elif history in self._first_command and \
                self._first_command.get(topic, math.inf) > self._first_command[history]:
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
