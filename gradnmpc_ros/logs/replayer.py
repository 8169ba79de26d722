"""
Publish a log's messages again, as recorded: same bytes, type and QoS, with the recorded timing.

:class:`Replayer` is the node of ``replay``; the what-if mode (:mod:`~gradnmpc_ros.logs.whatif`)
feeds its controller with it. Payloads are published serialized (never re-encoded) by
publishers of the recorded type and offered QoS, spaced as recorded divided by the rate.
"""

from dataclasses import dataclass
import threading
import time
from typing import Any, Dict, Optional, Sequence

from gradnmpc_ros.logs import mcap_io
from gradnmpc_ros.logs.mcap_io import LogReader
from gradnmpc_ros.logs.recording import message_class
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock


class ReplayError(ValueError):
    """The replay cannot start: nothing to publish, a bad remap, a missing controller."""


def parse_remaps(items: Sequence[str]) -> Dict[str, str]:
    """Return ``{from: to}`` for ``from:=to`` items; ReplayError naming a malformed one."""
    remaps = {}
    for item in items or ():
        source, sep, target = item.partition(':=')
        if not sep or not source or not target:
            raise ReplayError(f'remap {item!r} is not of the form from:=to')
        remaps[source] = target
    return remaps


REPLAY_DEPTH = 1000
MATCH_GRACE = 1.0  # [s] after the publishers matched, for the subscribers' side of the match
DISCOVERY_SETTLE = 2.0  # [s] the graph must stay unchanged before the running readers count
DISCOVERY_TIMEOUT = 10.0  # [s] at most, waiting for the running readers to match


def replay_qos(profiles: Sequence[mcap_io.QosProfile]) -> QoSProfile:
    """
    Return the QoS to publish with: the recorded offer when all publishers agreed.

    Reliability and durability follow the recorded profile; otherwise the default reliable,
    volatile. A transient-local topic keeps its recorded depth (what a late subscriber gets);
    a volatile one keeps at least REPLAY_DEPTH samples, since a reliable writer drops what a
    busy subscriber has not acknowledged yet once its history is full (history depth is the
    writer's own setting and does not change which subscribers match).
    """
    kinds = {(p.reliability, p.durability) for p in profiles}
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=REPLAY_DEPTH)
    if len(kinds) == 1:
        reliability, durability = kinds.pop()
        if reliability == 'best_effort':
            qos.reliability = ReliabilityPolicy.BEST_EFFORT
        if durability == 'transient_local':
            qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
        depth = max(p.depth for p in profiles)
        if profiles[0].history == 'keep_last' and depth > 0:
            latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
            qos.depth = depth if latched else max(depth, REPLAY_DEPTH)
    return qos


def _matches(topic: str, wanted: Sequence[str]) -> bool:
    return any(topic == w or topic == '/' + w.lstrip('/') for w in wanted)


@dataclass
class _Track:
    topic: str
    type_name: str
    publisher: Any


