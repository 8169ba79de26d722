"""Tests of the controller node: its safety rules, and closed loops with the simulator over DDS."""

import math
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from gradnmpc_ros import closed_loop, get_model, GradientNMPC
from gradnmpc_ros.controller_node import unwrap_angle
from gradnmpc_ros.experiment import Config
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from ros_harness import NodeProcess, package_prefix
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

UNICYCLE = get_model('unicycle')
LABELS = list(UNICYCLE.state_labels)
STATES_QOS = 1000


def config(name):
    """Return the installed params file of a shipped config."""
    path = package_prefix() / 'share' / 'gradnmpc_ros' / 'config' / f'{name}.yaml'
    assert path.is_file(), f'{path} is not installed (run scripts/bootstrap)'
    return path


def stamp_s(msg):
    """Header stamp of a message in seconds."""
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def error_of(msg, goal):
    """|x - goal| of a JointState."""
    return float(np.linalg.norm(np.asarray(msg.position) - np.asarray(goal)))


def overrides(values):
    """``-p name:=value`` arguments (placed after ``--params-file``: the later one wins)."""
    def text(value):
        if isinstance(value, bool):
            return 'true' if value else 'false'
        if isinstance(value, (list, tuple)):
            return '[' + ', '.join(text(v) for v in value) + ']'
        return str(value)
    args = []
    for name, value in values.items():
        args += ['-p', f'{name}:={text(value)}']
    return args


def start_lockstep(probe, stem, sim_params=None, ctrl_params=None, namespace=None, states=None):
    """Start sim (lockstep) then controller (tick_on_state) from a config; return both."""
    prefix = '' if namespace is None else namespace.rstrip('/') + '/'
    states = probe.collect(prefix + 'state', JointState, STATES_QOS) if states is None else states
    sim = NodeProcess('sim', namespace=namespace, ros_args=['--params-file', config(stem)]
                      + overrides({'lockstep': True, **(sim_params or {})})).start()
    probe.wait_for(lambda: len(states) > 0, 30, 'state 0 of the simulator', alive=[sim])
    ctrl = NodeProcess('controller', namespace=namespace,
                       ros_args=['--params-file', config(stem)]
                       + overrides({'tick_on_state': True, **(ctrl_params or {})})).start()
    return sim, ctrl, states


def stop(*procs):
    """Stop processes and print their output (pytest shows it for a failing test)."""
    for proc in procs:
        proc.__exit__(None, None, None)


def test_odometry_yaw_is_unwrapped_across_pi():
    assert unwrap_angle(-3.1, None) == -3.1
    assert unwrap_angle(-3.1, 3.1) == pytest.approx(2 * math.pi - 3.1)
    assert unwrap_angle(3.1, -3.1 + 2 * math.pi * 3) == pytest.approx(3.1 + 2 * math.pi * 2)


@pytest.mark.parametrize('raw', [b'\x00\x01\x00\x00' + b'\xff' * 9, b'', b'not cdr'])
def test_bytes_that_are_no_state_are_named_once_and_hold_u_d(ros_env, raw):
    from gradnmpc_ros.controller_node import ControllerNode
    node = ControllerNode(cli_args=['--ros-args', '-p', 'state_timeout:=0.0'],
                          start_parameter_services=False)
    try:
        node._on_state(raw)  # what the raw subscription hands over
        state, reason = node._supervisor.watchdog.decide(0.0)
    finally:
        node.destroy_node()
    assert state is None and reason.startswith('dropped a malformed state: state: cannot read '
                                               'the message ('), reason
    assert reason.count('cannot read') == 1, reason


