"""Ctrl-C and SIGTERM stop the busy nodes cleanly: exit 0, no traceback."""

import signal
import sys
import time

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
        probe.wait_for(lambda: len(received) >= 50, 60, f'{exe} busy on {topic}', alive=[node])
        code = node.stop(sig)
        output = node.output()
    assert code == 0, output
    assert 'Traceback' not in output and 'RCLError' not in output, output


# A node whose timer sends itself SIGINT from inside a finalizer, as the garbage collector may
# run one at any moment: a KeyboardInterrupt raised there is printed as "Exception ignored in
# ... __del__" and swallowed, and the node would tick on forever.
SIGNAL_IN_FINALIZER = """
import os, signal, sys, time
from gradnmpc_ros.ros.spin import run_node
from rclpy.node import Node

class Garbage:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # the Python-level handler runs here, inside the finalizer
        print('finalizer finished', flush=True)

class Victim(Node):
    def __init__(self):
        super().__init__('victim')
        self.create_timer(0.05, self.tick)
        self.ticks = 0

    def tick(self):
        self.ticks += 1
        if self.ticks == 3:
            print('signalling', flush=True)
            Garbage()
        print(f'tick {self.ticks} finished', flush=True)

sys.exit(run_node(Victim, name='victim'))
"""


def test_a_signal_that_lands_in_a_finalizer_still_stops_the_node(ros_env):
    with NodeProcess([sys.executable, '-c', SIGNAL_IN_FINALIZER]) as node:
        deadline = time.monotonic() + 60
        while 'signalling' not in node.output() and time.monotonic() < deadline:
            node.assert_alive('the signal')
            time.sleep(0.01)
        # A node that swallowed the signal ticks on forever: wait() fails it at its deadline.
        code = node.wait(60)
    output = node.output()
    assert code == 0, f'exit {code}:\n{output}'
    # the signal interrupted nothing: the finalizer and the tick ran to their end
    assert 'finalizer finished' in output and 'tick 3 finished' in output, output
    assert 'Exception ignored' not in output and 'tick 10 ' not in output, output