class Replayer(Node):
    """
    Node ``replay``: publish a log's messages with their recorded spacing.

    Parameters
    ----------
    log : LogReader
        The opened log.
    topics : sequence of str, optional
        Recorded topics to publish (default: all).
    remap : dict, optional
        Recorded topic -> topic to publish on.
    clock : bool
        Publish ``/clock`` from the log time (the recorded ``/clock`` is then not replayed).
    **kwargs
        Passed to :class:`rclpy.node.Node`.

    Raises
    ------
    ReplayError
        If no selected topic can be published.

    """

    def __init__(self, log: LogReader, topics: Optional[Sequence[str]] = None,
                 remap: Optional[Dict[str, str]] = None, clock: bool = False, **kwargs):
        super().__init__('replay', **kwargs)
        remap = dict(remap or {})
        self.log = log
        self.tracks: Dict[str, _Track] = {}
        for topic, info in sorted(log.channels.items()):
            if topics and not _matches(topic, topics):
                continue
            if clock and topic == '/clock':
                continue
            try:
                cls = message_class(info.type_name)
            except ValueError as exc:
                self.get_logger().warning(f'not replaying {topic}: {exc}')
                continue
            target = remap.get(topic, topic)
            self.tracks[topic] = _Track(target, info.type_name, self.create_publisher(
                cls, target, replay_qos(info.qos)))
        if not self.tracks:
            chosen = ', '.join(topics) if topics else 'all topics'
            raise ReplayError(f'{log.path}: nothing to replay ({chosen}; the log has '
                              f'{", ".join(sorted(log.channels)) or "no topics"})')
        self.clock_publisher = self.create_publisher(Clock, '/clock', 10) if clock else None
        self.messages = sorted(log.raw_messages(), key=lambda m: m.log_time_ns)
        self.published = 0

    def matched(self) -> bool:
        """Return whether every publisher has at least one subscriber."""
        publishers = [t.publisher for t in self.tracks.values()]
        if self.clock_publisher is not None:
            publishers.append(self.clock_publisher)
        return all(p.get_subscription_count() > 0 for p in publishers)

    def wait_for_subscribers(self, timeout: float, stop: threading.Event) -> bool:
        """
        Wait until every publisher has a subscriber (at most ``timeout`` s), then MATCH_GRACE s.

        The publisher side of a DDS match completes first; a volatile subscriber drops what it
        receives before its side completes, hence the grace period (0.3 s was too short on a
        loaded 2-core machine).
        """
        if wait_until(stop, timeout, self.matched):
            stop.wait(MATCH_GRACE)
            return True
        return False

    def _graph(self):
        """Return the nodes seen and (readers in the graph, readers matched) per track."""
        return (len(self.get_node_names_and_namespaces()),) + tuple(
            (self.count_subscribers(t.topic), t.publisher.get_subscription_count())
            for t in self.tracks.values())

    def wait_for_running_subscribers(self, stop: threading.Event,
                                     timeout: float = DISCOVERY_TIMEOUT) -> bool:
        """
        Wait until every subscriber already running on a replayed topic is matched.

        Discovery of the running nodes takes a moment (seconds on a loaded machine): first
        another node must appear (at most DISCOVERY_SETTLE + 3 s: a replay to nobody starts
        then), then the graph must stay the same for DISCOVERY_SETTLE s with every reader it
        shows matched by our publisher (at most ``timeout`` s in all), then MATCH_GRACE s pass
        for the readers' side of the match. Returns whether every reader seen was matched.
        """
        deadline = time.monotonic() + timeout
        wait_until(stop, DISCOVERY_SETTLE + 3.0, lambda: len(self.get_node_names()) > 1)
        last, since = None, time.monotonic()
        while not stop.is_set() and time.monotonic() < deadline:
            graph = self._graph()
            if graph != last:
                last, since = graph, time.monotonic()
            elif time.monotonic() - since >= DISCOVERY_SETTLE and \
                    all(matched >= readers for readers, matched in graph[1:]):
                break
            stop.wait(0.05)
        graph = self._graph()[1:]
        if any(matched for _readers, matched in graph):
            stop.wait(MATCH_GRACE)
        return all(matched >= readers for readers, matched in graph)

    def play(self, stop: threading.Event, rate: float = 1.0, start_offset: float = 0.0,
             loop: bool = False, on_message=None, on_start=None, before=None) -> int:
        """
        Publish the messages in log-time order until done (or ``stop`` is set).

        Parameters
        ----------
        stop : threading.Event
            Set it to end the replay early.
        rate : float
            Speed factor (> 0): 2 plays twice as fast.
        start_offset : float
            Seconds of the log to skip from its first message.
        loop : bool
            Start over at the end until stopped.
        on_message : callable, optional
            Called with each :class:`RawMessage` at its time (published or not).
        on_start : callable, optional
            Called with ``(first_log_time_ns, wall_monotonic_ns)`` when a pass starts, and
            again with the later wall time after a pause of ``before``.
        before : callable, optional
            Called with each :class:`RawMessage` at its time, before it is published; if it
            returns True it paused the replay, and the time it took is left out of the time
            line (the later messages keep their spacing from this one).

        Returns
        -------
        int
            Number of messages published.

        """
        if not rate > 0:
            raise ReplayError(f'rate {rate!r} must be > 0')
        if not start_offset >= 0:
            raise ReplayError(f'start offset {start_offset!r} must be >= 0 s')
        if not self.messages:
            return 0
        first = self.messages[0].log_time_ns + int(start_offset * 1e9)
        selected = [m for m in self.messages if m.log_time_ns >= first]
        while selected and not stop.is_set():
            wall0 = time.monotonic_ns()
            if on_start is not None:
                on_start(first, wall0)
            for message in selected:
                due = wall0 + (message.log_time_ns - first) / rate
                delay = (due - time.monotonic_ns()) * 1e-9
                if delay > 0 and stop.wait(delay):
                    return self.published
                if stop.is_set():
                    return self.published
                if before is not None:
                    called = time.monotonic_ns()
                    if before(message):
                        wall0 += time.monotonic_ns() - max(called, due)
                        if on_start is not None:
                            on_start(first, wall0)
                    if stop.is_set():
                        return self.published
                self._publish(message)
                if on_message is not None:
                    on_message(message)
            if not loop:
                break
        return self.published

    def wait_for_delivery(self, timeout: float = 2.0) -> bool:
        """Wait until reliable subscribers acknowledged everything (the last messages too)."""
        from rclpy.duration import Duration
        deadline = time.monotonic() + timeout
        publishers = [t.publisher for t in self.tracks.values()]
        return all(p.wait_for_all_acked(Duration(seconds=max(
            0.0, deadline - time.monotonic()))) for p in publishers)

    def _publish(self, message: mcap_io.RawMessage) -> None:
        if self.clock_publisher is not None:
            sec, nanosec = divmod(message.log_time_ns, 1_000_000_000)
            stamp = Clock()
            stamp.clock.sec, stamp.clock.nanosec = sec, nanosec
            self.clock_publisher.publish(stamp)
        track = self.tracks.get(message.topic)
        if track is not None:
            track.publisher.publish(message.data)
            self.published += 1


def wait_until(stop: threading.Event, timeout: float, predicate) -> bool:
    """Return whether ``predicate()`` came true within ``timeout`` seconds, unless stopped."""
    deadline = time.monotonic() + timeout
    while not stop.is_set() and time.monotonic() < deadline:
        if predicate():
            return True
        stop.wait(0.05)
    return False
