"""
Sample logs for the tests of ``replay`` and its parts (replayer, what-if): states and metrics.

``ament_prefix`` (autouse where imported) points the ament index at the venv, where the
interface packages are installed.
"""

import itertools
import os
import sys

from gradnmpc_ros.logs.mcap_io import LogWriter, QosProfile
import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
START = 1_700_000_000_000_000_000
SPACING = 20_000_000
NAMESPACES = itertools.count()


@pytest.fixture(autouse=True)
def ament_prefix(monkeypatch):
    """Point the ament index at the venv, where the interface packages are installed."""
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    if sys.prefix not in prefixes:
        monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join([sys.prefix] + prefixes))


def own_namespace():
    """Return a namespace of the calling test's own (a test module makes it its ``ns`` fixture)."""
    return f'/rep{next(NAMESPACES)}'


def state_cdr(i, names=('x', 'y', 'theta')):
    """Return the CDR bytes of JointState number ``i``, stamped ``i`` s."""
    header = T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=i, nanosec=0),
                                      frame_id='')
    msg = T['sensor_msgs/msg/JointState'](
        header=header, name=list(names),
        position=np.array([5.0 - 0.01 * i, 1.0, 0.1][:len(names)]),
        velocity=np.zeros(0), effort=np.zeros(0))
    return bytes(STORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))


def float_cdr(value):
    """Return the CDR bytes of a Float64."""
    return bytes(STORE.serialize_cdr(T['std_msgs/msg/Float64'](data=float(value)),
                                     'std_msgs/msg/Float64'))


def make_log(path, ns, count=50, spacing=SPACING, jitter=False):
    """Write ``count`` states and errors on ``ns`` topics, ``spacing`` ns apart (+-15 ms)."""
    rng = np.random.default_rng(0)
    times = START + np.cumsum([0] + [spacing + (int(rng.integers(-15, 16)) * 1_000_000
                                                if jitter else 0) for _ in range(count - 1)])
    with LogWriter(path) as writer:
        writer.add_parameters('/controller', {'model': 'unicycle', 'horizon': 10,
                                              'u_max': [0.3, 0.3], 'ts': 0.01}, START)
        writer.add_channel(f'{ns}/state', 'sensor_msgs/msg/JointState', [QosProfile()])
        writer.add_channel(f'{ns}/controller/predicted_error', 'std_msgs/msg/Float64',
                           [QosProfile(reliability='best_effort', depth=1)])
        writer.add_channel('/clock', 'rosgraph_msgs/msg/Clock', [QosProfile()])
        for i, stamp in enumerate(times.tolist()):
            writer.write(f'{ns}/state', stamp, state_cdr(i))
            writer.write(f'{ns}/controller/predicted_error', stamp + 1000, float_cdr(0.9 ** i))
    return [int(t) for t in times]


def timed(probe, topic, msg_type, qos=10):
    """
    Subscribe and return a list of (publish time [s], message).

    The time is the middleware's source timestamp, taken when the replay wrote the message:
    the spacing the replay made, without the delivery's jitter on a loaded machine (where the
    probe receives some messages in bursts microseconds apart).
    """
    got = []
    probe.node.create_subscription(
        msg_type, topic, lambda m, info: got.append((info['source_timestamp'] * 1e-9, m)),
        qos)
    return got


def whatif_log(path, model='unicycle', count=150, odom=True, spacing=10_000_000):
    """Write a unicycle run: states (and odom) ``spacing`` ns apart, the recorded commands."""
    with LogWriter(path) as writer:
        writer.add_parameters('/controller', {'model': model, 'ts': 0.01, 'horizon': 10,
                                              'u_max': [0.3, 0.3]}, START)
        writer.add_channel('/state', 'sensor_msgs/msg/JointState', [QosProfile()])
        writer.add_channel('/cmd', 'std_msgs/msg/Float64MultiArray', [QosProfile()])
        if odom:
            writer.add_channel('/odom', 'nav_msgs/msg/Odometry', [QosProfile()])
        cmd = bytes(STORE.serialize_cdr(T['std_msgs/msg/Float64MultiArray'](
            layout=T['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0),
            data=np.array([0.1, 0.2])), 'std_msgs/msg/Float64MultiArray'))
        odom_msg = bytes(STORE.serialize_cdr(T['nav_msgs/msg/Odometry'](
            header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
                sec=0, nanosec=0), frame_id='odom'), child_frame_id='base_link',
            pose=T['geometry_msgs/msg/PoseWithCovariance'](
                pose=T['geometry_msgs/msg/Pose'](
                    position=T['geometry_msgs/msg/Point'](x=0.0, y=0.0, z=0.0),
                    orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0,
                                                                  w=1.0)),
                covariance=np.zeros(36)),
            twist=T['geometry_msgs/msg/TwistWithCovariance'](
                twist=T['geometry_msgs/msg/Twist'](
                    linear=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                    angular=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)),
                covariance=np.zeros(36))), 'nav_msgs/msg/Odometry'))
        for i in range(count):
            writer.write('/state', START + i * spacing, state_cdr(i))
            if odom:
                writer.write('/odom', START + i * spacing + 500, odom_msg)
            writer.write('/cmd', START + i * spacing + 1000, cmd)


def log_with_changes(path, count=150, spacing=10_000_000):
    """Write states of a run whose horizon went 10 -> 5 at state 50 and u_max was set at 100."""
    changes = {0: {'horizon': 10, 'u_max': []}, 50: {'horizon': 5, 'u_max': []},
               100: {'horizon': 5, 'u_max': [0.3, 0.3]}}
    with LogWriter(path) as writer:
        # the recorder stores the controller's parameters at its start and as each change
        # lands: here half a tick before the first state the changed controller answered
        for tick, values in changes.items():
            writer.add_parameters('/controller', {'model': 'unicycle', 'ts': 0.01, **values},
                                  START + tick * spacing - (tick > 0) * spacing // 2)
        writer.add_channel('/state', 'sensor_msgs/msg/JointState', [QosProfile()])
        for i in range(count):
            writer.write('/state', START + i * spacing, state_cdr(i))
    return changes
