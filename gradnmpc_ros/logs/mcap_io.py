"""
Read and write the ros2-profile MCAP logs of gradnmpc_ros: the one module that knows the format.

A log is an MCAP file that ROS tools open as a bag: profile ``ros2``, one ``ros2msg`` schema per
message type holding the complete definition text (the ``.msg`` files of the ament index, every
dependency appended once after a line of 80 ``=`` and a ``MSG: pkg/Type`` line), one channel per
topic with ``cdr`` payloads and the publishers' ``offered_qos_profiles`` (YAML as rosbag2 writes
it), compressed chunks, message indexes, statistics and a summary. The parameters of the run's
nodes are metadata records named :data:`PARAMETERS_METADATA`.

Reading checks the cheapest things first (missing, empty, magic, header and profile, footer,
summary, then every record and chunk CRC) and raises one of the :class:`LogError` classes with
the path in the message. A file cut short (a recorder killed with SIGKILL) has no footer; with
``allow_truncated=True`` it is read up to its last complete record and :attr:`LogReader.truncated`
says so. This module imports no ROS client library: payloads are written as given (the
recorder passes the bytes it received) and decoded with mcap_ros2.
"""

from dataclasses import dataclass
import io
import json
import os
from pathlib import Path
import re
import struct
import time
from typing import Any, Dict, Iterable, Iterator, List, NamedTuple, Optional, Sequence, Tuple
import zlib

from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema, Statistics
from mcap.stream_reader import breakup_chunk, StreamReader
from mcap.writer import CompressionType, IndexType, Writer
from mcap_ros2.decoder import DecoderFactory
import yaml

MAGIC = b'\x89MCAP0\r\n'
PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
PARAMETERS_METADATA = 'gradnmpc_ros/parameters'
#: Metadata record of the messages the middleware lost for the recorder: {topic: count}.
LOST_METADATA = 'gradnmpc_ros/lost_messages'
#: Metadata record of the backend each controller said on /diagnostics it computes with:
#: {node: 'numba' or 'numpy (why)'}, written again whenever one is new or changes.
BACKEND_METADATA = 'gradnmpc_ros/backend'
DEFINITION_SEPARATOR = '=' * 80
INFINITE_NS = 2 ** 63 - 1
DEFAULT_CHUNK_SIZE = 256 * 1024
DEFAULT_CHUNK_AGE = 1.0
COMPRESSIONS = ('zstd', 'lz4', 'none')

_FOOTER_SIZE = 1 + 8 + 20 + len(MAGIC)
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'))
_TYPE_RE = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:(msg|srv|action)/)?([A-Za-z][A-Za-z0-9_]*)$')
_KNOWN_OPCODES = frozenset(int(op) for op in Opcode)


# ---------------------------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------------------------

class LogError(ValueError):
    """A log file cannot be read; the message names the path and the reason."""

    def __init__(self, path, reason: str):
        self.path = Path(path)
        self.reason = reason
        super().__init__(f'{self.path}: {reason}')


class LogMissingError(LogError):
    """The path does not exist or is not a regular file."""


class LogEmptyError(LogError):
    """The file has zero bytes."""


class NotMcapError(LogError):
    """The file does not start with the MCAP magic bytes."""


class LogCorruptError(LogError):
    """A record is malformed, a chunk fails its CRC or does not decompress."""


class LogProfileError(LogError):
    """The MCAP header names a profile other than ``ros2``."""


class LogTruncatedError(LogError):
    """The file ends before its footer (the writer was killed or the disk filled)."""


class LogSummaryError(LogError):
    """The footer is present but the summary section is missing or unreadable."""


class SchemaError(LookupError):
    """A message type's ``.msg`` definition cannot be found in the ament index."""


class LogWriteError(OSError):
    """The log cannot be created or written (unwritable path, full disk, closed writer)."""

    def __init__(self, path, reason: str):
        self.path = Path(path)
        self.reason = reason
        super().__init__(f'{self.path}: {reason}')


