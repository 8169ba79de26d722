"""The nodes fail safe: user models that raise, values that break the core, lost clocks."""

import math
import os
import textwrap
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from gradnmpc_ros import closed_loop, get_model, GradientNMPC
import numpy as np
import pytest
from ros_harness import isolated_environ, NodeProcess
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool
from test_controller_node import (commands_after, CONTROLLER_ALONE, error_of, stamp_s,
                                  StatePublisher, stop)

pytestmark = pytest.mark.slow

# A second, independent implementation of the unicycle (eq. (29)) as a user module, and a
# variant that raises wherever the trigger file says (f, jacobians or in_domain).
USER_MODULE = '''
    """User models of the node tests."""
    import math
    import os

    import numpy as np

    TRIGGER = os.environ.get('GRADNMPC_TEST_TRIGGER', '')


    class Unicycle:
        state_dim = 3
        input_dim = 2
        state_labels = ('x', 'y', 'theta')
        input_labels = ('v', 'omega')

        def __init__(self, ts):
            self.ts = ts

        def f(self, x, u):
            return np.array([x[0] + self.ts * u[0] * math.cos(x[2]),
                             x[1] + self.ts * u[0] * math.sin(x[2]),
                             x[2] + self.ts * u[1]])

        def jacobians(self, x, u):
            c, s = math.cos(x[2]), math.sin(x[2])
            a = np.array([[1.0, 0.0, -self.ts * u[0] * s], [0.0, 1.0, self.ts * u[0] * c],
                          [0.0, 0.0, 1.0]])
            return a, self.ts * np.array([[c, 0.0], [s, 0.0], [0.0, 1.0]])


    def unicycle(ts=0.01):
        return Unicycle(ts)


    class Flaky(Unicycle):
        def _fail(self, where):
            if TRIGGER and os.path.exists(TRIGGER):
                with open(TRIGGER) as told:
                    if told.read().strip() == where:
                        raise RuntimeError(where + ' failed on purpose')

        def f(self, x, u):
            self._fail('f')
            return super().f(x, u)

        def jacobians(self, x, u):
            self._fail('jacobians')
            return super().jacobians(x, u)

        def in_domain(self, x):
            self._fail('in_domain')
            return True


    def flaky(ts=0.01):
        return Flaky(ts)


    def failing_factory(ts=0.01):
        raise RuntimeError('no such robot')
'''


@pytest.fixture
def user_models(tmp_path):
    """Write the user modules; return (environment for the children, trigger file)."""
    (tmp_path / 'node_test_models.py').write_text(textwrap.dedent(USER_MODULE))
    (tmp_path / 'boom_runtime.py').write_text('raise RuntimeError("no hardware found")\n')
    (tmp_path / 'boom_syntax.py').write_text('def f(:\n')
    (tmp_path / 'boom_type.py').write_text('x = 1 + "a"\n')
    trigger = tmp_path / 'trigger'
    env = {'PYTHONPATH': os.pathsep.join([str(tmp_path), isolated_environ()['PYTHONPATH']]),
           'GRADNMPC_TEST_TRIGGER': str(trigger)}
    return env, trigger


def statuses(diagnostics, name='/controller'):
    """Return the controller's /diagnostics statuses received so far."""
    return [s for a in list(diagnostics) for s in a.status if s.name.startswith(name + ':')]


def wait_status(probe, diagnostics, level, words, procs, timeout=20):
    """Wait for a /diagnostics status of ``level`` whose message holds ``words``."""
    try:
        return probe.wait_for(
            lambda: [s for s in statuses(diagnostics)
                     if s.level == level and words in s.message][-1:],
            timeout, f'/diagnostics {level!r} saying {words!r}', alive=procs)[0]
    except AssertionError as failed:
        seen = [(s.level, s.message) for s in statuses(diagnostics)[-5:]]
        raise AssertionError(f'{failed}; the last statuses: {seen}') from None


def wait_controlling(probe, diagnostics, procs, timeout=20):
    """Wait for a status that acts on the state (OK, or WARN for an overrun on a busy machine)."""
    return probe.wait_for(
        lambda: [s for s in statuses(diagnostics)[-1:] if s.level < DiagnosticStatus.ERROR
                 and 'publishing u_d' not in s.message and 'diverging' not in s.message],
        timeout, '/diagnostics: controlling', alive=procs)[0]


# -- user models ----------------------------------------------------------------------------

