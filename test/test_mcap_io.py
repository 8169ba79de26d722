"""Tests of gradnmpc_ros.logs.mcap_io: schemas, QoS, writing, reading and every bad-file case."""

import json
import os
from pathlib import Path
import struct
import sys

from gradnmpc_ros.logs import mcap_io
from gradnmpc_ros.logs.mcap_io import (
    LogCorruptError, LogEmptyError, LogExistsError, LogMissingError, LogProfileError, LogReader,
    LogSummaryError, LogTruncatedError, LogWriteError, LogWriter, NotMcapError, QosProfile,
    SchemaError)
from mcap.reader import make_reader
from mcap.writer import IndexType, Writer
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores


STORE = get_typestore(Stores.ROS2_JAZZY)
SEP = '=' * 80


@pytest.fixture(autouse=True)
def _ament_prefix(monkeypatch):
    """Point the ament index at the venv, where the interface packages are installed."""
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    if sys.prefix not in prefixes:
        monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join([sys.prefix] + prefixes))


def joint_state(i):
    """Return the CDR bytes of a JointState with positions (i, 2i, -i) and stamp i ms."""
    js = STORE.types['sensor_msgs/msg/JointState']
    header = STORE.types['std_msgs/msg/Header']
    stamp = STORE.types['builtin_interfaces/msg/Time']
    msg = js(header=header(stamp=stamp(sec=0, nanosec=i * 1_000_000), frame_id='odom'),
             name=['x', 'y', 'theta'], position=np.array([i, 2.0 * i, -1.0 * i]),
             velocity=np.array([], dtype=float), effort=np.array([], dtype=float))
    return bytes(STORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))


def float64(value):
    """Return the CDR bytes of a std_msgs/Float64."""
    msg = STORE.types['std_msgs/msg/Float64'](data=float(value))
    return bytes(STORE.serialize_cdr(msg, 'std_msgs/msg/Float64'))


def make_log(path, count=200, chunk_size=2048, compression='zstd'):
    """Write a log with ``count`` states and errors, 10 ms apart, several chunks; return times."""
    times = [1_000_000_000 + 10_000_000 * i for i in range(count)]
    with LogWriter(path, chunk_size=chunk_size, compression=compression) as writer:
        writer.add_parameters('/controller', {'u_max': [0.3, 0.3], 'horizon': 10}, times[0])
        writer.add_channel('/state', 'sensor_msgs/msg/JointState',
                           [QosProfile(depth=5, durability='transient_local')])
        writer.add_channel('/controller/predicted_error', 'std_msgs/msg/Float64', [QosProfile()])
        for i, stamp in enumerate(times):
            writer.write('/state', stamp, joint_state(i))
            writer.write('/controller/predicted_error', stamp + 1, float64(0.5 ** i))
    return times


def test_definition_of_a_nested_type_holds_each_dependency_once_in_the_msg_layout():
    text = mcap_io.message_definition('nav_msgs/msg/Path')
    headers = [line for line in text.splitlines() if line.startswith('MSG: ')]
    assert headers == ['MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time',
                       'MSG: geometry_msgs/PoseStamped', 'MSG: geometry_msgs/Pose',
                       'MSG: geometry_msgs/Point', 'MSG: geometry_msgs/Quaternion']
    assert text.count(SEP) == len(headers)
    assert text.startswith(Path(sys.prefix, 'share/nav_msgs/msg/Path.msg').read_text())
    for block in text.split(SEP + '\n')[1:]:
        assert block.startswith('MSG: ')


def test_definition_accepts_the_short_type_name():
    assert mcap_io.message_definition('std_msgs/Float64') == \
        mcap_io.message_definition('std_msgs/msg/Float64')


@pytest.mark.parametrize('name, error', [
    ('no_such_pkg/msg/Thing', SchemaError),
    ('std_msgs/msg/NoSuchType', SchemaError),
    ('not a type', ValueError),
])
def test_definition_of_an_unknown_type_is_an_error_naming_it(name, error):
    with pytest.raises(error, match=name.split('/')[-1] if '/' in name else 'pkg/msg/Type'):
        mcap_io.message_definition(name)


