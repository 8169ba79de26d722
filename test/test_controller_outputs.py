"""
The controller node's delay compensation and predicted trajectories, checked tick by tick.

The probe plays the plant: it publishes state k (and, on simulated time, /clock k ts first),
waits for the command answering it and steps the model. The same run is then computed offline
with the core, the expected values taken from what the probe itself sent and applied (the
states, the inputs the plant used), and compared with what the node published.
"""

import math
import signal
import time
import types

from diagnostic_msgs.msg import DiagnosticArray
from gradnmpc_ros import get_model, GradientNMPC
from nav_msgs.msg import Path
import numpy as np
import pytest
from ros_harness import expected_backend, NodeProcess
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64, Float64MultiArray

pytestmark = pytest.mark.slow

TS = 0.02
TICKS = 8


class ProbePlant:
    """
    The probe's plant: state k stamped k ts, the command it answers, and a late actuator.

    With ``delay`` d the command answering state k is first used by the step from x_{k+d} (u_d
    before), so the step from x_k applies ``applied[k]``. With ``clock`` the probe is the
    simulated clock too: /clock k ts goes out before state k, as the lockstep simulator does.
    """

    def __init__(self, probe, model, x0, delay=0, clock=False, state_first=False):
        self.probe, self.model, self.delay = probe, model, delay
        self.state_first = state_first
        self.pub = probe.publisher('state', JointState, 1000)
        self.clock = probe.publisher('/clock', Clock, 10) if clock else None
        self.commands = probe.collect('cmd', Float64MultiArray, 1000)
        self.states = [np.asarray(x0, dtype=float)]
        self.applied = [np.asarray(model.equilibrium_input, dtype=float)] * delay
        self.sent = []

    def wait_matched(self, ctrl, readers=()):
        """Wait until the controller reads our states (and clock), we its commands (and more)."""
        self.probe.wait_for_subscription(self.pub)
        if self.clock is not None:
            self.probe.wait_for_subscription(self.clock)
        self.probe.wait_for(lambda: self.probe.node.count_publishers('cmd') >= 1, 15,
                            'the command publisher', alive=[ctrl])
        for sub in readers:
            self.probe.wait_for(lambda: sub.get_publisher_count() >= 1, 15,
                                f'a publisher on {sub.topic_name}', alive=[ctrl])

    def answer(self, ctrl):
        """Run one tick: publish the state, wait for its command, step; return the command."""
        k = len(self.sent)
        count = len(self.commands)
        sec, nanosec = divmod(k * int(round(TS * 1e9)), 1_000_000_000)
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = sec, nanosec
        if self.clock is not None and not self.state_first:
            self.clock.publish(clock)
        msg = JointState(name=list(self.model.state_labels),
                         position=[float(v) for v in self.states[-1]])
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        self.pub.publish(msg)
        if self.clock is not None and self.state_first:
            self.clock.publish(clock)
        self.probe.wait_for(lambda: len(self.commands) > count, 10,
                            f'the command of tick {k}', alive=[ctrl])
        assert len(self.commands) == count + 1, f'tick {k} was answered more than once'
        self.sent.append(np.asarray(self.commands[count].data))
        self.applied.append(self.sent[-1])
        self.states.append(self.model.f(self.states[-1], self.applied[k]))
        return self.sent[-1]


def in_flight(sent, k, d, hold):
    """Return the last d commands sent before tick k, oldest first (u_d before the first one)."""
    return np.array([sent[j] if j >= 0 else hold for j in range(k - d, k)]).reshape(d, -1)


def offline(model, x0, plant_delay, believed):
    """
    Return the commands of the run offline.

    The plant applies the command of tick k at step k + ``plant_delay``; ``believed(k)`` is the
    delay [ticks] the controller compensates at tick k (None: none).
    """
    ctrl = GradientNMPC(model, 10, initial_sequence='random', seed=0)
    hold = np.asarray(model.equilibrium_input, dtype=float)
    x, sent = np.asarray(x0, dtype=float), []
    for k in range(TICKS):
        d = believed(k)
        sent.append(ctrl.step(x, None if d is None else in_flight(sent, k, d, hold)))
        x = model.f(x, in_flight(sent, k + 1, plant_delay + 1, hold)[0])
    return np.array(sent)