@pytest.mark.parametrize('exe', ['controller', 'sim'])
@pytest.mark.parametrize('spec, words', [
    ('boom_runtime:f', 'RuntimeError: no hardware found'),
    ('boom_syntax:f', 'SyntaxError'),
    ('boom_type:f', 'TypeError'),
    ('os:getcwd', 'must accept the keyword ts'),
    ('node_test_models:failing_factory', 'RuntimeError: no such robot'),
    ('node_test_models:nothing_here', 'has no attribute nothing_here'),
])
def test_a_user_model_that_fails_at_start_is_one_line_and_exit_2(
        user_models, exe, spec, words):
    env, _ = user_models
    with NodeProcess(exe, params={'model': spec}, env=env) as node:
        assert node.wait(30) == 2
    output = node.output()
    lines = [line for line in output.splitlines() if line.strip()]
    assert 'Traceback' not in output, output
    assert len(lines) == 1 and spec in lines[0] and words in lines[0], output


def test_a_user_model_runs_in_the_simulator_and_the_controller_like_the_built_in(
        probe, user_models):
    env, _ = user_models
    spec = 'node_test_models:unicycle'
    ticks = 150
    states = probe.collect('state', JointState, 1000)
    sim = NodeProcess('sim', params={'model': spec, 'ts': 0.01, 'x0': [0.0, 5.0, 0.0],
                                     'lockstep': True, 'lockstep_timeout': 30.0},
                      env=env).start()
    # the probe follows the run from state 0 on before the controller starts it
    probe.wait_for(lambda: states, 30, 'state 0 of the simulator', alive=[sim])
    ctrl = NodeProcess('controller', params={'model': spec, 'ts': 0.01, 'horizon': 10,
                                             'initial_sequence': 'random', 'seed': 3,
                                             'tick_on_state': True}, env=env).start()
    try:
        probe.wait_for(lambda: states and stamp_s(states[-1]) >= ticks * 0.01 - 1e-9, 60,
                       f'{ticks} lockstep steps', alive=[sim, ctrl])
    finally:
        stop(ctrl, sim)
    model = get_model('unicycle', ts=0.01)
    reference = closed_loop(model, GradientNMPC(model, 10, initial_sequence='random', seed=3),
                            (0.0, 5.0, 0.0), ticks)
    seen = {int(round(stamp_s(m) / 0.01)): np.asarray(m.position) for m in states}
    missing = [k for k in range(ticks + 1) if k not in seen]
    assert not missing, f'lockstep states missing: {missing[:5]}'
    worst = max(float(np.max(np.abs(seen[k] - reference.states[k]))) for k in range(ticks + 1))
    assert worst <= 1e-9, f'the user model run differs from the built-in one by {worst}'
    assert error_of(states[-1], [0.0, 0.0, 0.0]) < 1e-6


@pytest.mark.parametrize('where', ['f', 'jacobians', 'in_domain'])
def test_a_user_model_that_raises_in_a_tick_holds_u_d_with_error_and_recovers(
        probe, user_models, where):
    env, trigger = user_models
    commands = probe.collect('cmd', Float64MultiArray)
    diagnostics = probe.collect('/diagnostics', DiagnosticArray)
    feed = StatePublisher(probe)
    feed.publish([0.0, 5.0, 0.0])
    params = {**CONTROLLER_ALONE, 'model': 'node_test_models:flaky', 'u_max': [],
              'diagnostics_period': 0.3}
    with NodeProcess('controller', params=params, env=env) as ctrl:
        probe.wait_for(lambda: len(commands) >= 5, 20, 'commands', alive=[ctrl])
        assert max(np.max(np.abs(u)) for u in commands_after(commands, probe)) > 1e-3
        trigger.write_text(where)
        held = commands_after(commands, probe)
        assert all(np.array_equal(u, [0.0, 0.0]) for u in held), held[:3]
        status = wait_status(probe, diagnostics, DiagnosticStatus.ERROR,
                             'none succeeded' if where != 'in_domain' else 'malformed', [ctrl])
        assert 'node_test_models:flaky' in status.message or where == 'in_domain'
        assert f'{where} failed on purpose' in status.message, status.message
        trigger.unlink()
        assert max(np.max(np.abs(u)) for u in commands_after(commands, probe)) > 1e-3
        ctrl.assert_alive('the failures')
        text = ctrl.output()
    feed.close()
    assert f'RuntimeError: {where} failed on purpose' in text and 'acting again' in text
    assert 'Traceback' not in text
    # throttled by its reason: one warning for ~1 s of failing ticks at 50 Hz
    assert text.count(f'{where} failed on purpose') <= 3, text


