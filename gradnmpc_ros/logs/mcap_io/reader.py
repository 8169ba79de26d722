"""
Read a log after checking it: its channels, metadata and messages, raw or decoded.

:class:`LogReader` scans the file once (channels, metadata, where the messages are) and reads the
messages again per pass; payloads are decoded with mcap_ros2 from the schema stored in the log,
so no interface package is needed. A file cut short is read up to its last complete record when
asked (``allow_truncated``, see :mod:`~gradnmpc_ros.logs.mcap_io.recovery`).
"""

from dataclasses import dataclass
import json
from pathlib import Path
from typing import Any, Dict, Iterable, Iterator, List, NamedTuple, Optional, Tuple

from gradnmpc_ros.logs.mcap_io.errors import (
    corrupt_record, LogCorruptError, LogError, LogTruncatedError)
from gradnmpc_ros.logs.mcap_io.format import BACKEND_METADATA, PARAMETERS_METADATA
from gradnmpc_ros.logs.mcap_io.qos import qos_from_yaml, QosProfile
from gradnmpc_ros.logs.mcap_io.recovery import (
    check_log, complete_records, read_at, records_of)
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap_ros2.decoder import DecoderFactory


class LogMessage(NamedTuple):
    """One decoded message: ``(topic, type, log_time_ns, msg)``."""

    topic: str
    type_name: str
    log_time_ns: int
    msg: Any


class RawMessage(NamedTuple):
    """One message as stored: the CDR payload and its times."""

    topic: str
    type_name: str
    log_time_ns: int
    data: bytes
    publish_time_ns: int


@dataclass
class ChannelInfo:
    """A topic of the log: type, schema, offered QoS and message count."""

    channel_id: int
    topic: str
    type_name: str
    message_encoding: str
    schema_encoding: str
    definition: str
    qos: List[QosProfile]
    metadata: Dict[str, str]
    message_count: int = 0