UNICYCLE = get_model('unicycle', ts=TS)
X0 = (0.0, 1.0, 0.0)
SIM_TIME = {'model': 'unicycle', 'ts': TS, 'horizon': 10, 'initial_sequence': 'random',
            'seed': 0, 'use_sim_time': True, 'state_timeout': 0.0, 'clock_timeout': 0.0}


@pytest.mark.parametrize('delay, compensate, state_first', [
    (1, True, False), (2, True, False), (2, False, False), (2, True, True)])
def test_a_timer_controller_plans_from_where_its_late_command_will_act(
        probe, delay, compensate, state_first):
    # actuation_delay (d + 1/2) ts: the command of tick k misses the steps from x_k .. x_{k+d-1}
    # (they run on the d commands before it), so the node must plan from
    # x^ = phi_d(x_k, u_{k-d} .. u_{k-1}), as the core's step(x, pending) does.
    expected = offline(UNICYCLE, X0, delay, lambda k: delay if compensate else None)
    for other in (lambda k: None if compensate else delay, lambda k: delay - 1 or None):
        assert np.max(np.abs(expected - offline(UNICYCLE, X0, delay, other))) > 1e-4
    # state_first: the state goes out before /clock, as the simulator sends them, so the
    # controller may read a state stamped a tick ahead of its clock
    plant = ProbePlant(probe, UNICYCLE, X0, delay=delay, clock=True, state_first=state_first)
    params = {**SIM_TIME, 'actuation_delay': (delay + 0.5) * TS,
              'delay_compensation': compensate}
    with NodeProcess('controller', params=params) as ctrl:
        plant.wait_matched(ctrl)
        got = [plant.answer(ctrl) for _ in range(TICKS)]
    np.testing.assert_allclose(np.array(got), expected, rtol=0, atol=1e-9)


def test_delay_compensation_and_actuation_delay_apply_at_the_next_tick(probe):
    # Two commands in flight throughout; the node is told 1.5 ts from tick 3 (it then
    # compensates one) and stops compensating from tick 6.
    def believed(k):
        return 2 if k < 3 else (1 if k < 6 else None)

    expected = offline(UNICYCLE, X0, 2, believed)
    kept = offline(UNICYCLE, X0, 2, lambda k: 2)
    assert np.max(np.abs(expected[3:6] - kept[3:6])) > 1e-4, 'actuation_delay does not matter'
    kept = offline(UNICYCLE, X0, 2, lambda k: 2 if k < 3 else 1)
    assert np.max(np.abs(expected[6:] - kept[6:])) > 1e-4, 'delay_compensation does not matter'
    plant = ProbePlant(probe, UNICYCLE, X0, delay=2, clock=True)
    params = {**SIM_TIME, 'actuation_delay': 2.5 * TS}
    with NodeProcess('controller', params=params) as ctrl:
        plant.wait_matched(ctrl)
        got = [plant.answer(ctrl) for _ in range(3)]
        result, = probe.set_parameters('/controller', {'actuation_delay': 1.5 * TS})
        assert result.successful, result.reason
        got += [plant.answer(ctrl) for _ in range(3)]
        result, = probe.set_parameters('/controller', {'delay_compensation': False})
        assert result.successful, result.reason
        got += [plant.answer(ctrl) for _ in range(TICKS - 6)]
    np.testing.assert_allclose(np.array(got), expected, rtol=0, atol=1e-9)