def test_a_simulator_step_that_raises_holds_the_last_finite_state_and_says_why(
        probe, user_models):
    env, trigger = user_models
    states = probe.collect('state', JointState)
    cmd = probe.publisher('cmd', Float64MultiArray)
    params = {'model': 'node_test_models:flaky', 'x0': [0.0, 0.0, 0.0], 'publish_clock': True}
    with NodeProcess('sim', params=params, env=env) as sim:
        probe.wait_for(lambda: states, 20, 'a first state', alive=[sim])
        probe.wait_for_subscription(cmd)
        cmd.publish(Float64MultiArray(data=[1.0, 0.0]))
        probe.wait_for(lambda: states[-1].position[0] > 0.05, 20, 'the robot moving',
                       alive=[sim])
        trigger.write_text('f')
        probe.wait_for(lambda: 'f failed on purpose' in sim.output(), 10, 'the reason',
                       alive=[sim])
        count = len(states)
        probe.wait_for(lambda: len(states) >= count + 20, 10, '20 held states', alive=[sim])
        held = [m.position[0] for m in states[count:]]
        trigger.unlink()
        probe.wait_for(lambda: states[-1].position[0] > held[-1] + 0.05, 10,
                       'the robot moving again', alive=[sim])
        text = sim.output()
    assert len(set(held)) == 1, 'the state moved while the model raised'
    assert 'raised RuntimeError: f failed on purpose: holding the last finite state' in text
    assert 'node_test_models:flaky' in text and 'Traceback' not in text
    assert text.count('f failed on purpose') <= 2, 'not throttled'


def test_a_simulator_step_to_a_non_finite_state_holds_the_last_finite_one(probe):
    states = probe.collect('state', JointState)
    cmd = probe.publisher('cmd', Float64MultiArray)
    with NodeProcess('sim', params={'model': 'double_chain', 'publish_clock': True}) as sim:
        probe.wait_for(lambda: states, 20, 'a first state', alive=[sim])
        probe.wait_for_subscription(cmd)
        x0 = list(states[0].position)
        cmd.publish(Float64MultiArray(data=[1.0, 0.0, 0.0]))
        probe.wait_for(lambda: list(states[-1].position) != x0, 10, 'the state moving',
                       alive=[sim])
        cmd.publish(Float64MultiArray(data=[1e308, 1e308, 1e308]))
        probe.wait_for(lambda: 'non-finite state: holding the last finite state' in
                       sim.output(), 10, 'the hold warning', alive=[sim])
        count = len(states)
        probe.wait_for(lambda: len(states) >= count + 10, 10, '10 more states', alive=[sim])
    assert all(np.all(np.isfinite(m.position)) for m in states)
    held = {tuple(m.position) for m in states[count:]}
    assert len(held) == 1 and list(held)[0] != tuple(x0), 'not held at the last finite state'
    assert sim.output().count('non-finite state') == 1, 'not throttled'


# -- diagnostics tell the truth -------------------------------------------------------------

def test_finite_values_that_break_the_core_are_refused_and_the_plan_recovers(probe):
    commands = probe.collect('cmd', Float64MultiArray)
    diagnostics = probe.collect('/diagnostics', DiagnosticArray)
    feed = StatePublisher(probe)
    feed.publish([0.0, 5.0, 0.0])
    params = {**CONTROLLER_ALONE, 'diagnostics_period': 0.3}
    with NodeProcess('controller', params=params) as ctrl:
        probe.wait_for(lambda: len(commands) >= 5, 20, 'commands', alive=[ctrl])
        for values in ({'u_max': [1e308, 1e308]}, {'goal': [1e308, 0.0, 0.0]},
                       {'u_max': [0.3, 1e10]}, {'goal': [0.0, -2e9, 0.0]}):
            result, = probe.set_parameters('/controller', values)
            assert not result.successful, f'{values} was accepted'
            assert list(values)[0] in result.reason and '1e+09' in result.reason
        # the extreme accepted values, then the defaults: the plan is not poisoned
        for values in ({'u_max': [1e9, 1e9]}, {'goal': [1e9, 0.0, 0.0]}):
            assert probe.set_parameters('/controller', values)[0].successful
            cmds = commands_after(commands, probe)
            assert all(np.all(np.isfinite(u)) for u in cmds)
        assert probe.set_parameters('/controller', {'u_max': [], 'goal': []})[0].successful
        assert probe.set_parameters('/controller', {'u_max': [0.3, 0.3]})[0].successful
        cmds = commands_after(commands, probe)
        assert all(np.max(np.abs(u)) <= 0.3 for u in cmds) and \
            max(np.max(np.abs(u)) for u in cmds) > 0.1
        # a state component of 1e308 is refused as malformed: u_d and ERROR naming it
        feed.publish([1e308, 5.0, 0.0])
        assert all(np.array_equal(u, [0.0, 0.0]) for u in commands_after(commands, probe))
        wait_status(probe, diagnostics, DiagnosticStatus.ERROR, 'beyond +-1e+09', [ctrl])
        feed.publish([0.0, 5.0, 0.0])
        assert max(np.max(np.abs(u)) for u in commands_after(commands, probe)) > 0.1
        wait_controlling(probe, diagnostics, [ctrl])
    feed.close()


