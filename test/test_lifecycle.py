"""Managed (lifecycle) nodes, driven through their real lifecycle services over DDS."""

import os
import threading

from gradnmpc_ros import closed_loop, get_model, GradientNMPC
from gradnmpc_ros.ros import lifecycle
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
import numpy as np
import pytest
from ros_harness import isolated_environ, NodeProcess
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from test_controller_node import (config, CONTROLLER_ALONE, core_closed_loop, LABELS, overrides,
                                  stamp_s, stop)
from test_experiment import _summary_convergence, run_experiment

U_D = [0.0, 0.0]
#: The transitions rcl_lifecycle offers in each primary state (its state machine).
OFFERED = {
    'unconfigured': {'configure', 'shutdown'},
    'inactive': {'activate', 'cleanup', 'shutdown'},
    'active': {'deactivate', 'shutdown'},
    'finalized': set(),
}


def test_the_states_table_of_the_reference_lists_what_each_state_offers():
    import docs_text
    part = docs_text.PAGES['nodes'].split('## Managed (lifecycle) nodes')[1]
    rows = [line.split('|')[1:-1] for line in part.splitlines() if line.startswith('| ')]
    table = {cells[0].strip(): cells[3].strip() for cells in rows[2:]}
    assert table == {state: ', '.join(sorted(labels)) or 'none'
                     for state, labels in OFFERED.items()}


def change_state(probe, node, label):
    """Ask ``node`` for a transition by label (as `ros2 lifecycle set`); return its success."""
    request = ChangeState.Request(transition=Transition(label=label))
    return probe.call(ChangeState, f'{node}/change_state', request, timeout=60).success


def state_of(probe, node):
    """Return the label of the node's current state (as `ros2 lifecycle get`)."""
    return probe.call(GetState, f'{node}/get_state', GetState.Request()).current_state.label


def offered(probe, node):
    """Return the labels of the transitions the node offers now (`ros2 lifecycle list`)."""
    reply = probe.call(GetAvailableTransitions, f'{node}/get_available_transitions',
                       GetAvailableTransitions.Request())
    return {item.transition.label for item in reply.available_transitions}


def expect_state(probe, node, label):
    """Assert the node is in ``label`` and offers what that state offers."""
    assert state_of(probe, node) == label
    assert offered(probe, node) == OFFERED[label], f'{node} in {label}'


class Feed:
    """Publish one message at about 50 Hz from a thread; count what went out."""

    def __init__(self, probe, topic, msg):
        self.pub = probe.publisher(topic, type(msg))
        self.msg = msg
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.wait(0.02):
            self.pub.publish(self.msg)
            self.sent += 1

    def window(self, probe, count, proc):
        """Wait until ``count`` more messages went out to a matched node (the time to look)."""
        probe.wait_for_subscription(self.pub)
        target = self.sent + count
        probe.wait_for(lambda: self.sent >= target, 30, f'{count} more messages', alive=[proc])

    def close(self):
        """Stop publishing."""
        self._stop.set()
        self._thread.join(2)


@pytest.fixture
def feed(probe):
    """Publish the unicycle state (0, 5, 0) all along the test (a :class:`Feed`)."""
    running = Feed(probe, 'state', JointState(name=LABELS, position=[0.0, 5.0, 0.0]))
    yield running
    running.close()


def moving(commands):
    """Whether some command is not u_d (the controller acts on the state (0, 5, 0))."""
    return any(not np.array_equal(m.data, U_D) for m in commands)


def test_the_flag_is_refused_without_rclpy_lifecycle_in_one_line(monkeypatch, capsys):
    from gradnmpc_ros.controller_node import main
    import builtins
    real = builtins.__import__

    def without_lifecycle(name, *args, **kwargs):
        if name.startswith('rclpy.lifecycle'):
            raise ImportError(name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, '__import__', without_lifecycle)
    assert main(['controller', '--managed']) == 2
    assert capsys.readouterr().err.strip() == f'controller: {lifecycle.MISSING}'