def test_a_timer_tick_counts_its_own_compute_time_in_the_delay_window(ros_env, monkeypatch):
    # The node in this process on injected clocks: a state stamped 100.020 s, read by the tick
    # at 100.022 s whose command goes out after the tick's compute time, 15 ms as the last tick
    # took (whole tick, wall clock), and acts actuation_delay 4 ms later: at 100.041 s, after
    # the plant step of 100.040 s, which still runs on tick 0's command. Either delay alone
    # (100.026 s or 100.037 s) would be in time for that step: nothing pending.
    from gradnmpc_ros import controller_node
    from rclpy.serialization import serialize_message
    ticks = iter(range(1000))
    monkeypatch.setattr(controller_node, 'time', types.SimpleNamespace(
        perf_counter=lambda: 0.015 * next(ticks), monotonic=time.monotonic))
    node = controller_node.ControllerNode(cli_args=['--ros-args'] + [
        arg for name, value in (('model', 'unicycle'), ('ts', TS), ('horizon', 10),
                                ('initial_sequence', 'random'), ('seed', 0),
                                ('state_timeout', 0.0), ('actuation_delay', 0.004))
        for arg in ('-p', f'{name}:={value}')], start_parameter_services=False)
    try:
        clock = [0.0]
        monkeypatch.setattr(node, '_now', lambda: clock[0])
        windows, plan = [], node._pending_inputs
        monkeypatch.setattr(node, '_pending_inputs',
                            lambda now: windows.append(plan(now)) or windows[-1])
        commands, publish = [], node._publish_command
        monkeypatch.setattr(node, '_publish_command', lambda u, sent=None: (
            commands.append(np.array(u)), publish(u, sent)))
        states = [np.array(X0)]
        for k in range(2):
            clock[0] = 100.0 + k * TS
            msg = JointState(name=list(UNICYCLE.state_labels),
                             position=[float(v) for v in states[-1]])
            msg.header.stamp.sec, msg.header.stamp.nanosec = 100, k * 20_000_000
            node._on_state(serialize_message(msg))
            clock[0] += 0.002
            node._on_timer()
            states.append(UNICYCLE.f(states[-1], commands[-1]))
    finally:
        node.destroy_node()
    assert windows[0].shape == (0, 2)                   # no tick before: no compute time yet
    np.testing.assert_array_equal(windows[1], [commands[0]])
    core = GradientNMPC(UNICYCLE, 10, initial_sequence='random', seed=0)
    np.testing.assert_array_equal(commands[0], core.step(states[0]))
    np.testing.assert_allclose(commands[1], core.step(states[1], [commands[0]]), rtol=0,
                               atol=1e-12)


LOCKSTEP = {'model': 'unicycle', 'ts': TS, 'horizon': 10, 'initial_sequence': 'random',
            'seed': 0, 'tick_on_state': True, 'state_timeout': 0.0}


def subscribe(probe, topic, msg_type):
    """Subscribe with a handle (to wait for its match); return (subscription, messages)."""
    received = []
    return probe.node.create_subscription(msg_type, topic, received.append, 100), received


def test_the_predicted_trajectories_and_the_diagnostics_values_are_the_cores(probe):
    states_sub, predicted = subscribe(probe, '/controller/predicted_states', Float64MultiArray)
    path_sub, paths = subscribe(probe, '/controller/predicted_path', Path)
    errors = probe.collect('/controller/predicted_error', Float64, 1000)
    diagnostics = probe.collect('/diagnostics', DiagnosticArray, 100)
    plant = ProbePlant(probe, UNICYCLE, X0)

    def totals():
        found = [{kv.key: kv.value for kv in status.values} for array in list(diagnostics)
                 for status in array.status if status.name.startswith('/controller:')]
        return found and found[-1]['ticks'] == str(TICKS) and found[-1]

    # delay compensation is for timer ticks: a state tick plans from the state it answers,
    # whatever actuation_delay says
    with NodeProcess('controller', params={**LOCKSTEP, 'actuation_delay': 0.05}) as ctrl:
        plant.wait_matched(ctrl, readers=[states_sub, path_sub])
        for _ in range(TICKS):
            plant.answer(ctrl)
            probe.wait_for(lambda: len(predicted) == len(paths) == len(plant.sent), 10,
                           'the predicted trajectories of the tick', alive=[ctrl])
        values = probe.wait_for(totals, 10, f'/diagnostics after {TICKS} ticks', alive=[ctrl])
    probe.wait_for(lambda: len(errors) >= TICKS, 10, 'the predicted errors')
    core = GradientNMPC(UNICYCLE, 10, initial_sequence='random', seed=0)
    ticks = []
    for k in range(TICKS):
        msg, path = predicted[k], paths[k]
        assert [(d.label, d.size) for d in msg.layout.dim] == [('rows', 11), ('cols', 3)]
        got = np.asarray(msg.data).reshape(11, 3)
        core.step(plant.states[k])
        ticks.append(core.last)
        np.testing.assert_allclose(got, core.predicted_states, rtol=0, atol=1e-12)
        # What the plan must be, from what the probe itself sent and received: it starts at
        # the state of the tick, its first step is the command published, and its end is
        # e_{k,M}, whose norm went out on ~/predicted_error.
        np.testing.assert_array_equal(got[0], plant.states[k])
        np.testing.assert_allclose(got[1], UNICYCLE.f(plant.states[k], plant.sent[k]),
                                   rtol=0, atol=1e-12)
        assert np.linalg.norm(got[-1]) == pytest.approx(errors[k].data, rel=1e-9, abs=1e-15)
        assert path.header.frame_id == 'odom' and len(path.poses) == 11
        stamps = [p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for p in path.poses]
        assert np.all(np.diff(stamps) == int(TS * 1e9))
        for pose, (x, y, theta) in zip(path.poses, got):
            assert pose.header.frame_id == 'odom'
            p, q = pose.pose.position, pose.pose.orientation
            assert (p.x, p.y, p.z) == (x, y, 0.0)
            np.testing.assert_allclose([q.x, q.y, q.z, q.w],
                                       [0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2)],
                                       rtol=0, atol=1e-15)
    # /diagnostics: the totals over the ticks, the last tick's figures (formatted %.6g), and
    # max |u| of the commands the probe received.
    last = ticks[-1]
    assert {key: values[key] for key in (
        'backend', 'horizon', 'predicted error', 'state error', 'sigma_min', 'max |u|', 'halvings',
        'open-loop ticks', 'held ticks (u_d)', 're-seeds', 'failed steps', 'enabled')} == {
        'backend': expected_backend(), 'horizon': '10',
        'predicted error': f'{last.predicted_error:.6g}',
        'state error': f'{np.linalg.norm(plant.states[TICKS - 1]):.6g}',
        'sigma_min': f'{last.sigma_min:.6g}',
        'max |u|': f'{max(np.max(np.abs(u)) for u in plant.sent):.6g}',
        'halvings': str(sum(t.halvings for t in ticks)),
        'open-loop ticks': str(sum(bool(t.open_loop) for t in ticks)), 'held ticks (u_d)': '0',
        're-seeds': str(sum(bool(t.reseeded) for t in ticks)), 'failed steps': '0',
        'enabled': 'True'}