def test_dependencies_skip_primitives_comments_constants_and_bounds():
    text = ('# Header comment\nuint8 OK=0\nstring<=10 name\nfloat64[3] v\nPoint p\n'
            'geometry_msgs/Vector3[] vs  # trailing\nbuiltin_interfaces/msg/Time t\n')
    assert mcap_io.msg_dependencies(text, 'geometry_msgs') == [
        'geometry_msgs/Point', 'geometry_msgs/Vector3', 'builtin_interfaces/Time']


def test_qos_yaml_has_the_rosbag2_shape_and_round_trips():
    profile = QosProfile(depth=1, reliability='best_effort', durability='transient_local',
                         deadline_ns=1_500_000_000)
    text = mcap_io.qos_to_yaml([profile])
    assert text.startswith('- history: keep_last\n  depth: 1\n  reliability: best_effort\n')
    assert '  deadline:\n    sec: 1\n    nsec: 500000000\n' in text
    assert '  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n' in text
    assert text.endswith('avoid_ros_namespace_conventions: false')
    assert mcap_io.qos_from_yaml(text) == [profile]


def test_qos_reader_understands_legacy_integer_policies_and_foxy_infinity():
    legacy = ('- history: 3\n  depth: 0\n  reliability: 1\n  durability: 1\n  deadline:\n'
              '    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n')
    (profile,) = mcap_io.qos_from_yaml(legacy)
    assert (profile.reliability, profile.durability, profile.liveliness) == \
        ('reliable', 'transient_local', 'automatic')
    assert profile.deadline_ns == mcap_io.INFINITE_NS


def test_written_log_reads_back_with_rosbags(tmp_path):
    path = tmp_path / 'run.mcap'
    times = make_log(path)
    with AnyReader([path]) as reader:
        topics = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert topics == {'/state': ('sensor_msgs/msg/JointState', 200),
                          '/controller/predicted_error': ('std_msgs/msg/Float64', 200)}
        state = next(c for c in reader.connections if c.topic == '/state')
        (qos,) = state.ext.offered_qos_profiles
        assert qos.depth == 5 and qos.durability.name == 'TRANSIENT_LOCAL'
        stamps, positions = [], []
        for connection, stamp, raw in reader.messages(connections=[state]):
            stamps.append(stamp)
            positions.append(reader.deserialize(raw, connection.msgtype).position.tolist())
    assert stamps == times
    assert positions == [[i, 2.0 * i, -1.0 * i] for i in range(200)]


def test_written_log_reads_back_with_the_mcap_library(tmp_path):
    path = tmp_path / 'run.mcap'
    times = make_log(path, compression='lz4')
    with open(path, 'rb') as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        assert reader.get_header().profile == 'ros2'
        assert summary.statistics.message_count == 400
        assert len(summary.chunk_indexes) > 3
        assert {c.compression for c in summary.chunk_indexes} == {'lz4'}
        assert all(ci.message_index_offsets for ci in summary.chunk_indexes)
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}
        assert all('offered_qos_profiles' in c.metadata for c in summary.channels.values())
        errors = [m for _s, c, m in reader.iter_messages(topics=['/controller/predicted_error'])]
        (meta,) = list(reader.iter_metadata())
    assert [m.log_time for m in errors] == [t + 1 for t in times]
    assert meta.name == mcap_io.PARAMETERS_METADATA
    assert json.loads(meta.metadata['parameters']) == {'u_max': [0.3, 0.3], 'horizon': 10}


def test_our_reader_decodes_topics_times_values_and_parameters(tmp_path):
    path = tmp_path / 'run.mcap'
    times = make_log(path)
    reader = LogReader(path)
    assert not reader.truncated and reader.problem is None
    assert reader.message_count == 400
    assert reader.channels['/state'].type_name == 'sensor_msgs/msg/JointState'
    assert reader.channels['/state'].message_count == 200
    assert reader.parameters() == {'/controller': {'u_max': [0.3, 0.3], 'horizon': 10}}
    errors = [(t, m.data) for _topic, _type, t, m in
              reader.messages(['/controller/predicted_error'])]
    assert errors == [(stamp + 1, 0.5 ** i) for i, stamp in enumerate(times)]
    raw = list(reader.raw_messages(['/state']))
    assert [r.data for r in raw] == [joint_state(i) for i in range(200)]


