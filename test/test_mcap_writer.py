"""Tests of gradnmpc_ros.logs.mcap_io.writer: what it writes reads back with rosbags and mcap."""

import json

from gradnmpc_ros.logs import mcap_io
from gradnmpc_ros.logs.mcap_io import LogExistsError, LogReader, LogWriteError, LogWriter
from gradnmpc_ros.logs.mcap_io import writer as writer_module
from mcap.reader import make_reader
from mcap_samples import ament_prefix, float64, make_log  # noqa: F401 - ament_prefix: autouse
import pytest
from rosbags.highlevel import AnyReader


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
    clock = [100.0]
    monkeypatch.setattr(writer_module.time, 'monotonic', lambda: clock[0])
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
