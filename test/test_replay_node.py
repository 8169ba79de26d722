"""Tests of gradnmpc_ros.logs.replay_node: the command line, bad and cut-off logs."""

import re

from gradnmpc_ros.logs.mcap_io import LogReader, LogWriter, MAGIC
from mcap.reader import make_reader
import pytest
from replay_samples import ament_prefix, SPACING, START, state_cdr  # noqa: F401 - autouse
from ros_harness import NodeProcess
from sensor_msgs.msg import JointState


def _file(tmp_path, data):
    path = tmp_path / 'given.mcap'
    path.write_bytes(data)
    return path


def _full_log(tmp_path):
    """Write 100 states in small chunks; return the path."""
    source = tmp_path / 'full.mcap'
    with LogWriter(source, chunk_size=1024) as writer:
        writer.add_channel('/state', 'sensor_msgs/msg/JointState')
        for i in range(100):
            writer.write('/state', START + i * SPACING, state_cdr(i))
    return source


def _cut(tmp_path):
    data = _full_log(tmp_path).read_bytes()
    return _file(tmp_path, data[:len(data) // 2])


def _corrupt(tmp_path):
    source = _full_log(tmp_path)
    data = bytearray(source.read_bytes())
    with open(source, 'rb') as handle:
        chunk = make_reader(handle).get_summary().chunk_indexes[2]
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0x55
    return _file(tmp_path, bytes(data))


BAD = [
    ('missing', lambda p: p / 'missing.mcap', 'no such file'),
    ('empty', lambda p: _file(p, b''), 'empty'),
    ('not mcap', lambda p: _file(p, b'#!/bin/sh\necho hi\n'), 'not an MCAP'),
    ('magic only', lambda p: _file(p, MAGIC), 'header'),
    ('truncated', _cut, 'no MCAP footer.*--allow-truncated'),
    ('corrupt', _corrupt, 'corrupt record'),
]


@pytest.mark.parametrize('case, make, message', BAD, ids=[b[0] for b in BAD])
def test_bad_log_is_one_error_line_and_exit_2(ros_env, tmp_path, case, make, message):
    path = make(tmp_path)
    with NodeProcess('replay', args=[path]) as rep:
        assert rep.wait(30) == 2
    lines = [line for line in rep.output().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith('replay: error: '), lines
    assert str(path) in lines[0] and re.search(message, lines[0]), lines[0]


def test_truncated_log_replays_its_complete_chunks_when_allowed(probe, tmp_path):
    path = _cut(tmp_path)
    expected = LogReader(path, allow_truncated=True).message_count
    assert 0 < expected < 100
    states = probe.collect('/state', JointState)
    # Looping, so that a first pass whose start the subscriber's side of the DDS match missed
    # is completed by the next one: every readable state arrives, and no other.
    with NodeProcess('replay', args=[path, '--allow-truncated', '--rate', 4, '--loop',
                                     '--wait-for-subscribers', 20]) as rep:
        probe.wait_for(lambda: len({m.header.stamp.sec for m in list(states)}) >= expected,
                       30, 'the readable states', alive=[rep])
        assert rep.stop() == 0
    assert {m.header.stamp.sec for m in states} == set(range(expected))
    assert 'warning' in rep.output() and 'truncated' in rep.output()


def test_help_and_bad_options_exit_cleanly(ros_env, tmp_path):
    with NodeProcess('replay', args=['--help']) as rep:
        assert rep.wait(30) == 0
    assert '--what-if' in rep.output() and '--rate' in rep.output()
    with NodeProcess('replay', args=[tmp_path / 'x.mcap', '--rate', 0]) as rep:
        assert rep.wait(30) == 2
    assert '--rate must be > 0' in rep.output() and 'Traceback' not in rep.output()