def test_the_diff_drive_input_sees_a_continuous_heading_as_odometry_wraps_at_pi(probe):
    # The probe plays a robot turning through +-pi twice (theta 2.9 .. 9.8 rad): its odometry
    # yaw jumps by -2 pi twice, the heading the controller plans from must not. Every twist
    # answering odometry k is the core's command for the unwound state (x, y, theta_k).
    ts = 0.02
    model = get_model('unicycle', ts=ts)
    headings = 2.9 + 0.3 * np.arange(24)
    odom = probe.publisher('odom', Odometry, 1000)
    twists = probe.collect('cmd_vel', TwistStamped, 1000)
    params = {'model': 'unicycle', 'ts': ts, 'horizon': 10, 'initial_sequence': 'random',
              'seed': 0, 'tick_on_state': True, 'state_timeout': 0.0, 'interface': 'diff_drive'}
    with NodeProcess('controller', params=params) as ctrl:
        probe.wait_for_subscription(odom)
        probe.wait_for(lambda: probe.node.count_publishers('cmd_vel') >= 1, 15,
                       'the twist publisher', alive=[ctrl])
        for k, theta in enumerate(headings):
            msg = Odometry()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 20_000_000, 10**9)
            msg.pose.pose.position.x, msg.pose.pose.position.y = 0.5, 1.0
            msg.pose.pose.orientation.z = math.sin(theta / 2)
            msg.pose.pose.orientation.w = math.cos(theta / 2)
            odom.publish(msg)
            probe.wait_for(lambda: len(twists) > k, 10, f'the twist answering odometry {k}',
                           alive=[ctrl])
    got = np.array([[t.twist.linear.x, t.twist.angular.z] for t in twists])

    def commands(thetas):
        core = GradientNMPC(model, 10, initial_sequence='random', seed=0)
        return np.array([core.step((0.5, 1.0, theta)) for theta in thetas])

    wrapped = np.arctan2(np.sin(headings), np.cos(headings))
    assert np.sum(np.abs(np.diff(wrapped)) > math.pi) == 2        # the odometry jumps twice
    assert np.max(np.abs(commands(wrapped) - commands(headings))) > 1e-3
    np.testing.assert_allclose(got, commands(headings), rtol=0, atol=1e-9)


# -- closed loops with the simulator ------------------------------------------------------------

CONVERGENCE = [
    # config, model, tolerance on |x - x_d|, simulated seconds allowed to get there: the README's
    # convergence table (tick x ts to 1e-3: 0.13, 0.13, 0.14, 0.26, 0.19 s) and its lockstep
    # column for grimm_disturbed (0.09 s to 0.1), plus two ticks
    ('unicycle', 'unicycle', 1e-3, 0.15),
    ('double_chain', 'double_chain', 1e-3, 0.15),
    ('satellite', 'satellite', 1e-3, 0.16),
    ('satellite_constrained', 'satellite', 1e-3, 0.28),
    ('grimm', 'grimm', 1e-3, 0.21),
    ('grimm_disturbed', 'grimm', 0.1, 0.11),
]


@pytest.mark.parametrize('stem, model, tolerance, limit', CONVERGENCE)
def test_every_paper_example_closes_the_loop_and_converges_in_lockstep(
        probe, stem, model, tolerance, limit):
    goal = get_model(model).default_goal
    settle = 0.5
    sim, ctrl, states = start_lockstep(probe, stem)
    try:
        def settled():
            last = stamp_s(states[-1])
            recent = [m for m in states[-200:] if stamp_s(m) >= last - settle]
            return last >= settle and all(error_of(m, goal) < tolerance for m in recent)

        probe.wait_for(settled, 60, f'{stem}: |x - x_d| < {tolerance} for {settle} s',
                       alive=[sim, ctrl])
    finally:
        stop(ctrl, sim)
    errors = [(stamp_s(m), error_of(m, goal)) for m in states]
    received = {int(round(t / 0.01)) for t, _ in errors}
    missing = sorted(set(range(int(round(limit / 0.01)) + 1)) - received)
    assert not missing, f'{stem}: states {missing} never arrived'
    entered = max(t for t, e in errors if e >= tolerance)   # state 0 is far from x_d
    assert entered <= limit, f'{stem}: last above tolerance at t = {entered} s'


