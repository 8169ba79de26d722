"""Managed (lifecycle) nodes, driven through their real lifecycle services over DDS."""

import os
import sys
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
        # paused and resumed: the state that came meanwhile is answered on activate, so the
        # loop goes on at once, not after the simulator's lockstep_timeout (30 s here)
        assert change_state(probe, '/controller', 'deactivate')
        assert change_state(probe, '/controller', 'activate')
        resumed = stamp_s(states[-1])
        probe.wait_for(lambda: stamp_s(states[-1]) >= resumed + 20 * ts - 1e-9, 10,
                       'the lockstep loop going on after activate', alive=[sim, ctrl])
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


# -- the lifecycle part alone, in this process: a toy node built in the same pieces ----------

class Toy:
    """A node class in the pieces :func:`lifecycle.managed` wants; ``fail`` names one to break."""

    def __init__(self, fail=None, **kwargs):
        super().__init__('toy', **kwargs)
        self.fail, self.said = fail, []
        self._declare()
        self._bring_up()

    def _declare(self):
        self.declare_parameter('rate', 10.0)

    def _bring_up(self):
        raise AssertionError('a managed toy is not brought up at start')

    def _step(self, piece):
        if self.fail == piece:
            raise (ValueError if piece == 'configure' else RuntimeError)(f'{piece} broke')
        self.said.append(piece)

    def _configure(self):
        self.pub = self.create_publisher(Float64MultiArray, 'toy_out', 10)
        self.create_subscription(JointState, 'toy_in', lambda msg: None, 10)
        self._step('configure')

    def _activate(self):
        self.create_timer(1.0, lambda: None)
        self._step('activate')

    def _deactivate(self):
        self.pub.publish(Float64MultiArray(data=[0.0]))
        self._step('deactivate')

    def _release(self):
        self.said.append('release')


@pytest.fixture
def toy(ros_env):
    """Make a managed toy node (destroyed after the test)."""
    from rclpy.node import Node
    made = []

    def make(**kwargs):
        made.append(lifecycle.managed(type('ToyNode', (Toy, Node), {}))(**kwargs))
        return made[-1]
    yield make
    for node in made:
        node.destroy_node()


def test_each_transition_runs_its_piece_and_frees_what_the_piece_made(toy):
    from rclpy.lifecycle import TransitionCallbackReturn as Return
    from rclpy.lifecycle.publisher import LifecyclePublisher
    node = toy()
    kept = {len(list(node.publishers)), len(list(node.subscriptions)), len(list(node.timers))}
    assert node.trigger_configure() == Return.SUCCESS
    assert isinstance(node.pub, LifecyclePublisher) and not node.pub.is_activated
    assert node.trigger_activate() == Return.SUCCESS and node.pub.is_activated
    late = node.create_publisher(Float64MultiArray, 'toy_late', 10)  # made at its first use
    assert late.is_activated, 'a publisher made while active sends at once'
    timers = len(list(node.timers))
    assert node.trigger_deactivate() == Return.SUCCESS
    assert len(list(node.timers)) == timers - 1 and not node.pub.is_activated
    assert late in list(node.publishers) and not late.is_activated, 'kept, silent'
    assert node.trigger_cleanup() == Return.SUCCESS
    assert {len(list(node.publishers)), len(list(node.subscriptions)),
            len(list(node.timers))} == kept
    assert node.said == ['configure', 'activate', 'deactivate', 'release']


def test_a_configure_that_fails_is_failure_and_a_broken_activate_goes_to_error_processing(toy):
    from rclpy.lifecycle import TransitionCallbackReturn as Return
    node = toy(fail='configure')
    assert node.trigger_configure() == Return.FAILURE
    assert node._state_machine.current_state[1] == 'unconfigured'
    assert not any(p.topic_name == '/toy_out' for p in node.publishers), 'left behind'
    node = toy(fail='activate')
    assert node.trigger_configure() == Return.SUCCESS
    assert node.trigger_activate() == Return.ERROR
    assert node._state_machine.current_state[1] == 'unconfigured', 'error processing'
    assert not any(p.topic_name == '/toy_out' for p in node.publishers)
    assert node.said[-1] == 'release'


def test_shutdown_from_active_says_the_last_word_first(toy):
    node = toy()
    node.trigger_configure()
    node.trigger_activate()
    node.trigger_shutdown()
    assert node._state_machine.current_state[1] == 'finalized'
    assert node.said == ['configure', 'activate', 'deactivate', 'release']


