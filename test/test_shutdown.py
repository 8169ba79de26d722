"""Ctrl-C and SIGTERM stop the busy nodes cleanly: exit 0, no traceback."""

import signal

import pytest
from ros_harness import NodeProcess
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

NODES = {
    # exe: (parameters making it busy, a topic it publishes on every tick, its type)
    'sim': ({'model': 'unicycle', 'ts': 0.001}, 'state', JointState),
    'controller': ({'model': 'unicycle', 'ts': 0.001, 'horizon': 50}, 'cmd', Float64MultiArray),
}


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
@pytest.mark.parametrize('exe', sorted(NODES))
def test_a_signal_mid_run_exits_cleanly(probe, exe, sig):
    params, topic, kind = NODES[exe]
    received = probe.collect(topic, kind)
    with NodeProcess(exe, params=params) as node:
        probe.wait_for(lambda: len(received) >= 50, 20, f'{exe} busy on {topic}', alive=[node])
        code = node.stop(sig)
        output = node.output()
    assert code == 0, output
    assert 'Traceback' not in output and 'RCLError' not in output, output