def test_a_state_outside_the_model_domain_holds_u_d_and_says_so(probe):
    commands = probe.collect('cmd', Float64MultiArray)
    diagnostics = probe.collect('/diagnostics', DiagnosticArray)
    pub = probe.publisher('state', JointState)
    labels = list(get_model('satellite').state_labels)
    params = {'model': 'satellite', 'ts': 0.02, 'state_timeout': 0.0,
              'diagnostics_period': 0.3}
    with NodeProcess('controller', params=params) as ctrl:
        probe.wait_for_subscription(pub)
        # |x| = 1.73 is outside the satellite's domain (its attitude parametrization)
        deadline = time.monotonic() + 20
        while not statuses(diagnostics) or 'outside the domain' not in \
                statuses(diagnostics)[-1].message:
            pub.publish(JointState(name=labels, position=[1.0, 1.0, 1.0]))
            ctrl.assert_alive('the state outside the domain')
            assert time.monotonic() < deadline, 'no ERROR naming the domain'
            time.sleep(0.05)
        last = statuses(diagnostics)[-1]
        assert last.level == DiagnosticStatus.ERROR
        assert "outside the domain of model 'satellite'" in last.message
        assert all(np.array_equal(u, [0.0, 0.0]) for u in commands_after(commands, probe))
    assert "outside the domain of model 'satellite'" in ctrl.output()


def test_a_stale_state_warning_is_throttled_by_its_reason_not_its_text(probe):
    feed = StatePublisher(probe)
    feed.publish([0.0, 5.0, 0.0])
    commands = probe.collect('cmd', Float64MultiArray)
    with NodeProcess('controller', params=CONTROLLER_ALONE) as ctrl:
        probe.wait_for(lambda: len(commands) >= 10, 20, 'commands', alive=[ctrl])
        before = len(ctrl.output())
        feed.publish(None)
        probe.wait_for(lambda: 'stale' in ctrl.output()[before:], 10, 'the stale warning',
                       alive=[ctrl])
        count = len(commands)
        probe.wait_for(lambda: len(commands) >= count + 100, 20, '2 s of held ticks',
                       alive=[ctrl])
        text = ctrl.output()[before:]
    feed.close()
    assert text.count('publishing u_d: state is stale') == 1, text  # 100 ticks, once per 5 s


def test_diagnostics_warn_when_disabled_and_when_ticks_overrun(probe):
    diagnostics = probe.collect('/diagnostics', DiagnosticArray)
    feed = StatePublisher(probe)
    feed.publish([0.0, 5.0, 0.0])
    params = {**CONTROLLER_ALONE, 'diagnostics_period': 0.3}
    with NodeProcess('controller', params=params) as ctrl:
        wait_controlling(probe, diagnostics, [ctrl])
        probe.call(SetBool, '/controller/enable', SetBool.Request(data=False))
        wait_status(probe, diagnostics, DiagnosticStatus.WARN, 'disabled', [ctrl])
    diagnostics.clear()
    # a tick of horizon 400 takes longer than 1 ms
    params = {**CONTROLLER_ALONE, 'ts': 0.001, 'horizon': 400, 'u_max': [],
              'diagnostics_period': 0.3, 'divergence_time': 0.0}
    with NodeProcess('controller', params=params) as ctrl:
        status = wait_status(probe, diagnostics, DiagnosticStatus.WARN, 'overran', [ctrl])
        assert 'period 0.001 s' in status.message
    feed.close()


@pytest.mark.parametrize('growth, level', [(3.0, DiagnosticStatus.WARN),
                                           (30.0, DiagnosticStatus.ERROR)])