class LogExistsError(LogWriteError, FileExistsError):
    """The output file exists and overwriting was not asked for."""


# ---------------------------------------------------------------------------------------------
# Type names and message definitions
# ---------------------------------------------------------------------------------------------

def normalize_type(type_name: str) -> str:
    """Return ``pkg/msg/Type`` for ``pkg/Type`` or ``pkg/msg/Type``; ValueError otherwise."""
    match = _TYPE_RE.match(str(type_name).strip())
    if match is None:
        raise ValueError(f'message type {type_name!r} is not of the form pkg/msg/Type')
    package, namespace, name = match.groups()
    return f'{package}/{namespace or "msg"}/{name}'


def _short_type(type_name: str) -> str:
    package, namespace, name = normalize_type(type_name).split('/')
    return f'{package}/{name}' if namespace == 'msg' else f'{package}/{namespace}/{name}'


def ament_prefixes() -> List[Path]:
    """Return the install prefixes of ``AMENT_PREFIX_PATH`` in search order."""
    return [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]


def _find_definition_file(type_name: str, prefixes: Sequence[Path]) -> Path:
    package, namespace, name = normalize_type(type_name).split('/')
    for prefix in prefixes:
        marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / package
        candidate = prefix / 'share' / package / namespace / f'{name}.msg'
        if marker.exists() and candidate.is_file():
            return candidate
    where = ', '.join(str(p) for p in prefixes) or 'no prefix (AMENT_PREFIX_PATH is empty)'
    raise SchemaError(f'no definition {package}/{namespace}/{name}.msg in the ament index of '
                      f'{where}')


def msg_dependencies(text: str, package: str) -> List[str]:
    """
    Return the non-primitive field types of a ``.msg`` text as ``pkg/Type``, in order.

    Parameters
    ----------
    text : str
        Contents of a ``.msg`` file.
    package : str
        Package of that file; a field type without a package belongs to it.

    Returns
    -------
    list of str
        Each nested type once, in order of first appearance.

    """
    found: List[str] = []
    for raw_line in text.splitlines():
        line = raw_line.strip()
        if not line or line.startswith('#'):
            continue
        field_type = line.split()[0]
        field_type = field_type.split('[', 1)[0].split('<=', 1)[0]
        if field_type in _PRIMITIVES:
            continue
        dep = field_type if '/' in field_type else f'{package}/{field_type}'
        dep = _short_type(dep)
        if dep not in found:
            found.append(dep)
    return found


_definition_cache: Dict[Tuple[str, Tuple[Path, ...]], str] = {}


def message_definition(type_name: str, prefixes: Optional[Sequence[Path]] = None) -> str:
    """
    Return the complete ``ros2msg`` definition text of a message type.

    The top-level ``.msg`` text comes first; each nested type follows once (depth first, in
    order of appearance) after a line of 80 ``=`` and a line ``MSG: pkg/Type``, the layout of
    rosbag2's MCAP storage plugin.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` or ``pkg/Type``.
    prefixes : sequence of Path, optional
        Install prefixes to search (default: ``AMENT_PREFIX_PATH``).

    Raises
    ------
    SchemaError
        If the type or one of its dependencies has no ``.msg`` file in the index.

    """
    prefix_tuple = tuple(Path(p) for p in (ament_prefixes() if prefixes is None else prefixes))
    key = (normalize_type(type_name), prefix_tuple)
    if key in _definition_cache:
        return _definition_cache[key]
    seen = {_short_type(type_name)}

    def expand(name: str, depth: int) -> str:
        if depth > 50:
            raise SchemaError(f'definition of {type_name} nests deeper than 50 levels')
        text = _find_definition_file(name, prefix_tuple).read_text(encoding='utf-8')
        parts = [text]
        for dep in msg_dependencies(text, name.split('/')[0]):
            if dep in seen:
                continue
            seen.add(dep)
            parts.append(f'\n{DEFINITION_SEPARATOR}\nMSG: {dep}\n')
            parts.append(expand(dep, depth + 1))
        return ''.join(parts)

    result = expand(key[0], 0)
    _definition_cache[key] = result
    return result