def test_publish_predicted_false_publishes_neither_until_set_true(probe):
    states_sub, predicted = subscribe(probe, '/controller/predicted_states', Float64MultiArray)
    path_sub, paths = subscribe(probe, '/controller/predicted_path', Path)
    plant = ProbePlant(probe, UNICYCLE, X0)
    with NodeProcess('controller', params={**LOCKSTEP, 'publish_predicted': False}) as ctrl:
        plant.wait_matched(ctrl, readers=[states_sub, path_sub])
        errors = probe.collect('/controller/predicted_error', Float64, 1000)
        for _ in range(4):
            plant.answer(ctrl)
        probe.wait_for(lambda: len(errors) >= 4, 10, 'the metrics of four ticks', alive=[ctrl])
        assert not predicted and not paths, 'published with publish_predicted false'
        result, = probe.set_parameters('/controller', {'publish_predicted': True})
        assert result.successful, result.reason
        plant.answer(ctrl)
        probe.wait_for(lambda: predicted and paths, 10, 'both, once set true', alive=[ctrl])


def test_only_the_unicycle_has_a_predicted_path(probe):
    chain = get_model('double_chain', ts=TS)
    states_sub, predicted = subscribe(probe, '/controller/predicted_states', Float64MultiArray)
    plant = ProbePlant(probe, chain, (-5.0, 5.0, 10.0, -20.0, 8.0))
    params = {**LOCKSTEP, 'model': 'double_chain', 'initial_sequence': 'zeros'}
    with NodeProcess('controller', params=params) as ctrl:
        plant.wait_matched(ctrl, readers=[states_sub])
        plant.answer(ctrl)
        probe.wait_for(lambda: predicted, 10, 'the predicted states', alive=[ctrl])
        assert probe.node.count_publishers('/controller/predicted_path') == 0
    core = GradientNMPC(chain, 10)
    core.step(plant.states[0])
    np.testing.assert_allclose(np.asarray(predicted[0].data).reshape(11, 5),
                               core.predicted_states, rtol=0, atol=1e-12)


# The per-tick outputs that wait_for_readers counts (the README's topic table), with cmd.
OUTPUTS = ['/controller/' + name for name in (
    'predicted_error', 'predicted_error_before', 'state_error', 'step_size', 'sigma_min',
    'compute_time')]


