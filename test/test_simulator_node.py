"""Tests of the installed `sim` executable over real DDS (started with the test harness)."""

import math

from geometry_msgs.msg import Twist
from geometry_msgs.msg import TwistStamped
from gradnmpc_ros import get_model, Plant
from gradnmpc_ros.ros import conversions as cv
from gradnmpc_ros.ros import OUTPUT_QOS
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from ros_harness import NodeProcess
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

TS = 0.01
TS_NS = 10_000_000
# Deadlines [s] (only a failing test waits them out), wide enough for a loaded machine: a
# node's start-up and discovery, and anything after it.
START = 60.0
SOON = 30.0
pytestmark = pytest.mark.slow


def by_stamp(states):
    """Map stamp [ns] -> position array of received JointStates (last copy wins)."""
    return {cv.stamp_to_ns(m.header.stamp): np.array(m.position) for m in list(states)}


def consecutive_pairs(states, start_ns=0):
    """Return (x_k, x_{k+1}) for received states one ts apart, stamped after ``start_ns``."""
    table = by_stamp(states)
    return [(table[t], table[t + TS_NS]) for t in sorted(table)
            if t >= start_ns and t + TS_NS in table]


def command(values):
    """Return a std_msgs/Float64MultiArray command."""
    return Float64MultiArray(data=[float(v) for v in values])


def publish_until(probe, publisher, msg, predicate, what, sim, timeout=START):
    """Publish ``msg`` (once matched) and wait for ``predicate``."""
    probe.wait_for_subscription(publisher)
    publisher.publish(msg)
    return probe.wait_for(predicate, timeout, what, alive=[sim])


def test_sim_publishes_the_initial_state_with_the_labels_and_simulated_stamps(probe):
    states = probe.collect('state', JointState)
    clocks = probe.collect('/clock', Clock)
    with NodeProcess('sim', params={'model': 'double_chain', 'x0': [1.0, 2.0, 3.0, 4.0, 5.0],
                                    'publish_clock': True}) as sim:
        probe.wait_for(lambda: len(states) >= 20, START, '20 states', alive=[sim])
        probe.wait_for(lambda: len(clocks) >= 5, SOON, 'clock messages', alive=[sim])
    first = states[0]
    assert list(first.name) == ['x1', 'x2', 'x3', 'x4', 'x5']
    assert list(first.position) == [1.0, 2.0, 3.0, 4.0, 5.0]
    # No command: u_d = 0 and the driftless chain stays put; stamps are k * ts.
    assert all(list(m.position) == [1.0, 2.0, 3.0, 4.0, 5.0] for m in states)
    stamps = [cv.stamp_to_ns(m.header.stamp) for m in states]
    assert all(s % TS_NS == 0 for s in stamps)
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    # /clock k goes out just before state k: every clock up to the last state has its state.
    assert {cv.stamp_to_ns(c.clock) for c in clocks if cv.stamp_to_ns(c.clock) <= stamps[-1]} \
        <= set(stamps)


def test_a_command_advances_the_state_by_ts_g_x_u_and_malformed_ones_are_dropped(probe):
    model = get_model('double_chain', ts=TS)
    u = np.array([0.5, -0.25, 1.0])
    states = probe.collect('state', JointState)
    cmd = probe.publisher('cmd', Float64MultiArray)
    with NodeProcess('sim', params={'model': 'double_chain', 'publish_clock': True}) as sim:
        probe.wait_for(lambda: states, START, 'a first state', alive=[sim])
        x0 = np.array(states[0].position)
        publish_until(probe, cmd, command(u),
                      lambda: any(np.any(np.array(m.position) != x0) for m in list(states)),
                      'the state to move', sim)
        moved = len(states)
        probe.wait_for(lambda: len(states) >= moved + 10, SOON, '10 more states', alive=[sim])
        for bad in ([1.0, 2.0], [1.0, 2.0, 3.0, 4.0], [0.0, float('nan'), 0.0],
                    [float('inf'), 0.0, 0.0]):
            cmd.publish(command(bad))
        probe.wait_for(lambda: 'dropped a malformed command' in sim.output(), SOON,
                       'the warning about the malformed command', alive=[sim])
        after = len(states)
        probe.wait_for(lambda: len(states) >= after + 10, SOON, '10 states after', alive=[sim])
    pairs = consecutive_pairs(states)
    moving = [(a, b) for a, b in pairs if np.any(a != b)]
    assert len(moving) >= 20
    for a, b in moving:
        # Euler is the paper's (2): x_{k+1} = x_k + ts g(x_k) u_k, the same u throughout.
        np.testing.assert_allclose(b, a + TS * model.continuous(a, u), rtol=0, atol=1e-12)
    assert all(np.all(np.isfinite(m.position)) for m in states)