# config -> (controller overrides, ticks compared): every shipped config, far enough to cover the
# informative start (the unconstrained examples converge by tick 20; all states count alike)
LOCKSTEP_RUNS = {
    'unicycle': ({'seed': 7}, 300), 'unicycle_constrained': ({}, 150),
    'double_chain': ({}, 150), 'double_chain_constrained': ({}, 150),
    'satellite': ({}, 150), 'satellite_constrained': ({}, 150),
    'grimm': ({}, 150), 'grimm_disturbed': ({}, 150),
}


def core_controller(cfg, ctrl_params):
    """Return the GradientNMPC of a config's controller section (with overrides)."""
    ctrl = {**cfg.controller, **ctrl_params}
    model = get_model(ctrl['model'], ts=ctrl['ts'])
    return GradientNMPC(
        model, ctrl['horizon'], u_max=ctrl['u_max'] or None, goal=ctrl['goal'] or None,
        h0=ctrl['h0'], h_min=ctrl['h_min'], refinement=ctrl['refinement'],
        initial_sequence=ctrl['initial_sequence'], seed=ctrl['seed'],
        error_tolerance=ctrl['error_tolerance'], reseed=ctrl['reseed'],
        reseed_threshold=ctrl['reseed_threshold'], reseed_candidates=ctrl['reseed_candidates'])


def core_closed_loop(stem, ctrl_params, ticks):
    """Run the offline core on a config's settings: what a lockstep run must equal."""
    cfg = Config(config(stem))
    controller = core_controller(cfg, ctrl_params)
    return closed_loop(controller.model, controller, cfg.sim['x0'], ticks,
                       process_noise=cfg.sim['process_noise'], seed=cfg.sim['seed'])


def test_every_shipped_config_is_checked_in_lockstep():
    shipped = {p.stem for p in config('unicycle').parent.glob('*.yaml')}
    assert shipped == set(LOCKSTEP_RUNS)


@pytest.mark.parametrize('stem', sorted(LOCKSTEP_RUNS))
def test_lockstep_reproduces_the_core_closed_loop_bit_for_bit(probe, stem):
    ctrl_params, ticks = LOCKSTEP_RUNS[stem]
    ts = 0.01
    sim, ctrl, states = start_lockstep(probe, stem, ctrl_params=ctrl_params,
                                       sim_params={'lockstep_timeout': 30.0})
    try:
        probe.wait_for(lambda: states and stamp_s(states[-1]) >= ticks * ts - 1e-9, 60,
                       f'{ticks} lockstep steps', alive=[sim, ctrl])
    finally:
        stop(ctrl, sim)
    reference = core_closed_loop(stem, ctrl_params, ticks)
    seen = {}
    for msg in states:
        k = int(round(stamp_s(msg) / ts))
        if k <= ticks:
            seen.setdefault(k, np.asarray(msg.position))
    missing = sorted(set(range(ticks + 1)) - set(seen))
    assert not missing, f'states {missing[:10]}... of 0..{ticks} never arrived'
    for k in range(ticks + 1):
        # the same Plant and GradientNMPC code on the same numbers: equal bit for bit
        assert np.array_equal(seen[k], reference.states[k]), (
            f'{stem}: lockstep state {k} differs from closed_loop by '
            f'{float(np.max(np.abs(seen[k] - reference.states[k])))}: '
            f'{seen[k].tolist()} vs {reference.states[k].tolist()}')
    # the comparison covers the informative part: the state moved a lot within it
    assert np.linalg.norm(reference.states[0] - reference.states[ticks]) > 0.1


