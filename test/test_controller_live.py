"""
Live parameters and ~/reset take effect at the next tick, checked command by command.

The probe plays the lockstep simulator for a controller that ticks on every state: it publishes
state k, waits for the command answering it and steps the model with that command. The same
run offline, with the same setting changed before the same tick, gives the expected commands;
the run without the change shows the change matters.
"""

from gradnmpc_ros import get_model, GradientNMPC
import numpy as np
import pytest
from ros_harness import NodeProcess
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

pytestmark = pytest.mark.slow

TS = 0.02
MODEL = get_model('unicycle', ts=TS)
X0 = (0.0, 1.0, 0.0)
TICKS = 6
PARAMS = {'model': 'unicycle', 'ts': TS, 'horizon': 10, 'initial_sequence': 'random',
          'seed': 0, 'tick_on_state': True, 'state_timeout': 0.0}


class Driver:
    """Publish state k stamped k ts, wait for its command, step the model with it."""

    def __init__(self, probe):
        self.probe = probe
        self.pub = probe.publisher('state', JointState, 1000)
        self.commands = probe.collect('cmd', Float64MultiArray, 1000)
        self.x = np.array(X0)
        self.k = 0

    def wait_matched(self, ctrl):
        """Wait until the controller reads our states and we read its commands."""
        self.probe.wait_for_subscription(self.pub)
        self.probe.wait_for(lambda: self.probe.node.count_publishers('cmd') >= 1, 15,
                            'the command publisher', alive=[ctrl])

    def answer(self, ctrl):
        """Run one tick; return the command."""
        count = len(self.commands)
        msg = JointState(name=list(MODEL.state_labels), position=[float(v) for v in self.x])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(self.k * 20_000_000,
                                                                1_000_000_000)
        self.pub.publish(msg)
        self.probe.wait_for(lambda: len(self.commands) > count, 10,
                            f'the command of tick {self.k}', alive=[ctrl])
        u = np.asarray(self.commands[count].data)
        self.x = MODEL.f(self.x, u)
        self.k += 1
        return u


def offline(change=None, at=2, reset=False):
    """Return the commands of the same run offline, ``change`` applied before tick ``at``."""
    ctrl = GradientNMPC(MODEL, 10, initial_sequence='random', seed=0)
    x, commands = np.array(X0), []
    for k in range(TICKS):
        if k == at and reset:
            ctrl = GradientNMPC(MODEL, 10, initial_sequence='random', seed=0)
        elif k == at and change:
            ctrl.configure(**change)
        commands.append(ctrl.step(x))
        x = MODEL.f(x, commands[-1])
    return np.array(commands)


LIVE = [
    # parameter, value, the tick before which it is set (h_min acts on the halvings of tick 0)
    ('h0', 0.3, 2),
    ('h_min', 0.6, 0),
    ('error_tolerance', 1e3, 2),
    ('refinement', 'steepest_descent', 2),
    ('refinement', 'levenberg_marquardt', 2),
    ('horizon', 20, 2),
    ('u_max', [0.1, 0.1], 2),
    ('goal', [1.0, 0.0, 0.0], 2),
]


@pytest.mark.parametrize('name, value, at', LIVE, ids=[f'{n}={v}' for n, v, _ in LIVE])
def test_a_live_parameter_changes_the_very_next_command_as_the_core_says(
        probe, name, value, at):
    expected = offline({name: value}, at)
    unchanged = offline()
    assert np.max(np.abs(expected[at:] - unchanged[at:])) > 1e-4, 'the change does not matter'
    driver = Driver(probe)
    with NodeProcess('controller', params=PARAMS) as ctrl:
        driver.wait_matched(ctrl)
        got = [driver.answer(ctrl) for _ in range(at)]
        result, = probe.set_parameters('/controller', {name: value})
        assert result.successful, result.reason
        got += [driver.answer(ctrl) for _ in range(TICKS - at)]
        assert f'{name} is now' in ctrl.output()
    np.testing.assert_allclose(np.array(got), expected, rtol=0, atol=1e-9)


def test_reset_makes_the_next_command_that_of_a_fresh_controller(probe):
    expected = offline(at=3, reset=True)
    assert np.max(np.abs(expected[3:] - offline()[3:])) > 1e-4
    driver = Driver(probe)
    with NodeProcess('controller', params=PARAMS) as ctrl:
        driver.wait_matched(ctrl)
        got = [driver.answer(ctrl) for _ in range(3)]
        reply = probe.call(Trigger, '/controller/reset', Trigger.Request())
        assert reply.success and 'plan' in reply.message
        got += [driver.answer(ctrl) for _ in range(TICKS - 3)]
    np.testing.assert_allclose(np.array(got), expected, rtol=0, atol=1e-9)