def test_cmd_timeout_falls_back_to_zero_input(probe):
    states = probe.collect('state', JointState)
    cmd = probe.publisher('cmd', Float64MultiArray)
    with NodeProcess('sim', params={'model': 'unicycle', 'x0': [0.0, 0.0, 0.0],
                                    'cmd_timeout': 0.2, 'publish_clock': True}) as sim:
        probe.wait_for(lambda: states, START, 'a first state', alive=[sim])
        publish_until(probe, cmd, command([1.0, 0.0]),
                      lambda: 'no command for 0.2 s (cmd_timeout)' in sim.output(),
                      'the cmd_timeout warning', sim)
        count = len(states)
        probe.wait_for(lambda: len(states) >= count + 10, SOON, '10 more states', alive=[sim])
    xs = [m.position[0] for m in states]
    assert max(xs) > 0.0
    # The command moved it by v ts per step for 0.2 s of simulated time, then it stopped.
    assert max(xs) == pytest.approx(0.2, abs=2 * TS)
    assert xs[-10:] == [max(xs)] * 10


def test_reset_set_state_and_parameters_through_the_services(probe):
    states = probe.collect('state', JointState)
    set_state = probe.publisher('sim/set_state', Float64MultiArray)
    with NodeProcess('sim', params={'model': 'satellite'}) as sim:
        probe.wait_for(lambda: states, START, 'a first state', alive=[sim])
        x0 = list(states[0].position)
        assert x0 == [0.1, 0.1, 0.707]  # the paper's example, from PAPER_EXAMPLES
        publish_until(probe, set_state, command([0.2, -0.3, 0.4]),
                      lambda: list(states[-1].position) == [0.2, -0.3, 0.4],
                      'the state set through ~/set_state', sim)
        for bad in ([1.0, 1.0], [0.0, float('nan'), 0.0], [1.0, 1.0, 1.0]):
            set_state.publish(command(bad))
        probe.wait_for(lambda: sim.output().count('refused: set_state') >= 3, SOON,
                       'three refusals of a bad set_state', alive=[sim])
        assert list(states[-1].position) == [0.2, -0.3, 0.4]
        reply = probe.call(Trigger, '/sim/reset', Trigger.Request())
        assert reply.success and 'reset to x0' in reply.message
        probe.wait_for(lambda: list(states[-1].position) == x0, SOON, 'the state back at x0',
                       alive=[sim])

        refused = probe.set_parameters('/sim', {'process_noise': -1.0, 'cmd_timeout': -0.5,
                                                'integrator': 'rk4', 'x0': [1.0, 2.0],
                                                'odom_frame': ''})
        assert [r.successful for r in refused] == [False] * 5
        assert 'process_noise' in refused[0].reason and '-1' in refused[0].reason
        assert 'cmd_timeout' in refused[1].reason
        assert 'read-only' in refused[2].reason
        assert refused[3].reason.startswith('x0: length must be the state dimension n = 3')
        assert refused[4].reason == "odom_frame: must be non-empty (got '')"
        outside = probe.set_parameters('/sim', {'x0': [1.0, 1.0, 1.0]})[0]
        assert not outside.successful and 'outside the satellite domain' in outside.reason
        assert probe.get_parameters('/sim', ['process_noise', 'x0']) == {
            'process_noise': 0.0, 'x0': []}

        ok = probe.set_parameters('/sim', {'x0': [0.0, 0.0, 0.5], 'process_noise': 0.01})
        assert all(r.successful for r in ok)
        probe.call(Trigger, '/sim/reset', Trigger.Request())
        probe.wait_for(lambda: list(states[-1].position) != x0 and
                       abs(states[-1].position[2] - 0.5) < 0.1, SOON, 'the new x0 after reset',
                       alive=[sim])
        count = len(states)
        probe.wait_for(lambda: len(states) >= count + 5, SOON, 'noisy states', alive=[sim])
    noisy = [np.array(m.position) for m in states[count:]]
    assert any(np.any(a != b) for a, b in zip(noisy, noisy[1:]))  # noise moves it, no input