@pytest.mark.parametrize('stamped', [True, False])
def test_the_diff_drive_interface_drives_the_unicycle_home(probe, stamped):
    params = {'interface': 'diff_drive', 'stamped_cmd_vel': stamped}
    twists = probe.collect('cmd_vel', TwistStamped if stamped else Twist)
    commands = probe.collect('cmd', Float64MultiArray)
    sim, ctrl, states = start_lockstep(probe, 'unicycle', ctrl_params=params,
                                       sim_params={'stamped_cmd_vel': stamped})

    def home():
        # odom reports the yaw modulo 2 pi, and the unconstrained unicycle turns by more than
        # pi per tick at first, so it parks at a heading that is 0 modulo 2 pi
        x, y, theta = states[-1].position
        return math.hypot(x, y) + abs(math.remainder(theta, 2 * math.pi)) < 1e-6

    try:
        probe.wait_for(home, 60, 'the unicycle parked through odom/cmd_vel', alive=[sim, ctrl])
        probe.wait_for(lambda: len(twists) >= 10, 10, 'cmd_vel messages', alive=[sim, ctrl])
    finally:
        stop(ctrl, sim)
    assert not commands, 'diff_drive must publish cmd_vel only'


def test_two_robots_in_namespaces_run_side_by_side_without_crosstalk(probe):
    goal2 = [1.0, -1.0, 0.0]
    diagnostics = probe.collect('/diagnostics', DiagnosticArray)
    s1, c1, states1 = start_lockstep(probe, 'unicycle', namespace='/robot1')
    s2, c2, states2 = start_lockstep(probe, 'unicycle', namespace='/robot2',
                                     ctrl_params={'goal': goal2})
    procs = [s1, c1, s2, c2]
    try:
        probe.wait_for(lambda: error_of(states1[-1], [0, 0, 0]) < 1e-6
                       and error_of(states2[-1], goal2) < 1e-6, 60,
                       'both robots at their own goals', alive=procs)
        for ns in ('/robot1', '/robot2'):
            probe.wait_for(lambda: (probe.node.count_publishers(ns + '/state'),
                                    probe.node.count_publishers(ns + '/cmd')) == (1, 1), 10,
                           f'one sim and one controller publishing in {ns}')
        probe.wait_for(lambda: {s.name.split(':')[0] for a in diagnostics for s in a.status}
                       >= {'/robot1/controller', '/robot2/controller'}, 10,
                       'diagnostics of both controllers')
    finally:
        stop(*procs)


# -- the controller alone: parameters, goals, safety over DDS ---------------------------------

class StatePublisher:
    """Publish a JointState (or any message) at about 50 Hz from a thread until stopped."""

    def __init__(self, probe, topic='state'):
        self.pub = probe.publisher(topic, JointState)
        self.msg = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def publish(self, position, names=LABELS):
        """Publish this state from now on (None: publish nothing)."""
        if position is None:
            self.msg = None
            return
        msg = JointState(name=list(names), position=[float(v) for v in position])
        self.msg = msg

    def _run(self):
        while not self._stop.is_set():
            msg = self.msg
            if msg is not None:
                self.pub.publish(msg)
            time.sleep(0.02)

    def close(self):
        """Stop publishing."""
        self._stop.set()
        self._thread.join(2)


def commands_after(commands, probe, seconds=0.4):
    """Wait ``seconds`` for the change to take effect, then return the next ~0.3 s of commands."""
    time.sleep(seconds)
    start = len(commands)
    probe.wait_for(lambda: len(commands) >= start + 10, 10, 'ten more commands')
    time.sleep(0.1)
    return [np.asarray(m.data) for m in list(commands)[start:]]


CONTROLLER_ALONE = {'model': 'unicycle', 'ts': 0.02, 'horizon': 10, 'state_timeout': 0.3,
                    'initial_sequence': 'random', 'u_max': [0.3, 0.3]}


