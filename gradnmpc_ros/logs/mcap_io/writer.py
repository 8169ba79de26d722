"""
Write a ros2-profile MCAP log: schemas once per type, a channel per topic, compressed chunks.

Payloads are written as given (the recorder passes the CDR bytes it received). A chunk is closed
when it is large or old (``max_chunk_age``), so a writer killed mid-run leaves at most that much
unreadable; :meth:`LogWriter.close` writes the indexes, statistics, summary and footer.
"""

from dataclasses import dataclass
import json
import os
from pathlib import Path
import time
from typing import Any, Dict, Iterable, Optional

from gradnmpc_ros.logs.mcap_io.errors import LogExistsError, LogWriteError
from gradnmpc_ros.logs.mcap_io.format import (
    COMPRESSIONS, DEFAULT_CHUNK_AGE, DEFAULT_CHUNK_SIZE, MESSAGE_ENCODING, PARAMETERS_METADATA,
    PROFILE, SCHEMA_ENCODING)
from gradnmpc_ros.logs.mcap_io.qos import qos_to_yaml, QosProfile
from gradnmpc_ros.logs.mcap_io.schemas import message_definition, normalize_type
from mcap.writer import CompressionType, IndexType, Writer


def parameters_metadata(node: str, parameters: Dict[str, Any], log_time_ns: int) -> Dict[str, str]:
    """
    Return the metadata record body that stores one node's parameters at one time.

    Keys: ``node`` (fully qualified name), ``log_time_ns`` and ``parameters``, a JSON object of
    parameter name to value (numbers, strings, booleans and lists of them).
    """
    return {'node': str(node), 'log_time_ns': str(int(log_time_ns)),
            'parameters': json.dumps(parameters, sort_keys=True, allow_nan=True)}


@dataclass
class _WriterChannel:
    channel_id: int
    type_name: str
    count: int = 0