def follow_outputs(probe):
    """Subscribe to every per-tick output topic; return the subscriptions."""
    subs = [probe.node.create_subscription(Float64, topic, lambda _: None, 100)
            for topic in OUTPUTS]
    subs.append(probe.node.create_subscription(Bool, '/controller/open_loop', lambda _: None,
                                               100))
    return subs


def test_wait_for_readers_holds_a_state_tick_until_every_output_is_followed(probe):
    plant = ProbePlant(probe, UNICYCLE, X0)
    with NodeProcess('controller', params={**LOCKSTEP, 'wait_for_readers': 1}) as ctrl:
        plant.wait_matched(ctrl)
        state = JointState(name=list(UNICYCLE.state_labels), position=list(X0))
        plant.pub.publish(state)
        probe.wait_for(lambda: 'waiting for 1 subscriber(s)' in ctrl.output(), 10,
                       'the controller to say it waits for its readers', alive=[ctrl])
        assert not plant.commands, 'a tick_on_state controller answered before its readers'
        follow_outputs(probe)
        sent = [0.0]

        def answered():
            # the same state again until the controller sees its readers (its side of the
            # match may come after ours); a repeated state is answered once at most
            if time.monotonic() - sent[0] > 0.25:
                plant.pub.publish(state)
                sent[0] = time.monotonic()
            return plant.commands

        probe.wait_for(answered, 15, 'the answer once every output is followed', alive=[ctrl])
    core = GradientNMPC(UNICYCLE, 10, initial_sequence='random', seed=0)
    assert len(plant.commands) == 1
    np.testing.assert_allclose(plant.commands[0].data, core.step(X0), rtol=0, atol=1e-12)


def test_wait_for_readers_makes_a_timer_controller_hold_u_d_until_followed(probe):
    commands = probe.collect('cmd', Float64MultiArray, 1000)
    pub = probe.publisher('state', JointState, 10)
    params = {'model': 'unicycle', 'ts': TS, 'initial_sequence': 'random', 'state_timeout': 0.0,
              'wait_for_readers': 1}
    with NodeProcess('controller', params=params) as ctrl:
        probe.wait_for_subscription(pub)
        pub.publish(JointState(name=list(UNICYCLE.state_labels), position=list(X0)))
        probe.wait_for(lambda: len(commands) >= 20, 15, '20 timer ticks', alive=[ctrl])
        assert all(not np.any(np.asarray(m.data)) for m in list(commands)), 'acted unfollowed'
        assert 'waiting for 1 subscriber(s)' in ctrl.output()
        count = len(commands)
        follow_outputs(probe)
        probe.wait_for(lambda: any(np.any(np.asarray(m.data)) for m in commands[count:]), 15,
                       'a command that acts, once followed', alive=[ctrl])


def test_sigma_min_warn_makes_diagnostics_warn_and_0_disables_it(probe):
    diagnostics = probe.collect('/diagnostics', DiagnosticArray, 1000)
    pub = probe.publisher('state', JointState, 10)
    params = {'model': 'unicycle', 'ts': TS, 'initial_sequence': 'random', 'state_timeout': 0.0,
              'diagnostics_period': 0.3, 'sigma_min_warn': 1e9}

    def statuses():
        return [s for a in list(diagnostics) for s in a.status
                if s.name.startswith('/controller:')]

    with NodeProcess('controller', params=params) as ctrl:
        probe.wait_for_subscription(pub)
        pub.publish(JointState(name=list(UNICYCLE.state_labels), position=list(X0)))
        probe.wait_for(lambda: any('near-singular' in s.message for s in statuses()), 15,
                       'a near-singular warning (every sigma_min is below 1e9)', alive=[ctrl])
        warned = [s for s in statuses() if 'near-singular' in s.message][0]
        assert warned.level >= warned.WARN and '< 1e+09' in warned.message
        result, = probe.set_parameters('/controller', {'sigma_min_warn': 0.0})
        assert result.successful, result.reason
        count = len(statuses()) + 1   # the window the change fell in may still warn
        probe.wait_for(lambda: len(statuses()) >= count + 3, 15, 'three more statuses',
                       alive=[ctrl])
        later = statuses()[count:]
        assert not any('near-singular' in s.message for s in later), later[0].message
        ticks = [int({kv.key: kv.value for kv in s.values}['ticks']) for s in later]
        assert all(b > a for a, b in zip(ticks, ticks[1:])), f'windows without ticks: {ticks}'