# ---------------------------------------------------------------------------------------------
# QoS profiles as rosbag2 stores them
# ---------------------------------------------------------------------------------------------

_HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
_RELIABILITY = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                4: 'best_available'}
_DURABILITY = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
               4: 'best_available'}
_LIVELINESS = {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
               5: 'best_available'}
_FOXY_INFINITIES = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF)}


@dataclass(frozen=True)
class QosProfile:
    """
    One offered QoS profile, the fields of rosbag2's ``offered_qos_profiles`` entries.

    Policies are the lower-case names of rmw (``keep_last``, ``reliable``, ``transient_local``,
    ``automatic``); durations are nanoseconds, :data:`INFINITE_NS` for unlimited.
    """

    history: str = 'keep_last'
    depth: int = 10
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = 'automatic'
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def to_dict(self) -> Dict[str, Any]:
        """Return the mapping rosbag2 writes (durations as ``{sec, nsec}``)."""
        def duration(ns: int) -> Dict[str, int]:
            sec, nsec = divmod(int(ns), 1_000_000_000)
            return {'sec': sec, 'nsec': nsec}
        return {
            'history': self.history,
            'depth': int(self.depth),
            'reliability': self.reliability,
            'durability': self.durability,
            'deadline': duration(self.deadline_ns),
            'lifespan': duration(self.lifespan_ns),
            'liveliness': self.liveliness,
            'liveliness_lease_duration': duration(self.liveliness_lease_duration_ns),
            'avoid_ros_namespace_conventions': bool(self.avoid_ros_namespace_conventions),
        }

    @classmethod
    def from_dict(cls, item: Dict[str, Any]) -> 'QosProfile':
        """Build a profile from one rosbag2 entry (string or legacy integer policies)."""
        def policy(key: str, table: Dict[int, str], default: str) -> str:
            value = item.get(key, default)
            if isinstance(value, bool):
                raise ValueError(f'QoS {key} {value!r} is not a policy name')
            if isinstance(value, int):
                return table.get(value, 'unknown')
            return str(value).lower()

        def duration(key: str) -> int:
            value = item.get(key)
            if value is None:
                return INFINITE_NS
            sec, nsec = int(value.get('sec', 0)), int(value.get('nsec', 0))
            if (sec, nsec) in _FOXY_INFINITIES:
                return INFINITE_NS
            return min(sec * 1_000_000_000 + nsec, INFINITE_NS)

        return cls(
            history=policy('history', _HISTORY, 'keep_last'),
            depth=int(item.get('depth', 0)),
            reliability=policy('reliability', _RELIABILITY, 'reliable'),
            durability=policy('durability', _DURABILITY, 'volatile'),
            deadline_ns=duration('deadline'),
            lifespan_ns=duration('lifespan'),
            liveliness=policy('liveliness', _LIVELINESS, 'automatic'),
            liveliness_lease_duration_ns=duration('liveliness_lease_duration'),
            avoid_ros_namespace_conventions=bool(item.get('avoid_ros_namespace_conventions',
                                                          False)),
        )


def qos_to_yaml(profiles: Iterable[QosProfile]) -> str:
    """Serialize offered profiles as the YAML sequence of a rosbag2 ``offered_qos_profiles``."""
    items = [p.to_dict() for p in profiles]
    if not items:
        return ''
    return yaml.safe_dump(items, default_flow_style=False, sort_keys=False).rstrip('\n')