def test_lockstep_steps_exactly_once_per_command_and_publishes_clock(probe):
    model = get_model('unicycle', ts=TS)
    states = probe.collect('state', JointState)
    clocks = probe.collect('/clock', Clock)
    cmd = probe.publisher('cmd', Float64MultiArray)
    params = {'model': 'unicycle', 'x0': [0.0, 5.0, 0.0], 'lockstep': True,
              'lockstep_timeout': 0.0}
    with NodeProcess('sim', params=params) as sim:
        # Before any command state 0 is re-published (for a late controller), never stepped.
        probe.wait_for(lambda: len(states) >= 3, START, 'state 0 three times', alive=[sim])
        assert {cv.stamp_to_ns(m.header.stamp) for m in states} == {0}
        probe.wait_for_subscription(cmd)
        rng = np.random.default_rng(3)
        inputs = rng.uniform(-1.0, 1.0, size=(8, 2))
        for k, u in enumerate(inputs):
            cmd.publish(command(u))
            probe.wait_for(lambda: any(cv.stamp_to_ns(m.header.stamp) == (k + 1) * TS_NS
                                       for m in list(states)), SOON, f'state {k + 1}', alive=[sim])
        # lockstep_timeout is live: with a short one the sim steps on with the held input.
        assert probe.set_parameters('/sim', {'lockstep_timeout': 0.2})[0].successful
        probe.wait_for(lambda: 'lockstep: no command for step 8' in sim.output(), SOON,
                       'the lockstep timeout warning', alive=[sim])
        probe.wait_for(lambda: 9 * TS_NS in by_stamp(list(states)), SOON,
                       'the state stepped after the timeout', alive=[sim])
    table = by_stamp(states)
    x = np.array([0.0, 5.0, 0.0])
    for k, u in enumerate(inputs):
        x = model.f(x, u)
        np.testing.assert_array_equal(table[(k + 1) * TS_NS], x)  # exactly Plant.step(u_k)
    timed_out = table[9 * TS_NS]
    np.testing.assert_array_equal(timed_out, model.f(x, inputs[-1]))
    clock_ns = sorted({cv.stamp_to_ns(c.clock) for c in clocks})
    assert clock_ns[:10] == [k * TS_NS for k in range(10)]


def test_lockstep_waits_for_its_readers_and_ignores_commands_before_state_0(probe):
    model = get_model('unicycle', ts=TS)
    states = probe.collect('state', JointState)
    cmd = probe.publisher('cmd', Float64MultiArray)
    params = {'model': 'unicycle', 'x0': [0.0, 5.0, 0.0], 'lockstep': True,
              'lockstep_timeout': 0.0, 'wait_for_readers': 2}
    with NodeProcess('sim', params=params) as sim:
        probe.wait_for(lambda: 'waiting for 2 subscribers of state before publishing state 0 '
                       '(have 1)' in sim.output(), START, 'the wait for readers', alive=[sim])
        probe.wait_for_subscription(cmd)
        cmd.publish(command([1.0, 1.0]))  # answers nothing: state 0 was not offered yet
        assert not states
        second = probe.collect('state', JointState)
        probe.wait_for(lambda: len(second) >= 1, START, 'state 0 for two readers', alive=[sim])
        assert {cv.stamp_to_ns(m.header.stamp) for m in states + second} == {0}
        u = np.array([0.5, -0.2])
        cmd.publish(command(u))
        probe.wait_for(lambda: any(cv.stamp_to_ns(m.header.stamp) == TS_NS for m in second),
                       SOON, 'state 1', alive=[sim])
    np.testing.assert_array_equal(by_stamp(second)[TS_NS], model.f(np.array([0.0, 5.0, 0.0]), u))