RESEEDS = [({}, True), ({'reseed_candidates': 1}, True), ({'reseed': 'off'}, False),
           ({'reseed_threshold': 5.0}, False)]


@pytest.mark.parametrize('settings, reseeded', RESEEDS, ids=[str(c[0]) for c in RESEEDS])
def test_a_re_seed_after_a_push_is_the_cores_logged_and_counted_on_diagnostics(
        probe, settings, reseeded):
    # Parked after 30 ticks (the plan decayed to u_d), pushed back to the start, |x - x_d| = 1:
    # the spent plan is re-seeded (remark after Theorem 1), from the best of reseed_candidates
    # draws, unless reseed is off or the push is within reseed_threshold; every command is the
    # core's on the same states with the same settings.
    diagnostics = probe.collect('/diagnostics', DiagnosticArray, 100)
    plant = ProbePlant(probe, UNICYCLE, X0)

    def statuses():
        return [s for a in list(diagnostics) for s in a.status
                if s.name.startswith('/controller:')]

    params = {**LOCKSTEP, 'diagnostics_period': 0.3, **settings}
    with NodeProcess('controller', params=params) as ctrl:
        plant.wait_matched(ctrl)
        for _ in range(30):
            plant.answer(ctrl)
        plant.states[-1] = np.array(X0)
        for _ in range(12):
            plant.answer(ctrl)

        def counted():
            last = statuses() and {kv.key: kv.value for kv in statuses()[-1].values}
            return last and last['ticks'] == '42' and last

        values = probe.wait_for(counted, 10, '/diagnostics after the 42 ticks', alive=[ctrl])
        logged = 're-seeded the plan (spent plan)' in ctrl.output()
    core = GradientNMPC(UNICYCLE, 10, initial_sequence='random', seed=0, **settings)
    reasons = []
    for k, x in enumerate(plant.states[:-1]):
        np.testing.assert_allclose(plant.sent[k], core.step(x), rtol=0, atol=1e-9,
                                   err_msg=f'command {k}')
        reasons.append(core.last.reseeded)
    noted = any('re-seeded the plan 1 time(s): spent plan' in s.message for s in statuses())
    if reseeded:
        assert [(k, r) for k, r in enumerate(reasons) if r] == [(30, 'spent plan')]
        assert (values['re-seeds'], values['last re-seed']) == ('1', 'spent plan')
        assert logged and noted
    else:   # the printed algorithm's standstill: u_d on, the error stays 1
        assert not any(reasons) and np.array_equal(plant.sent[-1], [0.0, 0.0])
        assert values['re-seeds'] == '0' and not logged and not noted


def test_reseed_candidates_set_live_make_the_next_re_seed_the_cores_choice(probe):
    # One draw at start; four from tick 30 on, the push: the node's re-seed is the one the
    # core picks from the same four draws of the same stream (here not the first one drawn).
    plant = ProbePlant(probe, UNICYCLE, X0)
    with NodeProcess('controller', params={**LOCKSTEP, 'reseed_candidates': 1}) as ctrl:
        plant.wait_matched(ctrl)
        for _ in range(30):
            plant.answer(ctrl)
        result, = probe.set_parameters('/controller', {'reseed_candidates': 4})
        assert result.successful, result.reason
        plant.states[-1] = np.array(X0)
        for _ in range(12):
            plant.answer(ctrl)
    runs = {}
    for live in (True, False):
        core = GradientNMPC(UNICYCLE, 10, initial_sequence='random', seed=0,
                            reseed_candidates=1)
        runs[live] = []
        for k, x in enumerate(plant.states[:-1]):
            if k == 30 and live:
                core.configure(reseed_candidates=4)
            runs[live].append(core.step(x))
            assert bool(core.last.reseeded) == (k == 30), k
    assert np.max(np.abs(runs[True][30] - runs[False][30])) > 1e-3, 'four draws chose the first'
    np.testing.assert_allclose(np.array(plant.sent), np.array(runs[True]), rtol=0, atol=1e-9)