def test_stale_nan_and_wrong_sized_states_give_zero_commands_then_recovery(probe):
    commands = probe.collect('cmd', Float64MultiArray)
    feed = StatePublisher(probe)
    with NodeProcess('controller', params=CONTROLLER_ALONE) as ctrl:
        probe.wait_for_subscription(feed.pub)
        probe.wait_for(lambda: len(commands) >= 5, 15, 'commands', alive=[ctrl])

        def all_zero(cmds):
            return all(np.array_equal(u, [0.0, 0.0]) for u in cmds)

        def moving(cmds):
            return max(np.max(np.abs(u)) for u in cmds) > 1e-3

        assert all_zero(commands_after(commands, probe, 0.0)), 'no state yet must give u_d'
        phases = [
            ('good', [0.0, 5.0, 0.0], moving),
            ('nan', [math.nan, 5.0, 0.0], all_zero),
            ('good again', [0.0, 5.0, 0.0], moving),
            ('wrong size', [0.0, 5.0], all_zero),
            ('good again', [0.0, 5.0, 0.0], moving),
            ('stale', None, all_zero),
            ('good again', [0.0, 5.0, 0.0], moving),
        ]
        for name, state, rule in phases:
            if name == 'wrong size':
                feed.publish(state, names=LABELS[:2])
            else:
                feed.publish(state)
            cmds = commands_after(commands, probe)
            assert rule(cmds), f'{name}: commands {cmds[:3]}...'
            ctrl.assert_alive(name)
        feed.close()
        text = ctrl.output()
    for words in ('no state received yet', 'non-finite', 'expected 3 positions', 'stale',
                  'acting again'):
        assert words in text, f'the controller did not say {words!r}'


def test_enable_and_reset_services(probe):
    commands = probe.collect('cmd', Float64MultiArray)
    feed = StatePublisher(probe)
    feed.publish([0.0, 5.0, 0.0])
    with NodeProcess('controller', params=CONTROLLER_ALONE) as ctrl:
        probe.wait_for(lambda: len(commands) >= 5, 15, 'commands', alive=[ctrl])
        reply = probe.call(SetBool, '/controller/enable', SetBool.Request(data=False))
        assert reply.success
        assert all(np.array_equal(u, [0.0, 0.0]) for u in commands_after(commands, probe))
        probe.call(SetBool, '/controller/enable', SetBool.Request(data=True))
        assert max(np.max(np.abs(u)) for u in commands_after(commands, probe)) > 1e-3
        reply = probe.call(Trigger, '/controller/reset', Trigger.Request())
        assert reply.success and 'plan' in reply.message
        assert commands_after(commands, probe)
    feed.close()


def test_parameters_set_through_the_service_change_behaviour_and_bad_ones_are_refused(probe):
    commands = probe.collect('cmd', Float64MultiArray)
    predicted = probe.collect('/controller/predicted_states', Float64MultiArray)
    feed = StatePublisher(probe)
    feed.publish([0.0, 5.0, 0.0])
    with NodeProcess('controller', params=CONTROLLER_ALONE) as ctrl:
        probe.wait_for(lambda: len(commands) >= 5, 15, 'commands', alive=[ctrl])
        before = commands_after(commands, probe, 0.0)
        assert max(np.max(np.abs(u)) for u in before) > 0.1
        assert all(np.max(np.abs(u)) <= 0.3 + 1e-12 for u in before)

        result, = probe.set_parameters('/controller', {'u_max': [0.1, 0.1]})
        assert result.successful, result.reason
        after = commands_after(commands, probe)
        assert all(np.max(np.abs(u)) <= 0.1 + 1e-12 for u in after), 'u_max not applied'

        result, = probe.set_parameters('/controller', {'horizon': 20})
        assert result.successful, result.reason
        time.sleep(0.4)
        probe.wait_for(lambda: predicted and predicted[-1].layout.dim[0].size == 21, 10,
                       'a predicted trajectory of 21 states')

        refusals = [({'horizon': 0}, 'horizon'), ({'u_max': [0.3]}, 'u_max'),
                    ({'u_max': [0.3, -1.0]}, 'u_max'), ({'goal': [0.0, 0.0]}, 'goal'),
                    ({'h0': 0.0}, 'h0'), ({'refinement': 'bfgs'}, 'refinement'),
                    ({'model': 'grimm'}, 'model'), ({'state_timeout': -1.0}, 'state_timeout'),
                    ({'reseed_candidates': 0}, 'reseed_candidates'),
                    ({'reseed_candidates': 65}, 'reseed_candidates'),
                    ({'actuation_delay': 10.5}, 'actuation_delay'),
                    ({'actuation_delay': -0.01}, 'actuation_delay')]
        for values, name in refusals:
            result, = probe.set_parameters('/controller', values)
            assert not result.successful, f'{values} was accepted'
            assert name in result.reason, f'{values}: reason {result.reason!r}'
        now = probe.get_parameters('/controller', ['horizon', 'u_max', 'model', 'goal',
                                                   'actuation_delay'])
        assert now == {'horizon': 20, 'u_max': [0.1, 0.1], 'model': 'unicycle', 'goal': [],
                       'actuation_delay': 0.0}
        ctrl.assert_alive('the refusals')
    feed.close()


