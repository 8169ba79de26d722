"""
The writing side of the recorder: a writer thread fed by a queue, and the lockstep progress.

Subscription callbacks only put what they received on the queue of a :class:`LogSink`; its thread
writes it, so a slow disk never delays a callback. :class:`StoredProgress` says what was
written of a lockstep loop's streams, so that the simulator never outruns the log.
"""

import queue
import threading
from typing import Any, Dict, Optional, Sequence

from gradnmpc_ros.logs import mcap_io
from gradnmpc_ros.logs.mcap_io import LogWriteError, LogWriter
from gradnmpc_ros.ros.conversions import header_stamp_ns
from std_msgs.msg import Int64MultiArray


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
