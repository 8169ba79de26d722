"""Tests of gradnmpc_ros.ros.conversions.serialized: the bytes are the messages; any is read."""

import math

from gradnmpc_ros.ros import conversions as cv
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path
import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

LABELS = ('x', 'y', 'theta')


@pytest.mark.parametrize('frame', ['odom', '', 'map', 'robot1/odom'])
@pytest.mark.parametrize('poses', [0, 1, 2, 11, 2001])
def test_serialized_path_is_the_path_message(poses, frame):
    states = np.random.default_rng(poses).normal(scale=5.0, size=(poses, 3))
    stamp = 12_345_678_901
    path = deserialize_message(cv.serialized_path(states, stamp, 0.01, frame), Path)
    assert path == cv.trajectory_to_path(states, stamp, 0.01, frame)


def test_serialized_path_refuses_what_the_message_refuses():
    with pytest.raises(ValueError, match=r'\(M\+1, 3\)'):
        cv.serialized_path(np.zeros((5, 2)), 0, 0.01)
    with pytest.raises(ValueError, match='>= 0'):
        cv.serialized_path(np.zeros((5, 3)), -1, 0.01)


@pytest.mark.parametrize('labels, frame', [(LABELS, ''), (('a',), 'odom'),
                                           (('x1', 'x2', 'x3', 'x4', 'x5'), 'abc'),
                                           (('q1', 'q2', 'q3', 'q4'), 'robot1/base_link')])
def test_joint_state_writer_is_the_joint_state_message(labels, frame):
    rng = np.random.default_rng(len(labels))
    write = cv.JointStateWriter(labels, frame)
    for stamp in (0, 999_999_999, 12_345_678_901_234):
        x = rng.normal(scale=10.0, size=len(labels))
        assert (deserialize_message(write(x, stamp), JointState)
                == cv.to_joint_state(x, labels, stamp, frame))
    with pytest.raises(ValueError, match='labels'):
        write(np.zeros(len(labels) + 1), 0)
    with pytest.raises(ValueError, match='>= 0'):
        write(np.zeros(len(labels)), -1)


@pytest.mark.parametrize('frames', [('odom', 'base_link'), ('', ''), ('robot1/odom', 'b')])
def test_odometry_writer_is_the_odometry_message(frames):
    rng = np.random.default_rng(3)
    write = cv.OdometryWriter(*frames)
    for _ in range(5):
        x, u = rng.normal(scale=4.0, size=3), rng.normal(size=2)
        assert deserialize_message(write(x, 77_000_000_123, u), Odometry) == cv.to_odometry(
            x, 77_000_000_123, u, *frames)
        assert deserialize_message(write(x, 5), Odometry) == cv.to_odometry(x, 5, None, *frames)
    with pytest.raises(ValueError, match='finite'):
        write([0.0, math.nan, 0.0], 0)


@pytest.mark.parametrize('size', [1, 2, 3, 6])
def test_vector_writer_and_scalars_are_their_messages(size):
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Bool, Float64
    values = np.random.default_rng(size).normal(size=size)
    assert (deserialize_message(cv.VectorWriter(size)(values), Float64MultiArray)
            == cv.to_float64_array(values))
    assert deserialize_message(cv.serialized_float64(values[0]), Float64).data == values[0]
    for flag in (True, False):
        assert deserialize_message(cv.serialized_bool(flag), Bool).data is flag
    ns = 10**10 * size + 7
    assert deserialize_message(cv.serialized_clock(ns), Clock) == cv.clock_message(ns)


def _read(reader, raw):
    stamp, position, msg = reader.read(raw)
    try:
        return stamp, reader.state(position, msg), msg is None
    except ValueError as error:
        return stamp, str(error), msg is None


@pytest.mark.parametrize('labels', [LABELS, ('q1', 'q2', 'q3', 'q4', 'q5', 'q6')])
def test_joint_state_reader_reads_any_layout_as_from_joint_state(labels):
    from rclpy.serialization import serialize_message
    reader = cv.JointStateReader(labels)
    rng = np.random.default_rng(7)
    x = rng.normal(size=len(labels))
    built = cv.to_joint_state(x, labels, 3_000_000_007)
    others = [cv.to_joint_state(x, labels, 5, frame_id='odom'),
              cv.to_joint_state(x[::-1], labels[::-1], 5),        # names in another order
              cv.to_joint_state(x[:-1], labels[:-1], 5),          # one value short
              cv.to_joint_state(np.where(x > 0, np.nan, x), labels, 5),
              JointState(position=list(x))]                       # no names
    others[0].velocity = list(x)
    fast = _read(reader, cv.JointStateWriter(labels)(x, 3_000_000_007))
    assert fast[2] and fast[0] == 3_000_000_007
    np.testing.assert_array_equal(fast[1], cv.from_joint_state(built, labels))
    for msg in others:
        stamp, state, _ = _read(reader, serialize_message(msg))
        assert stamp == cv.stamp_to_ns(msg.header.stamp)
        try:
            expected = cv.from_joint_state(msg, labels)
        except ValueError as error:
            assert state == str(error)
        else:
            np.testing.assert_array_equal(state, expected)
    bad = _read(reader, cv.JointStateWriter(labels)(np.full(len(labels), np.inf), 0))
    assert bad[2] and bad[1] == 'state: non-finite value inf at index 0'


def _vector_or_error(read, *args):
    try:
        return read(*args)
    except ValueError as error:
        return str(error)


@pytest.mark.parametrize('size', [1, 2, 3])
def test_vector_reader_reads_any_layout_as_from_float64_array(size, monkeypatch):
    from rclpy.serialization import serialize_message
    reader = cv.VectorReader(size, 'cmd')
    values = np.random.default_rng(3).normal(size=size)
    grid = cv.to_float64_array(np.tile(values, (2, 1)))      # a 2 x size layout
    messages = [cv.to_float64_array(values), grid, cv.to_float64_array(values[:-1]),
                cv.to_float64_array(np.append(values, 1.0)),
                cv.to_float64_array(np.where(values > 0, np.nan, values))]
    for msg in messages:
        got = _vector_or_error(reader, serialize_message(msg))
        expected = _vector_or_error(cv.from_float64_array, msg, size, 'cmd')
        if isinstance(expected, str):
            assert got == expected
        else:
            np.testing.assert_array_equal(got, expected)
    assert _vector_or_error(reader, b'\x00\x01\x00\x00\x07').startswith(
        'cmd: cannot read the message')
    # The controller's bytes are read in place, without deserializing them.
    monkeypatch.setattr('rclpy.serialization.deserialize_message', None)
    np.testing.assert_array_equal(reader(cv.VectorWriter(size)(values)), values)
    assert _vector_or_error(reader, cv.VectorWriter(size)([math.inf] * size)) == \
        'cmd: non-finite value inf at index 0'