def qos_from_yaml(text: str) -> List[QosProfile]:
    """Parse an ``offered_qos_profiles`` string; ValueError naming the problem."""
    if not text or not text.strip():
        return []
    try:
        items = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f'offered_qos_profiles is not YAML: {exc}') from None
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise ValueError(f'offered_qos_profiles is not a list of mappings: {text[:80]!r}')
    return [QosProfile.from_dict(i) for i in items]


# ---------------------------------------------------------------------------------------------
# Parameters metadata
# ---------------------------------------------------------------------------------------------

def parameters_metadata(node: str, parameters: Dict[str, Any], log_time_ns: int) -> Dict[str, str]:
    """
    Return the metadata record body that stores one node's parameters at one time.

    Keys: ``node`` (fully qualified name), ``log_time_ns`` and ``parameters``, a JSON object of
    parameter name to value (numbers, strings, booleans and lists of them).
    """
    return {'node': str(node), 'log_time_ns': str(int(log_time_ns)),
            'parameters': json.dumps(parameters, sort_keys=True, allow_nan=True)}


# ---------------------------------------------------------------------------------------------
# Writer
# ---------------------------------------------------------------------------------------------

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


# ---------------------------------------------------------------------------------------------
# Reader
# ---------------------------------------------------------------------------------------------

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


@dataclass
class LogCheck:
    """What the structural check found; ``problem`` is None for a complete file."""

    path: Path
    size: int
    profile: str
    library: str
    data_start: int
    data_end: int
    has_footer: bool
    problem: Optional[str] = None


def _read_at(handle, offset: int, length: int) -> bytes:
    handle.seek(offset)
    return handle.read(length)


def check_log(path) -> LogCheck:
    """
    Check a log's structure, cheapest first, without reading its chunks.

    Order: the path exists and is a file; it is not empty; it starts with the MCAP magic; the
    first record is a complete header with profile ``ros2``; it ends with a footer and magic;
    the footer points at a readable summary. A missing footer is not raised here but returned
    as ``problem`` (the file may be read up to its last complete record).

    Raises
    ------
    LogMissingError, LogEmptyError, NotMcapError, LogCorruptError, LogProfileError,
    LogTruncatedError, LogSummaryError

    """
    path = Path(path)
    if not path.exists():
        raise LogMissingError(path, 'no such file')
    if not path.is_file():
        raise LogMissingError(path, 'is not a regular file')
    size = path.stat().st_size
    if size == 0:
        raise LogEmptyError(path, 'file is empty (0 bytes)')
    with open(path, 'rb') as handle:
        head = handle.read(len(MAGIC) + 9)
        if head[:len(MAGIC)] != MAGIC[:min(len(head), len(MAGIC))] or size < len(MAGIC):
            if head[:len(MAGIC)] == MAGIC[:len(head)]:
                raise LogTruncatedError(path, f'only {size} bytes, less than the MCAP magic')
            raise NotMcapError(path, f'not an MCAP file (starts with {head[:8]!r})')
        if len(head) < len(MAGIC) + 9:
            raise LogTruncatedError(path, 'file ends inside the MCAP header')
        opcode, length = struct.unpack('<BQ', head[len(MAGIC):])
        if opcode != Opcode.HEADER:
            raise LogCorruptError(path, f'first record has opcode {opcode:#04x}, not a header')
        data_start = len(MAGIC) + 9 + length
        if data_start > size:
            raise LogTruncatedError(path, 'file ends inside the MCAP header')
        body = handle.read(length)
        try:
            (plen,) = struct.unpack_from('<I', body, 0)
            profile = body[4:4 + plen].decode('utf-8')
            (llen,) = struct.unpack_from('<I', body, 4 + plen)
            library = body[8 + plen:8 + plen + llen].decode('utf-8')
        except (struct.error, UnicodeDecodeError) as exc:
            raise LogCorruptError(path, f'header record is malformed ({exc})') from None
        if profile != PROFILE:
            raise LogProfileError(path, f'MCAP profile is {profile!r}, expected {PROFILE!r}')
        check = LogCheck(path, size, profile, library, data_start, size, False)
        tail = _read_at(handle, size - _FOOTER_SIZE, _FOOTER_SIZE) if size >= data_start + \
            _FOOTER_SIZE else b''
        if len(tail) != _FOOTER_SIZE or tail[-len(MAGIC):] != MAGIC or \
                tail[0] != Opcode.FOOTER or struct.unpack_from('<Q', tail, 1)[0] != 20:
            check.problem = 'truncated: no MCAP footer (the writer did not finish)'
            return check
        check.has_footer = True
        summary_start, _offsets, summary_crc = struct.unpack_from('<QQI', tail, 9)
        footer_at = size - _FOOTER_SIZE
        if summary_start == 0:
            raise LogSummaryError(path, 'footer has no summary section (no indexes, no '
                                  'statistics)')
        if not data_start <= summary_start <= footer_at:
            raise LogSummaryError(path, f'footer points at summary offset {summary_start}, '
                                  f'outside the file')
        summary = _read_at(handle, summary_start, footer_at - summary_start)
        if summary_crc:
            crc = zlib.crc32(tail[:1 + 8 + 16], zlib.crc32(summary))
            if crc != summary_crc:
                raise LogSummaryError(path, 'summary section fails its CRC')
        try:
            records = list(_records_of(summary))
        except (McapError, struct.error, ValueError, UnicodeDecodeError) as exc:
            raise LogSummaryError(path, f'summary section is unreadable ({exc})') from None
        if not any(isinstance(r, Statistics) for r in records):
            raise LogSummaryError(path, 'summary section has no statistics record')
        check.data_end = summary_start
        return check


