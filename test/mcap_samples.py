"""
Sample logs for the tests of ``gradnmpc_ros.logs.mcap_io``: CDR payloads and a written log.

Imported by test_mcap_schemas, test_mcap_qos, test_mcap_writer, test_mcap_reader and
test_mcap_recovery; ``ament_prefix`` (autouse where imported) points the ament index at the
venv, where the interface packages are installed.
"""

import os
import sys

from gradnmpc_ros.logs.mcap_io import LogWriter, QosProfile
import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores


STORE = get_typestore(Stores.ROS2_JAZZY)


@pytest.fixture(autouse=True)
def ament_prefix(monkeypatch):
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
