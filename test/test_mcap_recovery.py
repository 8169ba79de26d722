"""Tests of gradnmpc_ros.logs.mcap_io.recovery: a bad file is a named error, a cut one reads."""

import struct

from gradnmpc_ros.logs import mcap_io
from gradnmpc_ros.logs.mcap_io import (
    LogCorruptError, LogEmptyError, LogMissingError, LogProfileError, LogReader, LogSummaryError,
    LogTruncatedError, NotMcapError)
from mcap.reader import make_reader
from mcap.writer import IndexType, Writer
from mcap_samples import ament_prefix, make_log  # noqa: F401 - ament_prefix: autouse
import pytest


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