def test_each_transition_of_the_controller_shows_on_its_topics(probe, feed):
    commands = probe.collect('cmd', Float64MultiArray)
    with NodeProcess('controller', args=['--managed'], params=CONTROLLER_ALONE) as ctrl:
        expect_state(probe, '/controller', 'unconfigured')
        assert probe.node.count_publishers('/cmd') == 0, 'unconfigured: no command publisher'
        assert probe.node.count_subscribers('/state') == 0, 'unconfigured: no state reader'

        assert change_state(probe, '/controller', 'configure')
        expect_state(probe, '/controller', 'inactive')
        probe.wait_for_publisher('/cmd')
        feed.window(probe, 25, ctrl)
        assert not commands, 'an inactive controller sent a command'

        assert change_state(probe, '/controller', 'activate')
        expect_state(probe, '/controller', 'active')
        probe.wait_for(lambda: moving(commands), 20, 'commands that act', alive=[ctrl])

        before = len(commands)
        assert change_state(probe, '/controller', 'deactivate')
        expect_state(probe, '/controller', 'inactive')
        feed.window(probe, 25, ctrl)
        last = [list(m.data) for m in commands[before:]]
        assert last and last[-1] == U_D, f'no u_d on deactivate: {last[-3:]}'
        assert last.count(U_D) == 1, f'u_d not once on deactivate: {last}'

        after = len(commands)
        assert change_state(probe, '/controller', 'activate')
        probe.wait_for(lambda: moving(commands[after:]), 20, 'acting again', alive=[ctrl])

        assert change_state(probe, '/controller', 'deactivate')
        assert change_state(probe, '/controller', 'cleanup')
        expect_state(probe, '/controller', 'unconfigured')
        probe.wait_for(lambda: probe.node.count_publishers('/cmd') == 0, 20,
                       'the command publisher gone after cleanup', alive=[ctrl])
        assert not change_state(probe, '/controller', 'activate'), 'activate from unconfigured'

        assert change_state(probe, '/controller', 'configure')
        assert change_state(probe, '/controller', 'shutdown')
        expect_state(probe, '/controller', 'finalized')
        ctrl.assert_alive('finalized')
        text = ctrl.output()
    assert text.count('numba kernels') + text.count('numpy') >= 1
    assert 'disabled: publishing u_d' in text and 'enabled' in text


def test_a_bad_parameter_fails_configure_with_its_reason_until_it_is_set(probe):
    params = {**CONTROLLER_ALONE, 'goal': [1.0, 2.0]}
    with NodeProcess('controller', args=['--managed'], params=params) as ctrl:
        assert not change_state(probe, '/controller', 'configure')
        expect_state(probe, '/controller', 'unconfigured')
        probe.wait_for(lambda: 'configure failed: bad controller parameters: goal:' in
                       ctrl.output(), 20, 'the reason in the log', alive=[ctrl])
        assert probe.node.count_publishers('/cmd') == 0, 'a failed configure left a publisher'
        result = probe.set_parameters('/controller', {'goal': [1.0, 2.0, 0.0]})[0]
        assert result.successful, result.reason
        assert change_state(probe, '/controller', 'configure')
        expect_state(probe, '/controller', 'inactive')
        refused = probe.set_parameters('/controller', {'goal': [1.0, 2.0]})[0]
        assert not refused.successful and 'goal' in refused.reason, 'configured: checked again'
    line = next(line for line in ctrl.output().splitlines() if 'configure failed' in line)
    assert 'Traceback' not in ctrl.output() and 'goal' in line


def test_a_user_model_that_fails_leaves_the_node_up_and_unconfigured(probe, tmp_path):
    (tmp_path / 'lifecycle_models.py').write_text(
        'def failing_factory(ts=0.01):\n    raise RuntimeError("no such robot")\n')
    env = {'PYTHONPATH': os.pathsep.join([str(tmp_path), isolated_environ()['PYTHONPATH']])}
    params = {**CONTROLLER_ALONE, 'model': 'lifecycle_models:failing_factory'}
    with NodeProcess('controller', args=['--managed'], params=params, env=env) as ctrl:
        assert not change_state(probe, '/controller', 'configure')
        expect_state(probe, '/controller', 'unconfigured')
        assert not change_state(probe, '/controller', 'configure'), 'the model still fails'
        ctrl.assert_alive('two failed configures')
        text = ctrl.output()
    assert 'configure failed: model: cannot load' in text and 'no such robot' in text
    assert 'Traceback' not in text