def test_diagnostics_report_a_state_error_that_grows_for_divergence_time(probe, growth, level):
    """The state is driven away from the goal: |x - x_d| = exp(r t) (a lost robot)."""
    diagnostics = probe.collect('/diagnostics', DiagnosticArray)
    feed = StatePublisher(probe)
    feed.publish([0.0, 1.0, 0.0])
    params = {**CONTROLLER_ALONE, 'diagnostics_period': 0.2, 'divergence_time': 1.0}
    rate = math.log(growth) / 0.75  # quarter means of e^{rt} over 1 s: ratio e^{0.75 r}
    with NodeProcess('controller', params=params) as ctrl:
        wait_controlling(probe, diagnostics, [ctrl])
        start = time.monotonic()
        while time.monotonic() - start < 1.6:
            feed.publish([0.0, math.exp(rate * (time.monotonic() - start)), 0.0])
            time.sleep(0.01)
        found = [s for s in statuses(diagnostics) if 'diverging' in s.message]
        feed.publish([0.0, 1.0, 0.0])  # it stops growing: the report goes away
        wait_controlling(probe, diagnostics, [ctrl])
        text = ctrl.output()
    feed.close()
    assert found, 'no divergence reported'
    assert max(s.level for s in found) == level, [(s.level, s.message) for s in found]
    assert 'divergence_time' in found[-1].message and 'diverging' in text


# -- time -----------------------------------------------------------------------------------

def test_a_timer_controller_on_sim_time_runs_the_lockstep_simulator_like_the_core(probe):
    ticks = 300
    states = probe.collect('state', JointState, 1000)
    sim = NodeProcess('sim', params={'model': 'unicycle', 'ts': 0.01, 'x0': [0.0, 5.0, 0.0],
                                     'lockstep': True, 'lockstep_timeout': 30.0}).start()
    probe.wait_for(lambda: states, 30, 'state 0 of the simulator', alive=[sim])
    ctrl = NodeProcess('controller', params={
        'model': 'unicycle', 'ts': 0.01, 'horizon': 10, 'initial_sequence': 'random',
        'seed': 7, 'use_sim_time': True, 'tick_on_state': False}).start()
    try:
        probe.wait_for(lambda: len(states) > 1, 30, 'the first step', alive=[sim, ctrl])
        started = time.monotonic()
        probe.wait_for(lambda: stamp_s(states[-1]) >= ticks * 0.01 - 1e-9, 60,
                       f'{ticks} lockstep steps', alive=[sim, ctrl])
        wall = time.monotonic() - started
    finally:
        stop(ctrl, sim)
    model = get_model('unicycle', ts=0.01)
    reference = closed_loop(model, GradientNMPC(model, 10, initial_sequence='random', seed=7),
                            (0.0, 5.0, 0.0), ticks)
    seen = {}
    for msg in states:
        seen.setdefault(int(round(stamp_s(msg) / 0.01)), np.asarray(msg.position))
    missing = [k for k in range(ticks + 1) if k not in seen]
    assert not missing, f'lockstep states missing: {missing[:10]}'
    worst = max(float(np.max(np.abs(seen[k] - reference.states[k]))) for k in range(ticks + 1))
    assert worst <= 1e-9, f'the sim-time timer run differs from closed_loop by {worst}'
    print(f'sim-time timer controller: {ticks} steps in {wall:.2f} s wall = '
          f'{ticks * 0.01 / wall:.1f}x real time')
    assert 'lockstep: no command' not in sim.output(), 'the pair stalled'


def test_a_timer_controller_that_loses_its_clock_publishes_u_d_and_says_so(probe):
    commands = probe.collect('cmd', Float64MultiArray)
    diagnostics = probe.collect('/diagnostics', DiagnosticArray)
    feed = StatePublisher(probe)
    feed.publish([0.0, 5.0, 0.0])
    params = {**CONTROLLER_ALONE, 'diagnostics_period': 0.3, 'clock_timeout': 0.5}
    with NodeProcess('controller', params=params) as ctrl:
        wait_controlling(probe, diagnostics, [ctrl])
        assert max(np.max(np.abs(u)) for u in commands_after(commands, probe)) > 1e-3
        # no /clock on this graph: the node clock stands still from now on
        assert probe.set_parameters('/controller', {'use_sim_time': True})[0].successful
        status = wait_status(probe, diagnostics, DiagnosticStatus.ERROR, 'node clock stopped',
                             [ctrl])
        held = commands_after(commands, probe)
        assert len(held) >= 10 and all(np.array_equal(u, [0.0, 0.0]) for u in held), held[:3]
        assert probe.set_parameters('/controller', {'use_sim_time': False})[0].successful
        assert max(np.max(np.abs(u)) for u in commands_after(commands, probe)) > 1e-3
        text = ctrl.output()
    feed.close()
    assert 'publishing u_d' in status.message
    assert 'the node clock has stood at' in text and 'is /clock published?' in text
    assert text.count('the node clock has stood at') <= 2, 'not throttled'