def test_real_time_waits_for_its_readers_before_the_first_step(probe):
    states = probe.collect('state', JointState)
    params = {'model': 'double_chain', 'x0': [1.0, 2.0, 3.0, 4.0, 5.0], 'publish_clock': True,
              'wait_for_readers': 2}
    with NodeProcess('sim', params=params) as sim:
        probe.wait_for(lambda: 'waiting for 2 subscribers of state before the simulation starts '
                       '(have 1)' in sim.output(), START, 'the wait for readers', alive=[sim])
        assert not states
        second = probe.collect('state', JointState)
        probe.wait_for(lambda: len(second) >= 5, START, 'states for two readers', alive=[sim])
    # Both readers got the run from its first state on.
    assert cv.stamp_to_ns(states[0].header.stamp) == cv.stamp_to_ns(second[0].header.stamp) == 0


@pytest.mark.parametrize('stamped', [True, False], ids=['TwistStamped', 'Twist'])
def test_unicycle_follows_cmd_vel_and_publishes_odom(probe, stamped):
    odom = probe.collect('odom', Odometry)
    states = probe.collect('state', JointState)
    kind = TwistStamped if stamped else Twist
    cmd_vel = probe.publisher('cmd_vel', kind)
    # REP 105's frame names by default; odom_frame and base_frame rename them
    frames = ('odom', 'base_link') if stamped else ('world', 'chassis')
    params = {'model': 'unicycle', 'x0': [1.0, 2.0, 0.5], 'stamped_cmd_vel': stamped,
              'publish_clock': True}
    if not stamped:
        params.update(odom_frame=frames[0], base_frame=frames[1])
    msg = cv.input_to_twist_stamped([0.8, -0.4], 0) if stamped else cv.input_to_twist([0.8, -0.4])
    with NodeProcess('sim', params=params) as sim:
        probe.wait_for(lambda: odom, START, 'a first odom', alive=[sim])
        first = odom[0]
        assert (first.header.frame_id, first.child_frame_id) == frames
        np.testing.assert_allclose(cv.from_odometry(first), [1.0, 2.0, 0.5], atol=1e-12)
        publish_until(probe, cmd_vel, msg,
                      lambda: any(m.twist.twist.linear.x == 0.8 for m in list(odom)),
                      'odom reporting the commanded twist', sim)
        count = len(odom)
        probe.wait_for(lambda: len(odom) >= count + 5, SOON, 'five more odom', alive=[sim])
        assert 'dropped' not in sim.output()
    moving = [m for m in odom if m.twist.twist.linear.x == 0.8]
    assert all(m.twist.twist.angular.z == -0.4 for m in moving)
    table = by_stamp(states)
    for m in moving:
        x = table[cv.stamp_to_ns(m.header.stamp)]
        pose = cv.from_odometry(m)
        assert pose[:2].tolist() == x[:2].tolist()
        assert math.isclose(math.cos(pose[2]), math.cos(x[2]), abs_tol=1e-12)
        assert math.isclose(math.sin(pose[2]), math.sin(x[2]), abs_tol=1e-12)
    moved = [(a, b) for a, b in consecutive_pairs(states) if np.any(a != b)]
    assert moved and all(b[2] - a[2] == pytest.approx(-0.4 * TS, abs=1e-12) for a, b in moved)


