"""
Sample logs for the tests of ``plot`` and its parts (runs, layout, figures): a unicycle-like run.

``ament_prefix`` (autouse where imported) points the ament index at the venv, where the
interface packages are installed; ``two_runs`` is a constrained and an unconstrained log.
"""

import os
import sys

from gradnmpc_ros.logs.mcap_io import LogWriter
import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores


STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
TICK = 10_000_000
START = 1_700_000_000_000_000_000


@pytest.fixture(autouse=True)
def ament_prefix(monkeypatch):
    """Point the ament index at the venv, where the interface packages are installed."""
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    if sys.prefix not in prefixes:
        monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join([sys.prefix] + prefixes))


def cdr(msg, name):
    """Return the CDR bytes of a rosbags message."""
    return bytes(STORE.serialize_cdr(msg, name))


def state_msg(x, stamp_ns=0):
    """Return a JointState (x, y, theta) stamped ``stamp_ns``, as CDR."""
    stamp = T['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    header = T['std_msgs/msg/Header'](stamp=stamp, frame_id='')
    return cdr(T['sensor_msgs/msg/JointState'](
        header=header, name=['x', 'y', 'theta'], position=np.asarray(x, dtype=float),
        velocity=np.zeros(0), effort=np.zeros(0)), 'sensor_msgs/msg/JointState')


def array_msg(values):
    """Return a Float64MultiArray, as CDR."""
    layout = T['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
    return cdr(T['std_msgs/msg/Float64MultiArray'](layout=layout,
                                                   data=np.asarray(values, dtype=float)),
               'std_msgs/msg/Float64MultiArray')


def float_msg(value):
    """Return a Float64, as CDR."""
    return cdr(T['std_msgs/msg/Float64'](data=float(value)), 'std_msgs/msg/Float64')


def run_data(ticks=50, scale=1.0):
    """Return synthetic per-tick arrays of a unicycle run (states, inputs, metrics)."""
    k = np.arange(ticks)
    states = scale * np.stack([5.0 * 0.9 ** k, np.cos(k / 5.0) * 0.9 ** k, 0.95 ** k], axis=1)
    inputs = np.stack([0.3 * np.sin(k / 3.0), -0.2 * np.cos(k / 4.0)], axis=1)
    return {'states': states, 'inputs': inputs, 'predicted_error': 0.8 ** k + 1e-9,
            'state_error': np.linalg.norm(states, axis=1), 'step_size': 0.5 ** (k % 4),
            'sigma_min': 1.0 + 0.01 * k}


def write_run(path, data, u_max=(0.3, 0.3), with_state_error=True, prefix='', lockstep=False,
              gap=None, goal=(), goals=()):
    """
    Write a log with one message per tick on each topic of the run, 10 ms apart.

    ``lockstep``: the states are stamped k * 10 ms but logged 1 ms apart, as a lockstep run
    that goes ten times faster than real time. ``gap=(k0, k1)``: no command for ticks k0..k1-1.
    ``goal``: the controller's goal parameter; ``goals``: messages on the goal topic.
    """
    metrics = ['predicted_error', 'step_size', 'sigma_min'] + \
        (['state_error'] if with_state_error else [])
    with LogWriter(path, chunk_size=4096) as writer:
        writer.add_parameters(f'{prefix}/controller', {'u_max': list(u_max), 'horizon': 10,
                                                       'model': 'unicycle', 'goal': list(goal)},
                              START)
        if goals:
            writer.add_channel(f'{prefix}/goal', 'std_msgs/msg/Float64MultiArray')
        for k, values in enumerate(goals):
            writer.write(f'{prefix}/goal', START + k, array_msg(values))
        writer.add_channel(f'{prefix}/state', 'sensor_msgs/msg/JointState')
        writer.add_channel(f'{prefix}/cmd', 'std_msgs/msg/Float64MultiArray')
        for name in metrics:
            writer.add_channel(f'{prefix}/controller/{name}', 'std_msgs/msg/Float64')
        for k in range(len(data['states'])):
            stamp = START + k * (TICK // 10 if lockstep else TICK)
            writer.write(f'{prefix}/state', stamp,
                         state_msg(data['states'][k], k * TICK if lockstep else 0))
            if gap is None or not gap[0] <= k < gap[1]:
                writer.write(f'{prefix}/cmd', stamp + 1, array_msg(data['inputs'][k]))
            for name in metrics:
                writer.write(f'{prefix}/controller/{name}', stamp + 2, float_msg(data[name][k]))
    return path


def two_run_logs(tmp_path):
    """
    Return a constrained and an unconstrained log and their data.

    A test module makes it its fixture: ``two_runs = pytest.fixture(name='two_runs')(...)``.
    """
    first, second = run_data(), run_data(ticks=40, scale=2.0)
    a = write_run(tmp_path / 'constrained.mcap', first)
    b = write_run(tmp_path / 'free.mcap', second, u_max=(), with_state_error=False)
    return (a, first), (b, second)


def line_of(ax, label):
    """Return the one line of ``ax`` with that label."""
    (line,) = [x for x in ax.lines if x.get_label() == label]
    return line