class LogReader:
    """
    Open a log for reading after checking it; a context manager.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file.
    allow_truncated : bool
        Read a file without footer up to its last complete record instead of raising
        :class:`LogTruncatedError`; :attr:`truncated` and :attr:`problem` then say what happened.

    Raises
    ------
    LogError
        One of its subclasses, the first problem found (see :func:`check_log`), or
        :class:`LogCorruptError` for a malformed record, a bad chunk CRC or an unknown channel.

    """

    def __init__(self, path, *, allow_truncated: bool = False):
        self.path = Path(path)
        self.check = check_log(self.path)
        if self.check.problem is not None and not allow_truncated:
            raise LogTruncatedError(self.path, self.check.problem)
        self.truncated = self.check.problem is not None
        self.problem = self.check.problem
        self.channels: Dict[str, ChannelInfo] = {}
        self.metadata: List[Tuple[str, Dict[str, str]]] = []
        self._schemas: Dict[int, Schema] = {}
        self._channel_ids: Dict[int, ChannelInfo] = {}
        self._data_records: List[Tuple[int, int]] = []
        self.message_count = 0
        self.start_ns: Optional[int] = None
        self.end_ns: Optional[int] = None
        self._decoders = DecoderFactory()
        self._decode_cache: Dict[int, Any] = {}
        self._scan()

    def __enter__(self) -> 'LogReader':
        """Return the reader."""
        return self

    def __exit__(self, *exc_info) -> None:
        """Nothing to release (files are opened per pass)."""

    def _corrupt(self, offset: int, reason: str) -> LogCorruptError:
        return corrupt_record(self.path, offset, reason)

    def _cut(self, problem: str) -> None:
        self.truncated = True
        self.problem = problem

    def _inner(self, offset: int, record: bytes) -> List[Any]:
        try:
            (parsed,) = list(records_of(record))
            if isinstance(parsed, Chunk):
                return breakup_chunk(parsed, validate_crc=True)
            return [parsed]
        except LogError:
            raise
        except Exception as exc:  # noqa: BLE001 - every parser failure is a corrupt record
            raise self._corrupt(offset, f'{type(exc).__name__}: {exc}') from None

    def _scan(self) -> None:
        with open(self.path, 'rb') as handle:
            for offset, opcode, record in complete_records(handle, self.check, self._cut):
                if opcode not in (Opcode.CHUNK, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE,
                                  Opcode.METADATA):
                    continue
                has_messages = False
                for item in self._inner(offset, record):
                    if isinstance(item, Schema):
                        self._schemas[item.id] = item
                    elif isinstance(item, Channel):
                        self._add_channel(offset, item)
                    elif isinstance(item, Message):
                        has_messages = True
                        self._count(offset, item)
                    elif isinstance(item, Metadata):
                        self.metadata.append((item.name, dict(item.metadata)))
                if has_messages:
                    self._data_records.append((offset, len(record)))

    def _add_channel(self, offset: int, channel: Channel) -> None:
        if channel.id in self._channel_ids:
            return
        schema = self._schemas.get(channel.schema_id)
        if schema is None:
            raise self._corrupt(offset, f'channel {channel.topic!r} refers to unknown schema '
                                f'{channel.schema_id}')
        try:
            qos = qos_from_yaml(channel.metadata.get('offered_qos_profiles', ''))
        except ValueError as exc:
            raise self._corrupt(offset, f'channel {channel.topic!r}: {exc}') from None
        info = ChannelInfo(channel.id, channel.topic, schema.name, channel.message_encoding,
                           schema.encoding, schema.data.decode('utf-8', 'replace'), qos,
                           dict(channel.metadata))
        self._channel_ids[channel.id] = info
        self.channels.setdefault(channel.topic, info)

    def _count(self, offset: int, message: Message) -> None:
        info = self._channel_ids.get(message.channel_id)
        if info is None:
            raise self._corrupt(offset, f'message on unknown channel {message.channel_id}')
        info.message_count += 1
        self.message_count += 1
        t = message.log_time
        self.start_ns = t if self.start_ns is None else min(self.start_ns, t)
        self.end_ns = t if self.end_ns is None else max(self.end_ns, t)

    def raw_messages(self, topics: Optional[Iterable[str]] = None) -> Iterator[RawMessage]:
        """Yield the stored messages in file order, optionally only those of some topics."""
        wanted = None if topics is None else set(topics)
        with open(self.path, 'rb') as handle:
            for offset, length in self._data_records:
                for item in self._inner(offset, read_at(handle, offset, length)):
                    if not isinstance(item, Message):
                        continue
                    info = self._channel_ids[item.channel_id]
                    if wanted is not None and info.topic not in wanted:
                        continue
                    yield RawMessage(info.topic, info.type_name, item.log_time, item.data,
                                     item.publish_time)

    def decode(self, raw: RawMessage) -> Any:
        """Deserialize one payload with the schema stored in the log (mcap_ros2)."""
        info = self.channels[raw.topic]
        decoder = self._decode_cache.get(info.channel_id)
        if decoder is None:
            schema = next(s for s in self._schemas.values() if s.name == info.type_name)
            try:
                decoder = self._decoders.decoder_for(info.message_encoding, schema)
            except Exception as exc:  # noqa: BLE001 - a schema the decoder cannot parse
                raise LogCorruptError(self.path, f'schema of {info.type_name} on {raw.topic!r} '
                                      f'does not parse: {exc}') from None
            if decoder is None:
                raise LogCorruptError(self.path, f'no decoder for {raw.topic!r} '
                                      f'({info.message_encoding}, {info.schema_encoding})')
            self._decode_cache[info.channel_id] = decoder
        try:
            return decoder(raw.data)
        except Exception as exc:  # noqa: BLE001 - any decode failure is a corrupt payload
            raise LogCorruptError(self.path, f'message on {raw.topic!r} at {raw.log_time_ns} '
                                  f'does not decode as {info.type_name}: {exc}') from None

    def messages(self, topics: Optional[Iterable[str]] = None) -> Iterator[LogMessage]:
        """Yield ``(topic, type, log_time_ns, msg)`` in file order, decoded with mcap_ros2."""
        for raw in self.raw_messages(topics):
            yield LogMessage(raw.topic, raw.type_name, raw.log_time_ns, self.decode(raw))

    def parameter_history(self) -> List[Tuple[int, str, Dict[str, Any]]]:
        """Return every stored parameter snapshot as ``(log_time_ns, node, parameters)``."""
        found = []
        for name, data in self.metadata:
            if name != PARAMETERS_METADATA:
                continue
            try:
                params = json.loads(data.get('parameters', '{}'))
                stamp = int(data.get('log_time_ns', '0'))
            except ValueError as exc:
                raise LogCorruptError(self.path, f'parameters metadata does not parse: {exc}') \
                    from None
            found.append((stamp, data.get('node', ''), params))
        return found

    def parameters(self) -> Dict[str, Dict[str, Any]]:
        """Return the last stored parameters of each node, keyed by fully qualified name."""
        latest: Dict[str, Dict[str, Any]] = {}
        for _stamp, node, params in sorted(self.parameter_history(), key=lambda e: e[0]):
            latest[node] = params
        return latest

    def backends(self) -> Dict[str, str]:
        """Return the backend each controller reported, by node (empty: none was recorded)."""
        found: Dict[str, str] = {}
        for name, data in self.metadata:
            if name == BACKEND_METADATA:
                found.update(data)
        return found


def open_log(path, *, allow_truncated: bool = False) -> LogReader:
    """Open a log for reading; see :class:`LogReader`."""
    return LogReader(path, allow_truncated=allow_truncated)