def test_a_managed_lockstep_run_equals_the_core_closed_loop(probe):
    stem, ticks, ts = 'unicycle', 100, 0.01
    states = probe.collect('state', JointState, 1000)
    sim = NodeProcess('sim', args=['--managed'], ros_args=['--params-file', config(stem)]
                      + overrides({'lockstep': True, 'lockstep_timeout': 30.0})).start()
    ctrl = NodeProcess('controller', args=['--managed'], ros_args=['--params-file', config(stem)]
                       + overrides({'tick_on_state': True})).start()
    try:
        for node in ('/sim', '/controller'):
            assert change_state(probe, node, 'configure'), node
        assert change_state(probe, '/sim', 'activate')
        probe.wait_for(lambda: states, 30, 'state 0 of the active simulator', alive=[sim, ctrl])
        assert change_state(probe, '/controller', 'activate')
        probe.wait_for(lambda: states and stamp_s(states[-1]) >= ticks * ts - 1e-9, 60,
                       f'{ticks} lockstep steps', alive=[sim, ctrl])
    finally:
        stop(ctrl, sim)
    reference = core_closed_loop(stem, {}, ticks)
    seen = {}
    for msg in states:
        seen.setdefault(int(round(stamp_s(msg) / ts)), np.asarray(msg.position))
    for k in range(ticks + 1):
        assert np.array_equal(seen[k], reference.states[k]), (
            f'managed lockstep state {k} differs from closed_loop by '
            f'{float(np.max(np.abs(seen[k] - reference.states[k])))}')
    assert np.linalg.norm(reference.states[0] - reference.states[ticks]) > 0.1


def test_the_simulator_steps_only_while_active_and_holds_its_state_when_deactivated(probe):
    states = probe.collect('state', JointState, 1000)
    push = Feed(probe, 'cmd', Float64MultiArray(data=[0.5, 0.0]))
    params = {'model': 'unicycle', 'ts': 0.02, 'x0': [0.0, 0.0, 0.0]}
    try:
        with NodeProcess('sim', args=['--managed'], params=params) as sim:
            expect_state(probe, '/sim', 'unconfigured')
            assert probe.node.count_publishers('/state') == 0, 'unconfigured: no publisher'
            assert change_state(probe, '/sim', 'configure')
            probe.wait_for_publisher('/state')
            push.window(probe, 25, sim)
            assert probe.call(Trigger, '/sim/reset', Trigger.Request()).success
            push.window(probe, 5, sim)
            assert not states, 'an inactive simulator published a state (lifecycle publishers)'

            assert change_state(probe, '/sim', 'activate')
            probe.wait_for(lambda: states and states[-1].position[0] > 0.05, 20,
                           'the simulator stepping with the command', alive=[sim])
            assert change_state(probe, '/sim', 'deactivate')
            push.window(probe, 5, sim)  # what was on its way has arrived
            held = len(states)
            push.window(probe, 25, sim)
            assert len(states) == held, 'a deactivated simulator stepped on'

            x_held = states[-1].position[0]
            assert change_state(probe, '/sim', 'activate')
            probe.wait_for(lambda: len(states) > held + 3, 20, 'stepping again', alive=[sim])
            resumed = states[held].position[0]
            assert x_held < resumed <= x_held + 0.5 * 0.02 + 1e-9, 'not from the held state'
    finally:
        push.close()


def test_a_managed_fleet_has_a_lifecycle_per_node(probe):
    states = {ns: probe.collect(f'/{ns}/state', JointState, 1000) for ns in ('robot1', 'robot2')}
    with NodeProcess('fleet', args=['--robots', '2', '--managed'],
                     params={'model': 'unicycle', 'ts': 0.02}) as fleet:
        for node in ('/robot1/sim', '/robot1/controller', '/robot2/sim', '/robot2/controller'):
            expect_state(probe, node, 'unconfigured')
        for label in ('configure', 'activate'):
            assert change_state(probe, '/robot1/sim', label)
        probe.wait_for(lambda: len(states['robot1']) >= 3, 20, 'robot1 stepping', alive=[fleet])
        expect_state(probe, '/robot2/sim', 'unconfigured')
        assert probe.node.count_publishers('/robot2/state') == 0 and not states['robot2']


def test_experiment_managed_brings_the_nodes_up_and_runs_the_same_lockstep_run(ros_env):
    done = run_experiment([str(config('unicycle')), '--lockstep', '--managed', '--no-record'])
    assert done.returncode == 0, done.stdout + done.stderr
    model = get_model('unicycle')
    reference = closed_loop(model, GradientNMPC(model, 10, initial_sequence='random', seed=0),
                            (0.0, 5.0, 0.0), 50)
    assert _summary_convergence(done.stdout)[0] == reference.converged_tick(1e-2)