def test_a_tick_that_fails_leaves_a_managed_controller_active_and_holding_u_d(probe, feed,
                                                                              tmp_path):
    (tmp_path / 'lifecycle_flaky.py').write_text(
        'import os\n\nfrom gradnmpc_ros import get_model\n\n\n'
        'class Flaky:\n'
        '    def __init__(self, ts):\n'
        '        self.inner = get_model("unicycle", ts=ts)\n'
        '        self.state_dim, self.input_dim, self.ts = 3, 2, ts\n'
        '        self.state_labels = self.inner.state_labels\n\n'
        '    def f(self, x, u):\n'
        '        return self.inner.f(x, u)\n\n'
        '    def jacobians(self, x, u):\n'
        '        if os.path.exists(os.environ["LIFECYCLE_TRIGGER"]):\n'
        '            raise RuntimeError("no jacobians today")\n'
        '        return self.inner.jacobians(x, u)\n\n\n'
        'def flaky(ts=0.01):\n'
        '    return Flaky(ts)\n')
    trigger = tmp_path / 'trigger'
    env = {'PYTHONPATH': os.pathsep.join([str(tmp_path), isolated_environ()['PYTHONPATH']]),
           'LIFECYCLE_TRIGGER': str(trigger)}
    commands = probe.collect('cmd', Float64MultiArray)
    params = {**CONTROLLER_ALONE, 'model': 'lifecycle_flaky:flaky', 'u_max': []}
    with NodeProcess('controller', args=['--managed'], params=params, env=env) as ctrl:
        for label in ('configure', 'activate'):
            assert change_state(probe, '/controller', label), ctrl.output()
        probe.wait_for(lambda: moving(commands), 20, 'commands that act', alive=[ctrl])
        trigger.write_text('now')
        probe.wait_for(lambda: 'no jacobians today' in ctrl.output(), 20, 'the failed tick',
                       alive=[ctrl])
        feed.window(probe, 5, ctrl)  # the commands of the last good ticks have come
        failing = len(commands)
        feed.window(probe, 25, ctrl)
        expect_state(probe, '/controller', 'active')
        held = [list(m.data) for m in commands[failing:]]
        assert held and all(u == U_D for u in held), held[:3]
        text = ctrl.output()
    assert 'the controller step failed' in text and 'Traceback' not in text


class StandInBond:
    """ROS' bondpy.bondpy.Bond as far as a node uses it (no wheel of it here): what it was told."""

    made = []

    def __init__(self, topic, bond_id, node):
        self.topic, self.id, self.node, self.events = topic, bond_id, node, []
        self.pub = node.create_publisher(Float64MultiArray, topic, 1)  # bond/Status in ROS
        self.heartbeat_period = self.heartbeat_timeout = None
        self.made.append(self)

    def start(self):
        self.sub = self.node.create_subscription(Float64MultiArray, self.topic, print, 1)
        self.events.append(('start', self.heartbeat_period, self.heartbeat_timeout))

    def shutdown(self):
        self.events.append('shutdown')


def test_an_active_node_holds_the_bond_nav2s_manager_watches_where_bondpy_is(toy, monkeypatch):
    import types
    from rclpy.lifecycle.publisher import LifecyclePublisher
    assert lifecycle.bond_class() is None, 'no ROS bondpy in this venv'
    StandInBond.made.clear()
    monkeypatch.setitem(sys.modules, 'bond', types.ModuleType('bond'))
    monkeypatch.setitem(sys.modules, 'bond.msg', types.ModuleType('bond.msg'))
    monkeypatch.setitem(sys.modules, 'bondpy', types.ModuleType('bondpy'))
    monkeypatch.setitem(sys.modules, 'bondpy.bondpy',
                        types.SimpleNamespace(Bond=StandInBond))
    node = toy()
    node.trigger_configure()
    assert not StandInBond.made, 'a bond before activate'
    node.trigger_activate()
    bond, = StandInBond.made
    assert (bond.topic, bond.id) == ('bond', 'toy')
    assert bond.events == [('start', lifecycle.BOND_PERIOD, lifecycle.BOND_TIMEOUT)]
    assert not isinstance(bond.pub, LifecyclePublisher), 'the heartbeat is no node output'
    node.trigger_deactivate()
    assert bond.events[-1] == 'shutdown' and bond.pub not in list(node.publishers)
    assert bond.sub not in list(node.subscriptions)
    node.trigger_activate()
    assert len(StandInBond.made) == 2, 'a new bond on each activate'
    node.trigger_shutdown()
    assert StandInBond.made[1].events[-1] == 'shutdown'