def test_writer_refuses_to_overwrite_unless_told(tmp_path):
    path = tmp_path / 'run.mcap'
    make_log(path, count=3)
    with pytest.raises(LogExistsError, match='exists already'):
        LogWriter(path)
    with LogWriter(path, overwrite=True) as writer:
        writer.add_channel('/x', 'std_msgs/msg/Float64')
        writer.write('/x', 5, float64(1.0))
    assert LogReader(path).message_count == 1


@pytest.mark.parametrize('where', ['file.txt/run.mcap', 'file.txt/sub/run.mcap', '.'])
def test_writer_on_an_unwritable_path_is_a_clear_error(tmp_path, where):
    (tmp_path / 'file.txt').write_text('x')
    with pytest.raises(LogWriteError, match=str(tmp_path)):
        LogWriter(tmp_path / where)


def test_writer_creates_a_missing_directory(tmp_path):
    # The one output rule of record, replay --what-if, experiment --output and plot -o.
    path = tmp_path / 'missing' / 'dir' / 'run.mcap'
    with LogWriter(path) as writer:
        writer.add_channel('/x', 'std_msgs/msg/Float64')
        writer.write('/x', 5, float64(1.0))
    assert LogReader(path).message_count == 1


def test_writer_on_a_full_disk_fails_at_start_naming_the_path():
    with pytest.raises(LogWriteError, match='/dev/full.*No space left'):
        LogWriter('/dev/full', overwrite=True)


def test_writer_rejects_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match='compression'):
        LogWriter(tmp_path / 'a.mcap', compression='gzip')
    with LogWriter(tmp_path / 'b.mcap') as writer:
        writer.add_channel('/x', 'std_msgs/msg/Float64')
        with pytest.raises(ValueError, match='registered as std_msgs/msg/Float64'):
            writer.add_channel('/x', 'std_msgs/msg/Bool')
        with pytest.raises(KeyError, match='/y'):
            writer.write('/y', 1, b'')
        with pytest.raises(ValueError, match='log_time_ns'):
            writer.write('/x', 1.5, float64(1.0))


def test_old_chunks_are_flushed_so_a_killed_writer_loses_little(tmp_path, monkeypatch):
    # A chunk far from full is still written once it is max_chunk_age old (a fake clock).
    from gradnmpc_ros.logs import mcap_io
    clock = [100.0]
    monkeypatch.setattr(mcap_io.time, 'monotonic', lambda: clock[0])
    path = tmp_path / 'run.mcap'
    writer = LogWriter(path, chunk_size=10 ** 9, max_chunk_age=1.0)
    writer.add_channel('/x', 'std_msgs/msg/Float64')
    writer.write('/x', 1, float64(1.0))
    clock[0] += 0.5
    writer.write('/x', 2, float64(2.0))
    assert not writer.flush_if_due()
    clock[0] += 0.6
    writer.write('/x', 3, float64(3.0))  # the chunk is 1.1 s old: written with this one
    writer.write('/x', 4, float64(4.0))
    # No close: the file is what a SIGKILL leaves.
    reader = LogReader(path, allow_truncated=True)
    assert reader.truncated
    assert [m.msg.data for m in reader.messages()] == [1.0, 2.0, 3.0]
    # max_chunk_age 0 disables the timed flush: only a full chunk is written.
    never = LogWriter(tmp_path / 'never.mcap', chunk_size=10 ** 9, max_chunk_age=0.0)
    never.add_channel('/x', 'std_msgs/msg/Float64')
    never.write('/x', 1, float64(1.0))
    clock[0] += 100.0
    never.write('/x', 2, float64(2.0))
    assert LogReader(tmp_path / 'never.mcap', allow_truncated=True).message_count == 0


def _bytes(tmp_path, data, name='bad.mcap'):
    path = tmp_path / name
    path.write_bytes(data)
    return path