def test_diagnostics_period_0_publishes_no_status_and_a_period_one_per_period(probe):
    # A timer controller ticking at 1/TS: with diagnostics_period 0.25 a status every 0.25 s of
    # node time (about one per 12.5 commands), with 0 none at all.
    commands = probe.collect('cmd', Float64MultiArray, 1000)
    diagnostics = probe.collect('/diagnostics', DiagnosticArray, 1000)
    pub = probe.publisher('state', JointState, 10)

    def statuses():
        return [(cv_stamp(a.header.stamp), s) for a in list(diagnostics) for s in a.status
                if s.name.startswith('/controller:')]

    for period in (0.25, 0.0):
        params = {'model': 'unicycle', 'ts': TS, 'initial_sequence': 'random',
                  'state_timeout': 0.0, 'diagnostics_period': period}
        diagnostics.clear()
        commands.clear()
        with NodeProcess('controller', params=params) as ctrl:
            probe.wait_for_subscription(pub)
            pub.publish(JointState(name=list(UNICYCLE.state_labels), position=list(X0)))
            probe.wait_for(lambda: len(commands) >= 100, 20, '100 timer ticks', alive=[ctrl])
            probe.wait_for(lambda: probe.node.count_publishers('/diagnostics') >= 1, 10,
                           'the /diagnostics publisher', alive=[ctrl])
            found = statuses()
        if period:
            stamps = [t for t, _ in found]
            assert len(stamps) >= 4, f'{len(stamps)} statuses in 100 ticks'
            gaps = np.diff(stamps)   # a timer on a shared machine: late by some ms at times
            assert abs(np.median(gaps) - period) < 0.02 and np.all(np.abs(gaps - period) < 0.12)
        else:
            assert not found, f'{len(found)} statuses with diagnostics_period 0'


def cv_stamp(stamp):
    """Return a builtin_interfaces/Time in seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


@pytest.mark.parametrize('period', [600.0, 0.0], ids=['periodic', 'off'])
def test_a_stopping_controller_reports_the_whole_run_once_more(probe, period):
    # The period is far beyond the test: only the report made on stopping can arrive, and it
    # counts every tick. With diagnostics_period 0 (off) nothing is published, at stop either.
    diagnostics = probe.collect('/diagnostics', DiagnosticArray, 100)
    plant = ProbePlant(probe, UNICYCLE, X0)
    params = {**LOCKSTEP, 'diagnostics_period': period}
    with NodeProcess('controller', params=params) as ctrl:
        plant.wait_matched(ctrl)
        probe.wait_for(lambda: probe.node.count_subscribers('/diagnostics') >= 1 and
                       probe.node.count_publishers('/diagnostics') >= 1, 15,
                       'the /diagnostics match', alive=[ctrl])
        for _ in range(5):
            plant.answer(ctrl)
        assert ctrl.stop(signal.SIGINT) == 0, ctrl.output()

    def reports():
        return [{kv.key: kv.value for kv in status.values} for array in list(diagnostics)
                for status in array.status if status.name.startswith('/controller:')]
    if period == 0.0:
        time.sleep(0.5)  # what would have been sent has been taken (the stop waits for it)
        assert reports() == []
    else:
        probe.wait_for(reports, 5, 'the final report')
        assert [report['ticks'] for report in reports()] == ['5']


@pytest.mark.parametrize('backend', ['', 'numpy'])
def test_diagnostics_say_which_backend_computes_and_a_numpy_fallback_says_why_once(
        probe, backend):
    # GRADNMPC_BACKEND=numpy sends the controller's backend 'auto' down the numpy path: one log
    # line gives the reason, /diagnostics the backend with it; unset, numba if it is installed.
    diagnostics = probe.collect('/diagnostics', DiagnosticArray, 100)
    env = {'GRADNMPC_BACKEND': backend}
    with NodeProcess('controller', params={**LOCKSTEP, 'diagnostics_period': 0.2},
                     env=env) as ctrl:
        status = probe.wait_for(lambda: [s for a in list(diagnostics) for s in a.status
                                         if s.name.startswith('/controller:')][-1:], 15,
                                'a /diagnostics status', alive=[ctrl])[0]
        output = ctrl.output()
    said = expected_backend(env)
    assert {kv.key: kv.value for kv in status.values}['backend'] == said
    reason = said.partition(' (')[2].rstrip(')')
    lines = [line for line in output.splitlines() if 'numpy' in line]
    if reason:
        assert len(lines) == 1 and reason in lines[0], lines
    else:
        assert said == 'numba' and lines == [], lines
