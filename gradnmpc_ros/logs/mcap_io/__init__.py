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
says so. No module here imports a ROS client library: payloads are written as given (the
recorder passes the bytes it received) and decoded with mcap_ros2.

The parts, as rosbags keeps them apart: :mod:`.format` (names and numbers of the layout),
:mod:`.errors`, :mod:`.schemas` (type names, definitions), :mod:`.qos`, :mod:`.writer`,
:mod:`.reader` and :mod:`.recovery` (the structural check, reading a file cut short). Every
public name is importable from here, ``from gradnmpc_ros.logs.mcap_io import LogReader``.
"""

from gradnmpc_ros.logs.mcap_io.errors import (
    LogCorruptError, LogEmptyError, LogError, LogExistsError, LogMissingError, LogProfileError,
    LogSummaryError, LogTruncatedError, LogWriteError, NotMcapError, SchemaError)
from gradnmpc_ros.logs.mcap_io.format import (
    BACKEND_METADATA, COMPRESSIONS, DEFAULT_CHUNK_AGE, DEFAULT_CHUNK_SIZE, DEFINITION_SEPARATOR,
    INFINITE_NS, LOST_METADATA, MAGIC, MESSAGE_ENCODING, PARAMETERS_METADATA, PROFILE,
    SCHEMA_ENCODING)
from gradnmpc_ros.logs.mcap_io.qos import qos_from_yaml, qos_to_yaml, QosProfile
from gradnmpc_ros.logs.mcap_io.reader import (
    ChannelInfo, LogMessage, LogReader, open_log, RawMessage)
from gradnmpc_ros.logs.mcap_io.recovery import check_log, LogCheck
from gradnmpc_ros.logs.mcap_io.schemas import (
    ament_prefixes, message_definition, msg_dependencies, normalize_type)
from gradnmpc_ros.logs.mcap_io.writer import LogWriter, parameters_metadata

__all__ = [
    'ament_prefixes', 'BACKEND_METADATA', 'ChannelInfo', 'check_log', 'COMPRESSIONS',
    'DEFAULT_CHUNK_AGE', 'DEFAULT_CHUNK_SIZE', 'DEFINITION_SEPARATOR', 'INFINITE_NS', 'LogCheck',
    'LogCorruptError', 'LogEmptyError', 'LogError', 'LogExistsError', 'LogMessage',
    'LogMissingError', 'LogProfileError', 'LogReader', 'LogSummaryError', 'LogTruncatedError',
    'LogWriteError', 'LogWriter', 'LOST_METADATA', 'MAGIC', 'MESSAGE_ENCODING',
    'message_definition', 'msg_dependencies', 'normalize_type', 'NotMcapError', 'open_log',
    'PARAMETERS_METADATA', 'parameters_metadata', 'PROFILE', 'qos_from_yaml', 'qos_to_yaml',
    'QosProfile', 'RawMessage', 'SCHEMA_ENCODING', 'SchemaError',
]