def test_goal_topics_set_the_goal_and_bad_goals_are_refused(probe):
    goal_pub = probe.publisher('goal', Float64MultiArray)
    pose_pub = probe.publisher('goal_pose', PoseStamped)
    with NodeProcess('controller', params=CONTROLLER_ALONE) as ctrl:
        probe.wait_for_subscription(goal_pub)
        probe.wait_for_subscription(pose_pub)

        def goal():
            return probe.get_parameters('/controller', ['goal'])['goal']

        goal_pub.publish(Float64MultiArray(data=[1.0, 2.0, 0.5]))
        probe.wait_for(lambda: goal() == [1.0, 2.0, 0.5], 10, 'the goal from the goal topic')
        for bad in ([1.0], [1.0, math.nan, 0.0]):
            goal_pub.publish(Float64MultiArray(data=bad))
        pose = PoseStamped()
        pose.header.frame_id = 'map'
        pose.pose.position.x = 9.0
        pose_pub.publish(pose)
        pose.header.frame_id = 'odom'
        pose.pose.position.x, pose.pose.position.y = -1.0, 3.0
        pose.pose.orientation.z, pose.pose.orientation.w = math.sin(0.25), math.cos(0.25)
        pose_pub.publish(pose)
        probe.wait_for(lambda: np.allclose(goal(), [-1.0, 3.0, 0.5]), 10, 'the goal_pose goal')
        probe.wait_for(lambda: 'map' in ctrl.output() and 'non-finite' in ctrl.output(), 10,
                       'warnings for the refused goals')
        assert 'expected 3 values' in ctrl.output()


def test_diagnostics_report_error_without_state_and_the_statistics_once_controlling(probe):
    diagnostics = probe.collect('/diagnostics', DiagnosticArray)
    feed = StatePublisher(probe)

    def statuses():
        return [s for a in list(diagnostics) for s in a.status
                if s.name.startswith('/controller:')]

    with NodeProcess('controller', params=CONTROLLER_ALONE) as ctrl:
        probe.wait_for(lambda: statuses(), 15, 'a /diagnostics status', alive=[ctrl])
        first = statuses()[-1]
        assert first.level == first.ERROR and 'no state received yet' in first.message
        feed.publish([0.0, 5.0, 0.0])
        # OK 'controlling', or WARN for an overrun or a small sigma_min: no longer ERROR

        def controlling():
            last = statuses()[-1]
            values = {kv.key: kv.value for kv in last.values}
            return last.level != first.ERROR and values['predicted error'] != 'n/a'

        probe.wait_for(controlling, 15, 'a status without error', alive=[ctrl])
        message = statuses()[-1].message
        assert 'controlling' in message or 'overran' in message or 'sigma_min' in message
        values = {kv.key: kv.value for kv in statuses()[-1].values}
        for key in ('predicted error', 'sigma_min', 'mean compute time [ms]',
                    'max compute time [ms]', 'overruns', 'halvings', 'max |u|'):
            assert values.get(key, 'n/a') != 'n/a', f'{key} missing in {values}'
        assert float(values['max |u|']) <= 0.3 + 1e-9
    feed.close()