def _records_of(data: bytes) -> Iterator[Any]:
    """Yield the records of a byte string that holds complete records (no magic)."""
    records = StreamReader(io.BytesIO(data), skip_magic=True, emit_chunks=True).records
    while True:
        try:
            yield next(records)
        except EndOfFile:
            return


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
        return LogCorruptError(self.path, f'corrupt record at byte {offset}: {reason}')

    def _framed(self, handle, start: int, end: int) -> Iterator[Tuple[int, int, bytes]]:
        """Yield (offset, opcode, record bytes) of the complete records in [start, end)."""
        offset = start
        while offset < end:
            frame = _read_at(handle, offset, 9)
            if len(frame) < 9:
                self._cut(offset, 'inside a record header')
                return
            opcode, length = struct.unpack('<BQ', frame)
            if opcode not in _KNOWN_OPCODES:
                raise self._corrupt(offset, f'unknown opcode {opcode:#04x}')
            if offset + 9 + length > end:
                if self.check.has_footer:
                    raise self._corrupt(offset, f'record of {length} bytes runs past the data '
                                        f'section')
                self._cut(offset, f'inside a record of {length} bytes')
                return
            if opcode in (Opcode.FOOTER, Opcode.DATA_END):
                return
            yield offset, opcode, frame + handle.read(length)
            offset += 9 + length

    def _cut(self, offset: int, where: str) -> None:
        self.truncated = True
        self.problem = (f'truncated: no MCAP footer, file ends at byte {self.check.size} '
                        f'{where} starting at byte {offset}; read up to there')

    def _inner(self, offset: int, record: bytes) -> List[Any]:
        try:
            (parsed,) = list(_records_of(record))
            if isinstance(parsed, Chunk):
                return breakup_chunk(parsed, validate_crc=True)
            return [parsed]
        except LogError:
            raise
        except Exception as exc:  # noqa: BLE001 - every parser failure is a corrupt record
            raise self._corrupt(offset, f'{type(exc).__name__}: {exc}') from None

    def _scan(self) -> None:
        with open(self.path, 'rb') as handle:
            for offset, opcode, record in self._framed(handle, self.check.data_start,
                                                       self.check.data_end):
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
                for item in self._inner(offset, _read_at(handle, offset, length)):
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