class LogWriter:
    """
    Write a ros2-profile MCAP log; a context manager that finalizes on exit.

    Parameters
    ----------
    path : str or Path
        Output file; its directory must exist.
    overwrite : bool
        Replace an existing file. By default an existing file is a :class:`LogExistsError`.
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression.
    chunk_size : int
        Uncompressed bytes after which a chunk is closed and written.
    max_chunk_age : float
        Seconds after which :meth:`flush_if_due` (called by :meth:`write`) closes the open
        chunk even if it is small, so that a killed writer loses at most this much. 0 disables.
    library : str, optional
        Writer name stored in the MCAP header.

    Raises
    ------
    LogExistsError, LogWriteError
        If the file exists or cannot be created and written (a missing directory is created).

    """

    def __init__(self, path, *, overwrite: bool = False, compression: str = 'zstd',
                 chunk_size: int = DEFAULT_CHUNK_SIZE, max_chunk_age: float = DEFAULT_CHUNK_AGE,
                 library: Optional[str] = None):
        self.path = Path(path)
        if compression not in COMPRESSIONS:
            raise ValueError(f'compression {compression!r} is not one of {COMPRESSIONS}')
        if int(chunk_size) < 1:
            raise ValueError(f'chunk_size {chunk_size!r} must be a positive number of bytes')
        if not max_chunk_age >= 0:
            raise ValueError(f'max_chunk_age {max_chunk_age!r} must be >= 0 seconds')
        if self.path.is_dir():
            raise LogWriteError(self.path, 'is a directory, not a file')
        try:  # the one rule of every output: a missing directory is created
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise LogWriteError(self.path, f'cannot create its directory {self.path.parent}: '
                                           f'{exc.strerror or exc}') from None
        try:
            self._file = open(self.path, 'wb' if overwrite else 'xb')
        except FileExistsError:
            raise LogExistsError(self.path, 'exists already') from None
        except OSError as exc:
            raise LogWriteError(self.path, f'cannot create: {exc.strerror or exc}') from None
        kind = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}[compression]
        self._mcap = Writer(self._file, chunk_size=int(chunk_size), compression=kind,
                            index_types=IndexType.ALL, repeat_channels=True, repeat_schemas=True,
                            use_chunking=True, use_statistics=True, use_summary_offsets=True)
        self._schemas: Dict[str, int] = {}
        self._channels: Dict[str, _WriterChannel] = {}
        self._max_age = float(max_chunk_age)
        self._pending = 0
        self._last_flush = time.monotonic()
        self._closed = False
        self.failed: Optional[LogWriteError] = None
        self.message_count = 0
        self._guard(lambda: self._mcap.start(profile=PROFILE,
                                             library=library or 'gradnmpc_ros mcap_io'))
        self._guard(self._file.flush)

    def _guard(self, action):
        if self._closed:
            raise LogWriteError(self.path, 'writer is closed')
        if self.failed is not None:
            raise self.failed
        try:
            return action()
        except OSError as exc:
            self.failed = LogWriteError(self.path, f'write failed: {exc.strerror or exc}')
            raise self.failed from None

    def __enter__(self) -> 'LogWriter':
        """Return the writer."""
        return self

    def __exit__(self, *exc_info) -> None:
        """Finalize the file (summary, footer) and close it."""
        self.close()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    @property
    def topics(self) -> Dict[str, str]:
        """Return the registered topics and their ``pkg/msg/Type`` names."""
        return {t: c.type_name for t, c in self._channels.items()}

    def add_channel(self, topic: str, type_name: str, qos: Iterable[QosProfile] = (),
                    definition: Optional[str] = None) -> int:
        """
        Register a topic (and its type's schema once); return the channel id.

        Parameters
        ----------
        topic : str
            Fully qualified topic name.
        type_name : str
            ``pkg/msg/Type``.
        qos : iterable of QosProfile
            The profiles offered by the topic's publishers, stored as ``offered_qos_profiles``.
        definition : str, optional
            Complete ``ros2msg`` text; by default built by :func:`message_definition`.

        """
        type_name = normalize_type(type_name)
        known = self._channels.get(topic)
        if known is not None:
            if known.type_name != type_name:
                raise ValueError(f'topic {topic!r} is registered as {known.type_name}, '
                                 f'not {type_name}')
            return known.channel_id
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            text = message_definition(type_name) if definition is None else definition
            schema_id = self._guard(lambda: self._mcap.register_schema(
                type_name, SCHEMA_ENCODING, text.encode('utf-8')))
            self._schemas[type_name] = schema_id
        metadata = {'offered_qos_profiles': qos_to_yaml(qos)}
        channel_id = self._guard(lambda: self._mcap.register_channel(
            topic, MESSAGE_ENCODING, schema_id, metadata))
        self._channels[topic] = _WriterChannel(channel_id, type_name)
        return channel_id

    def write(self, topic: str, log_time_ns: int, data: bytes,
              publish_time_ns: Optional[int] = None) -> None:
        """
        Append one CDR payload, as received, to a registered topic.

        Parameters
        ----------
        topic : str
            A topic registered with :meth:`add_channel`.
        log_time_ns : int
            Receive time, nanoseconds since the epoch.
        data : bytes
            The serialized message.
        publish_time_ns : int, optional
            Publisher's time (default: ``log_time_ns``).

        """
        channel = self._channels.get(topic)
        if channel is None:
            raise KeyError(f'topic {topic!r} has no channel; call add_channel first')
        if not isinstance(log_time_ns, int) or isinstance(log_time_ns, bool) or log_time_ns < 0:
            raise ValueError(f'log_time_ns {log_time_ns!r} must be a non-negative int')
        publish = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        channel.count += 1
        self._guard(lambda: self._mcap.add_message(
            channel.channel_id, log_time_ns, bytes(data), publish, channel.count))
        self.message_count += 1
        self._pending += 1
        self.flush_if_due()

    def add_metadata(self, name: str, data: Dict[str, str]) -> None:
        """Append a metadata record (string keys and values)."""
        body = {str(k): str(v) for k, v in data.items()}
        self._guard(lambda: self._mcap.add_metadata(str(name), body))

    def add_parameters(self, node: str, parameters: Dict[str, Any], log_time_ns: int) -> None:
        """Store one node's parameters as a :data:`PARAMETERS_METADATA` record."""
        self.add_metadata(PARAMETERS_METADATA, parameters_metadata(node, parameters, log_time_ns))
        self._guard(self._file.flush)

    def flush(self) -> None:
        """Close the open chunk and push everything written so far to the file."""
        self._guard(self._mcap.flush)
        self._pending = 0
        self._last_flush = time.monotonic()

    def flush_if_due(self) -> bool:
        """Flush if the open chunk is older than ``max_chunk_age``; return whether it did."""
        if self._pending and self._max_age > 0 and \
                time.monotonic() - self._last_flush >= self._max_age:
            self.flush()
            return True
        return False

    def close(self) -> None:
        """Write the last chunk, summary and footer, sync and close the file (idempotent)."""
        if self._closed:
            return
        try:
            if self.failed is None:
                self._guard(self._mcap.finish)
                self._guard(self._file.flush)
                self._guard(lambda: os.fsync(self._file.fileno()))
        finally:
            self._closed = True
            try:
                self._file.close()
            except OSError as exc:
                if self.failed is None:
                    self.failed = LogWriteError(self.path, f'close failed: {exc.strerror}')
                    raise self.failed from None