def test_rk4_follows_the_exact_arc_where_euler_is_first_order(probe):
    model = get_model('unicycle', ts=TS)
    v, w = 1.0, 2.0

    def arc(x):
        """Exact unicycle motion over ts with constant (v, w)."""
        th = x[2] + w * TS
        return np.array([x[0] + v / w * (math.sin(th) - math.sin(x[2])),
                         x[1] - v / w * (math.cos(th) - math.cos(x[2])), th])

    states = probe.collect('state', JointState)
    cmd = probe.publisher('cmd', Float64MultiArray)
    params = {'model': 'unicycle', 'x0': [0.0, 0.0, 0.3], 'integrator': 'rk4', 'substeps': 4,
              'publish_clock': True}
    with NodeProcess('sim', params=params) as sim:
        probe.wait_for(lambda: states, START, 'a first state', alive=[sim])
        publish_until(probe, cmd, command([v, w]),
                      lambda: len([p for p in consecutive_pairs(states) if np.any(p[0] != p[1])])
                      >= 10, 'ten rk4 steps', sim)
    for a, b in [p for p in consecutive_pairs(states) if np.any(p[0] != p[1])]:
        euler = model.f(a, np.array([v, w]))
        np.testing.assert_allclose(b, arc(a), rtol=0, atol=1e-9)
        # Euler's local error is ~ v w ts^2 / 2 = 1e-4: far from the rk4 step.
        assert np.max(np.abs(b - euler)) > 1e-5


def test_namespace_moves_every_topic_and_service(probe):
    inside = probe.collect('/robot1/state', JointState)
    outside = probe.collect('/state', JointState)
    with NodeProcess('sim', params={'model': 'grimm'}, namespace='/robot1') as sim:
        probe.wait_for(lambda: len(inside) >= 5, START, 'states on /robot1/state', alive=[sim])
        reply = probe.call(Trigger, '/robot1/sim/reset', Trigger.Request())
        assert reply.success
        assert probe.node.count_subscribers('/robot1/cmd') == 1
        assert probe.node.count_subscribers('/cmd') == 0
    assert outside == []
    assert list(inside[0].name) == ['x1', 'x2']


@pytest.mark.parametrize('params, reason', [
    ({'model': 'unicycle', 'x0': [1.0]}, 'x0: length must be the state dimension n = 3'),
    ({'model': 'no_such_model'}, "sim: bad configuration: unknown model 'no_such_model': known"),
    ({'model': 'grimm', 'integrator': 'rk4'}, "integrator: 'rk4' needs a continuous-time"),
    ({'model': 'unicycle', 'ts': -0.1}, 'ts'),
    ({'publish_clock': True, 'use_sim_time': True}, 'use_sim_time: a real-time sim cannot'),
])
def test_a_bad_start_up_configuration_exits_with_the_reason(ros_env, params, reason):
    with NodeProcess('sim', params=params) as sim:
        assert sim.wait(START) == 2
    assert reason in sim.output()


def test_the_noise_seed_takes_effect_at_start_and_at_the_next_reset(probe):
    # Real time, no command (u_d = 0): each state is the previous plus the seeded noise, so the
    # run is the core Plant's stream for seed 3 (given at start; not the default 0), the new
    # seed changing nothing until ~/reset, which starts the stream of seed 5 from x0.
    model = get_model('unicycle', ts=TS)
    x0 = [0.0, 5.0, 0.0]
    states = probe.collect('state', JointState, OUTPUT_QOS)   # its history from state 0
    params = {'model': 'unicycle', 'x0': x0, 'process_noise': 0.01, 'seed': 3}
    with NodeProcess('sim', params=params) as sim:
        probe.wait_for(lambda: len(states) >= 10, START, 'ten noisy states', alive=[sim])
        assert probe.set_parameters('/sim', {'seed': 5})[0].successful
        count = len(states)
        probe.wait_for(lambda: len(states) >= count + 10, SOON, 'ten more states', alive=[sim])
        probe.call(Trigger, '/sim/reset', Trigger.Request())
        count = len(states)
        probe.wait_for(lambda: len(states) >= count + 20, SOON, 'states after the reset',
                       alive=[sim])
    positions = [list(m.position) for m in states]
    starts = [k for k, x in enumerate(positions) if x == x0]
    assert starts[0] == 0 and len(starts) == 2, 'x0 exactly at the start and after the reset'

    def stream(seed, count):
        plant = Plant(model, x0, process_noise=0.01, seed=seed)
        return [x0] + [plant.step([0.0, 0.0]).tolist() for _ in range(count - 1)]

    reset = starts[1]
    assert positions[:reset] == stream(3, reset) != stream(0, reset)
    assert positions[reset:] == stream(5, len(positions) - reset)
