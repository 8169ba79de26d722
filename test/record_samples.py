"""Helpers of the recorder's tests (test_recorder_node, test_sink): namespaces, logs, states."""

import itertools

from gradnmpc_ros.logs import mcap_io
from gradnmpc_ros.logs.mcap_io import LogReader
from sensor_msgs.msg import JointState

NAMESPACES = itertools.count()


def own_namespace():
    """Return a namespace of the calling test's own (a test module makes it its ``ns`` fixture)."""
    return f'/rec{next(NAMESPACES)}'


def message_count(path):
    """Return how many messages the log holds so far (0 if it has no complete chunk yet)."""
    try:
        return LogReader(path, allow_truncated=True).message_count
    except mcap_io.LogError:
        return 0


def state_msg(i):
    """Return JointState number ``i`` (x = i, y = 2i, theta = -i/2), stamped ``i`` s."""
    msg = JointState()
    msg.header.stamp.sec = i
    msg.name = ['x', 'y', 'theta']
    msg.position = [float(i), 2.0 * i, -0.5 * i]
    return msg