def _no_summary(tmp_path):
    path = tmp_path / 'nosummary.mcap'
    with open(path, 'wb') as handle:
        writer = Writer(handle, index_types=IndexType.NONE, repeat_channels=False,
                        repeat_schemas=False, use_statistics=False, use_summary_offsets=False)
        writer.start(profile='ros2')
        writer.finish()
    return path


def _other_profile(tmp_path):
    path = tmp_path / 'profile.mcap'
    with open(path, 'wb') as handle:
        writer = Writer(handle)
        writer.start(profile='ros1')
        writer.finish()
    return path


def _flipped(tmp_path, where):
    path = tmp_path / 'good.mcap'
    make_log(path, count=50)
    data = bytearray(path.read_bytes())
    with open(path, 'rb') as handle:
        summary = make_reader(handle).get_summary()
    if where == 'chunk':
        chunk = summary.chunk_indexes[1]
        at = chunk.chunk_start_offset + chunk.chunk_length - 10
    else:
        at = struct.unpack_from('<Q', data, len(data) - 37 + 9)[0] + 20
    data[at] ^= 0xFF
    return _bytes(tmp_path, bytes(data))


BAD_FILES = [
    ('missing', lambda p: p / 'nope.mcap', LogMissingError, 'no such file'),
    ('directory', lambda p: p, LogMissingError, 'not a regular file'),
    ('empty', lambda p: _bytes(p, b''), LogEmptyError, 'empty'),
    ('text', lambda p: _bytes(p, b'hello, this is not a log\n'), NotMcapError, 'not an MCAP'),
    ('short magic', lambda p: _bytes(p, mcap_io.MAGIC[:5]), LogTruncatedError, 'magic'),
    ('bad first record', lambda p: _bytes(p, mcap_io.MAGIC + b'\x05' + bytes(16)),
     LogCorruptError, 'not a header'),
    ('header cut', lambda p: _bytes(p, mcap_io.MAGIC + b'\x01' + struct.pack('<Q', 99)),
     LogTruncatedError, 'inside the MCAP header'),
    ('other profile', _other_profile, LogProfileError, "'ros1'"),
    ('no summary', _no_summary, LogSummaryError, 'no summary'),
    ('flipped chunk byte', lambda p: _flipped(p, 'chunk'), LogCorruptError, 'corrupt record'),
    ('flipped summary byte', lambda p: _flipped(p, 'summary'), LogSummaryError, 'CRC'),
]


@pytest.mark.parametrize('case, make, error, message', BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_file_is_a_named_error_with_the_path(tmp_path, case, make, error, message):
    path = make(tmp_path)
    with pytest.raises(error, match=message) as info:
        LogReader(path)
    assert str(path) in str(info.value)
    assert isinstance(info.value, mcap_io.LogError) and isinstance(info.value, ValueError)


@pytest.mark.parametrize('keep', [0.35, 0.6, 0.97])
def test_truncated_file_is_an_error_unless_allowed_then_reads_complete_chunks(tmp_path, keep):
    path = tmp_path / 'run.mcap'
    make_log(path, count=300)
    with open(path, 'rb') as handle:
        chunks = make_reader(handle).get_summary().chunk_indexes
    data = path.read_bytes()
    cut = int(len(data) * keep)
    complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
    assert complete, 'the cut should keep at least one chunk'
    last = max(c.message_end_time for c in complete)
    short = _bytes(tmp_path, data[:cut], 'cut.mcap')
    with pytest.raises(LogTruncatedError, match='no MCAP footer'):
        LogReader(short)
    reader = LogReader(short, allow_truncated=True)
    assert reader.truncated and 'truncated' in reader.problem
    with open(path, 'rb') as handle:
        full = [(c.topic, m.log_time, m.data) for _s, c, m in
                make_reader(handle).iter_messages(log_time_order=False)]
    got = [(r.topic, r.log_time_ns, r.data) for r in reader.raw_messages()]
    assert got == [m for m in full if m[1] <= last]
    assert reader.message_count == len(got) <= len(full)
    assert reader.parameters() == {'/controller': {'u_max': [0.3, 0.3], 'horizon': 10}}
