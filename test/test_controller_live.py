"""
Live parameters and ~/reset take effect at the next tick, checked command by command.

The probe plays the lockstep simulator for a controller that ticks on every state: it publishes
state k, waits for the command answering it and steps the model with that command. The same
run offline, with the same setting changed before the same tick, gives the expected commands;
the run without the change shows the change matters.
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from gradnmpc_ros import get_model, GradientNMPC
import numpy as np
import pytest
from ros_harness import NodeProcess
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from test_controller_node import CONTROLLER_ALONE, StatePublisher
from test_node_failures import statuses, wait_controlling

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


def moving(commands, start):
    """Whether a command after index ``start`` is not u_d (zero): the controller acts."""
    return any(np.max(np.abs(m.data)) > 1e-3 for m in list(commands)[start:])


def holding(commands, start):
    """Whether a command after index ``start`` is u_d: the controller holds."""
    return any(np.max(np.abs(m.data)) == 0.0 for m in list(commands)[start:])


def test_state_timeout_set_live_holds_a_stale_state_and_0_lets_it_act_again(probe):
    # One state, published once: it only ages. Without a timeout the controller acts on it
    # long after it is 0.3 s old; state_timeout 0.3 set live holds u_d on it at once, 0 acts.
    commands = probe.collect('cmd', Float64MultiArray, 1000)
    pub = probe.publisher('state', JointState, 10)
    with NodeProcess('controller', params={**CONTROLLER_ALONE, 'state_timeout': 0.0}) as ctrl:
        probe.wait_for_subscription(pub)
        pub.publish(JointState(name=list(MODEL.state_labels), position=[0.0, 5.0, 0.0]))
        old = time.monotonic() + 0.6
        probe.wait_for(lambda: time.monotonic() > old, 5, 'the state to be 0.6 s old')
        count = len(commands)
        probe.wait_for(lambda: moving(commands, count), 10, 'acting on the old state',
                       alive=[ctrl])
        assert not holding(commands, count)
        for timeout, rule in ((0.3, holding), (0.0, moving)):
            result, = probe.set_parameters('/controller', {'state_timeout': timeout})
            assert result.successful, result.reason
            count = len(commands)
            probe.wait_for(lambda: rule(commands, count), 10,
                           f'{rule.__name__} with state_timeout {timeout}', alive=[ctrl])
        # Each verdict is logged after its command went out: wait for the lines too.
        said = ('publishing u_d: state is stale', 'acting again')
        probe.wait_for(lambda: all(line in ctrl.output() for line in said), 10,
                       'the hold and the release to be logged', alive=[ctrl])


def test_divergence_time_set_live_starts_watching_the_state_error(probe):
    # |x - x_d| = exp(r t), three-fold over each second: off (0) nothing is said, however
    # long it grows; divergence_time 1 s set live makes /diagnostics say it diverges.
    diagnostics = probe.collect('/diagnostics', DiagnosticArray)
    feed = StatePublisher(probe)
    feed.publish([0.0, 1.0, 0.0])
    params = {**CONTROLLER_ALONE, 'diagnostics_period': 0.2, 'divergence_time': 0.0}
    rate = math.log(3.0) / 0.75  # quarter means of e^{rt} over 1 s: ratio e^{0.75 r}
    with NodeProcess('controller', params=params) as ctrl:
        wait_controlling(probe, diagnostics, [ctrl])
        start = time.monotonic()

        def grow_until(done, seconds, what):
            deadline = time.monotonic() + seconds
            while not done():
                feed.publish([0.0, math.exp(rate * (time.monotonic() - start)), 0.0])
                ctrl.assert_alive(what)
                assert time.monotonic() < deadline, f'timed out waiting for {what}'
                time.sleep(0.01)

        count = len(statuses(diagnostics))
        grow_until(lambda: time.monotonic() - start > 1.5 and
                   len(statuses(diagnostics)) >= count + 3, 15, '1.5 s of growth')
        assert not any('diverging' in s.message for s in statuses(diagnostics))
        result, = probe.set_parameters('/controller', {'divergence_time': 1.0})
        assert result.successful, result.reason
        count = len(statuses(diagnostics))
        grow_until(lambda: any('diverging' in s.message for s in statuses(diagnostics)[count:]),
                   10, 'a status saying it diverges')
    feed.close()
