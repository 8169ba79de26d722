"""Tracking a reference r(t): interpolation, paths, and Algorithm 1 against r(t_k + M ts)."""

import math

from gradnmpc_ros import closed_loop, get_model, GradientNMPC, PAPER_EXAMPLES
from gradnmpc_ros.core.reference import (MAX_REFERENCE_POINTS, path_reference, Reference,
                                         wrap_angles)
import numpy as np
import pytest

TS = 0.01


def unicycle():
    return get_model('unicycle', ts=TS)


def line(speed=0.5, heading=0.3, duration=4.0, feedforward=True):
    """Return a straight line at constant speed from the origin, with its inputs (v, 0)."""
    times = np.arange(0.0, duration + TS / 2, TS)
    states = np.column_stack([speed * times * math.cos(heading),
                              speed * times * math.sin(heading),
                              np.full_like(times, heading)])
    inputs = np.column_stack([np.full_like(times, speed), np.zeros_like(times)])
    return Reference(unicycle(), times, states, inputs if feedforward else None)


def euler_circle(speed=0.5, radius=1.0, duration=6.0):
    """
    Return a circle the Euler model (2) follows exactly under the input (v, v / R).

    Under (v, omega) held, theta_k = omega k ts and the Euler steps ts v (cos, sin)(theta_k) are
    the chords of a circle of radius rho = v ts / (2 sin(omega ts / 2)): the points are
    rho (sin(theta_k - omega ts / 2), -cos(theta_k - omega ts / 2)), in closed form.
    """
    omega = speed / radius
    times = np.arange(0.0, duration + TS / 2, TS)
    theta = omega * times
    rho = speed * TS / (2.0 * math.sin(omega * TS / 2.0))
    states = np.column_stack([rho * np.sin(theta - omega * TS / 2.0),
                              -rho * np.cos(theta - omega * TS / 2.0), theta])
    inputs = np.column_stack([np.full_like(times, speed), np.full_like(times, omega)])
    return Reference(unicycle(), times, states, inputs), (speed, omega)


@pytest.mark.parametrize('horizon', [5, 10])
def test_a_straight_line_with_its_inputs_is_tracked_exactly(horizon):
    reference = line()
    ctrl = GradientNMPC(unicycle(), horizon, initial_sequence='random')
    run = closed_loop(ctrl.model, ctrl, [0.0, 0.0, 0.3], 380, reference=reference)
    assert run.tracking_errors()[30:].max() < 1e-9
    np.testing.assert_allclose(run.inputs[30:], np.tile([0.5, 0.0], (350, 1)), atol=1e-9)


def test_on_the_line_the_feedforward_is_the_first_plan_and_no_tick_leaves_it():
    reference = line()
    ctrl = GradientNMPC(unicycle(), 10)
    run = closed_loop(ctrl.model, ctrl, [0.0, 0.0, 0.3], 100, reference=reference)
    assert run.tracking_errors().max() < 1e-12
    assert np.all(run.predicted_error_before < 1e-12)


@pytest.mark.parametrize('horizon', [5, 10, 20])
def test_a_straight_line_without_inputs_lags_by_v_ts_m_minus_1_over_2(horizon):
    # u~_k = u_d = 0 in the shift (9): at steady state the plan is v (M - j + 1) / M, j = 1..M
    # (each Newton step adds v / M to every entry), which reaches ts v (M + 1) / 2 ahead of x_k
    # while r(t_k + M ts) is ts v M ahead of r(t_k): the robot trails by v ts (M - 1) / 2.
    reference = line(feedforward=False, duration=5.0)
    ctrl = GradientNMPC(unicycle(), horizon, initial_sequence='random')
    run = closed_loop(ctrl.model, ctrl, [0.0, 0.0, 0.3], 450, reference=reference)
    np.testing.assert_allclose(run.tracking_errors()[300:450], 0.5 * TS * (horizon - 1) / 2,
                               rtol=1e-9)


@pytest.mark.parametrize('u_max', [None, [1.0, 2.0]])
@pytest.mark.parametrize('offset', [(0.0, 0.0, 0.0), (0.1, -0.1, 0.2), (0.0, 0.0, 2 * math.pi)])
def test_a_circle_is_tracked_with_its_exact_inputs(u_max, offset):
    reference, exact = euler_circle()
    ctrl = GradientNMPC(unicycle(), 10, u_max=u_max, initial_sequence='random')
    x0 = reference.states[0] + offset
    run = closed_loop(ctrl.model, ctrl, x0, 600, reference=reference)
    assert run.tracking_errors()[300:].max() < 1e-9
    np.testing.assert_allclose(run.inputs[300:], np.tile(exact, (300, 1)), atol=1e-9)
    # the tick's state error is the tracking error |x_k - r(t_k)| (angles modulo 2 pi)
    np.testing.assert_allclose(run.state_error, run.tracking_errors()[:-1], rtol=1e-12,
                               atol=1e-15)


SET_POINT_CASES = [(name, bounded) for name in sorted(PAPER_EXAMPLES) for bounded in (False, True)]


@pytest.mark.parametrize('name, bounded', SET_POINT_CASES)
@pytest.mark.parametrize('points', [1, 3])
def test_a_constant_reference_is_the_set_point_tick_for_tick(name, bounded, points):
    example = PAPER_EXAMPLES[name]
    model = get_model(name)
    goal = np.zeros(model.state_dim)
    if name == 'unicycle':
        goal = np.array([0.2, -0.1, 0.1])
    u_max = example.u_max if bounded and example.u_max else None

    def controller(**kwargs):
        return GradientNMPC(model, example.horizon, u_max=u_max, seed=3,
                            initial_sequence=example.initial_sequence, **kwargs)

    plain = closed_loop(model, controller(goal=goal), example.x0, 250)
    reference = Reference(model, np.linspace(0.0, 1.0, points), np.tile(goal, (points, 1)))
    tracked = closed_loop(model, controller(), example.x0, 250, reference=reference)
    assert np.array_equal(plain.states, tracked.states)
    assert np.array_equal(plain.inputs, tracked.inputs)
    assert np.array_equal(plain.predicted_error, tracked.predicted_error)
    assert np.array_equal(plain.state_error, tracked.state_error)


def test_step_without_times_follows_the_reference_clock_from_its_start():
    reference, _ = euler_circle(duration=2.0)
    model = unicycle()
    shifted = Reference(model, reference.times + 3.0, reference.states, reference.inputs)
    by_loop = closed_loop(model, GradientNMPC(model, 10), reference.states[0] + 0.05, 120,
                          reference=shifted)
    ctrl = GradientNMPC(model, 10)
    ctrl.reference = shifted
    x, commands = by_loop.states[0], []
    for k in range(120):
        commands.append(ctrl.step(x))
        assert ctrl.last.reference_time == 3.0 + k * TS
        x = model.f(x, commands[-1])
    assert np.array_equal(np.array(commands), by_loop.inputs)


def test_with_delay_the_plan_aims_at_r_t_plus_d_plus_m_ts():
    reference = line(duration=5.0)
    ctrl = GradientNMPC(unicycle(), 10, initial_sequence='random')
    run = closed_loop(ctrl.model, ctrl, [0.0, 0.0, 0.3], 400, reference=reference, delay=3)
    assert run.tracking_errors()[100:].max() < 1e-9


def test_after_its_end_the_reference_is_the_goal_where_the_robot_parks():
    reference = line(duration=1.0)
    ctrl = GradientNMPC(unicycle(), 10, initial_sequence='random')
    run = closed_loop(ctrl.model, ctrl, [0.0, 0.0, 0.3], 400, reference=reference)
    np.testing.assert_allclose(run.states[-1], reference.states[-1], atol=1e-9)
    np.testing.assert_allclose(run.inputs[-1], 0.0, atol=1e-9)
    assert np.array_equal(run.reference[-1], reference.states[-1])


# -- the reference itself ------------------------------------------------------------------

def test_states_are_interpolated_linearly_and_held_before_and_after():
    model = get_model('double_chain')
    times = [1.0, 2.0, 4.0]
    states = [[0.0, 1.0, 2.0, 3.0, 4.0], [2.0, 2.0, 2.0, 2.0, 2.0], [6.0, 0.0, 0.0, 0.0, 0.0]]
    reference = Reference(model, times, states)
    np.testing.assert_allclose(reference.state(1.25), [0.5, 1.25, 2.0, 2.75, 3.5])
    np.testing.assert_allclose(reference.state(3.0), [4.0, 1.0, 1.0, 1.0, 1.0])
    assert reference.state(0.0).tolist() == states[0]
    assert reference.state(9.0).tolist() == states[2]
    assert reference.feedforward(1.5) is None


def test_feedforward_inputs_are_held_from_their_time_and_end_at_the_last():
    model = unicycle()
    reference = Reference(model, [0.0, 1.0, 2.0], np.zeros((3, 3)),
                          [[1.0, 0.0], [0.5, 0.2], [9.0, 9.0]])
    assert reference.feedforward(-1.0).tolist() == [1.0, 0.0]
    assert reference.feedforward(0.99).tolist() == [1.0, 0.0]
    assert reference.feedforward(1.0).tolist() == [0.5, 0.2]
    assert reference.feedforward(2.0) is None


def test_angles_are_unwrapped_before_interpolation():
    model = unicycle()
    reference = Reference(model, [0.0, 1.0, 2.0], [[0, 0, 3.0], [1, 0, -3.0], [2, 0, 3.0]])
    # -3.0 follows 3.0 the short way round, through pi, not through 0
    np.testing.assert_allclose(reference.states[:, 2], [3.0, 2 * math.pi - 3.0, 3.0])
    np.testing.assert_allclose(reference.state(0.5)[2], math.pi)
    chain = Reference(get_model('double_chain'), [0.0, 1.0],
                      [[0, 0, 3.0, 0, 0], [0, 0, -3.0, 0, 0]])
    assert chain.state(0.5)[2] == 0.0  # no angles in the chain


def test_wrap_angles_takes_angle_errors_modulo_two_pi_and_keeps_small_ones_exact():
    error = np.array([[7.0, 0.1 + 4 * math.pi, -3.5], [1e-17, 0.3, 3.0]])
    wrapped = wrap_angles(error, (1, 2))
    np.testing.assert_allclose(wrapped[0], [7.0, 0.1, 2 * math.pi - 3.5])
    assert wrapped[1].tolist() == [1e-17, 0.3, 3.0]


# -- paths for the unicycle -----------------------------------------------------------------

def test_a_straight_path_is_timed_by_its_arc_length_with_the_path_heading():
    reference = path_reference(unicycle(), [[0.0, 0.0], [3.0, 4.0]], speed=0.5, resolution=0.1)
    assert len(reference) == 51
    np.testing.assert_allclose(reference.end_time, 5.0 / 0.5)
    np.testing.assert_allclose(np.diff(reference.times), 0.2)
    np.testing.assert_allclose(reference.states[:, 2], math.atan2(4.0, 3.0))
    np.testing.assert_allclose(reference.inputs[:-1], np.tile([0.5, 0.0], (50, 1)), atol=1e-12)


@pytest.mark.parametrize('radius, expected_speed', [(2.0, 0.5), (0.2, 0.8 * 2.0 * 0.2)])
def test_a_circle_path_slows_to_the_omega_bound_times_its_radius(radius, expected_speed):
    # the speed on a circle of radius R is min(speed, f omega_max R), f = bound_fraction = 0.8
    angles = np.linspace(0.0, 2 * math.pi, 721)
    poses = radius * np.column_stack([np.sin(angles), 1.0 - np.cos(angles)])
    reference = path_reference(unicycle(), poses, speed=0.5, u_max=[1.0, 2.0], resolution=1.0)
    speeds, rates = reference.inputs[1:-2, 0], reference.inputs[1:-2, 1]
    np.testing.assert_allclose(speeds, expected_speed, rtol=1e-3)
    np.testing.assert_allclose(rates, expected_speed / radius, rtol=1e-3)
    assert np.all(np.abs(reference.inputs[:, 1]) <= 0.8 * 2.0 * (1 + 1e-12))


def test_with_an_acceleration_limit_the_speed_brakes_before_a_tight_curve():
    # a 1 m straight, then a quarter circle of radius 0.1 m (speed cap 0.8 * 2 * 0.1 = 0.16):
    # the speed of consecutive pieces changes by at most accel (dt_i + dt_{i+1}) / 2
    arc = np.linspace(0.0, math.pi / 2, 50)
    poses = np.vstack([[[0.0, 0.0]], np.column_stack([1.0 + 0.1 * np.sin(arc),
                                                      0.1 - 0.1 * np.cos(arc)])])
    reference = path_reference(unicycle(), poses, speed=0.5, u_max=[1.0, 2.0], accel=0.5,
                               resolution=0.005)
    speeds, durations = reference.inputs[:-1, 0], np.diff(reference.times)
    allowed = 0.5 * (durations[:-1] + durations[1:]) / 2
    assert np.all(np.abs(np.diff(speeds)) <= allowed * 1.001 + 1e-9)
    assert speeds.max() > 0.45 and speeds[-20:].max() <= 0.16 * 1.001


def test_a_square_path_stops_and_turns_in_place_at_each_corner():
    corners = [[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]
    reference = path_reference(unicycle(), corners, speed=0.5, u_max=[1.0, 2.0],
                               resolution=0.25)
    turning = reference.inputs[:, 0] == 0.0
    assert np.count_nonzero(turning[:-1]) == 3  # three corners between four sides
    np.testing.assert_allclose(reference.inputs[:-1][turning[:-1], 1], 1.6)
    # four sides at 0.5 m/s and three quarter turns at 1.6 rad/s
    np.testing.assert_allclose(reference.end_time, 4 / 0.5 + 3 * (math.pi / 2) / 1.6)
    np.testing.assert_allclose(reference.states[-1], [0.0, 0.0, 1.5 * math.pi])


def test_the_last_pose_yaw_is_reached_by_a_final_turn():
    reference = path_reference(unicycle(), [[0, 0, 0.0], [1, 0, -1.0]], speed=0.5,
                               u_max=[1.0, 2.0])
    np.testing.assert_allclose(reference.states[-1], [1.0, 0.0, -1.0])
    np.testing.assert_allclose(reference.end_time - reference.times[-2], 1.0 / 1.6)


def test_an_acceleration_limit_gives_the_trapezoid_times():
    # from rest to rest on a line of length L at most v and a: L / v + v / a
    reference = path_reference(unicycle(), [[0, 0], [2, 0]], speed=0.5, accel=0.25,
                               resolution=0.001)
    np.testing.assert_allclose(reference.end_time, 2 / 0.5 + 0.5 / 0.25, rtol=1e-3)
    assert reference.inputs[:, 0].max() <= 0.5


def test_a_path_of_one_pose_is_a_goal():
    reference = path_reference(unicycle(), [[1.0, 2.0, 0.5]], speed=0.5)
    assert len(reference) == 1
    assert reference.goal.tolist() == [1.0, 2.0, 0.5]


# -- bad input ------------------------------------------------------------------------------

GOOD_TIMES = [0.0, 1.0]
GOOD_STATES = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
BAD_REFERENCES = [
    ('nan state', GOOD_TIMES, [[0, 0, 0], [math.nan, 0, 0]], None, 'NaN or infinite'),
    ('inf time', [0.0, math.inf], GOOD_STATES, None, 'NaN or infinite'),
    ('huge state', GOOD_TIMES, [[0, 0, 0], [2e9, 0, 0]], None, r'beyond \+-1e\+09'),
    ('equal times', [0.0, 0.0], GOOD_STATES, None, r'times\[1\] = 0 follows times\[0\] = 0'),
    ('decreasing times', [1.0, 0.5], GOOD_STATES, None, 'times must increase'),
    ('state size', GOOD_TIMES, [[0, 0], [1, 0]], None, r'shape \(2, 2\), expected \(2, 3\)'),
    ('state count', [0.0, 1.0, 2.0], GOOD_STATES, None, r'expected \(3, 3\)'),
    ('input size', GOOD_TIMES, GOOD_STATES, [[0.0], [0.0]], r'inputs have shape \(2, 1\)'),
    ('no points', [], np.zeros((0, 3)), None, 'no points'),
    ('times not 1-D', [[0.0, 1.0]], GOOD_STATES, None, 'times must have 1 dimension'),
    ('not numbers', ['a', 'b'], GOOD_STATES, None, 'times are not numbers'),
    ('too many', np.arange(MAX_REFERENCE_POINTS + 1.0),
     np.zeros((MAX_REFERENCE_POINTS + 1, 3)), None, '100001 points, at most 100000'),
]


@pytest.mark.parametrize('times, states, inputs, message',
                         [case[1:] for case in BAD_REFERENCES],
                         ids=[case[0] for case in BAD_REFERENCES])
def test_a_bad_reference_is_refused_with_one_line(times, states, inputs, message):
    with pytest.raises(ValueError, match=message) as info:
        Reference(unicycle(), times, states, inputs)
    assert str(info.value).startswith('reference refused: ')
    assert '\n' not in str(info.value)


def test_a_reference_outside_the_model_domain_is_refused():
    with pytest.raises(ValueError, match=r'states\[1\] .* outside the domain'):
        Reference(get_model('satellite'), GOOD_TIMES, [[0, 0, 0], [0.8, 0.8, 0.0]])


def test_the_controller_refuses_a_reference_of_another_model_and_keeps_its_own():
    ctrl = GradientNMPC(unicycle(), 10)
    ctrl.reference = line()
    chain = Reference(get_model('double_chain'), [0.0], [[0.0] * 5])
    with pytest.raises(ValueError, match="built for model 'double_chain'"):
        ctrl.reference = chain
    with pytest.raises(ValueError, match='a Reference or None'):
        ctrl.reference = [[0.0, 0.0, 0.0]]
    assert ctrl.reference.model_name == 'unicycle'
    with pytest.raises(ValueError, match='reference time t must be finite'):
        ctrl.step([0.0, 0.0, 0.0], t=math.nan)


BAD_PATHS = [
    ('speed', {'poses': [[0, 0], [1, 0]], 'speed': 0.0}, 'speed must be positive'),
    ('shape', {'poses': [[0, 0, 0, 0]], 'speed': 1.0}, r'shape \(1, 4\)'),
    ('nan', {'poses': [[0, 0], [math.nan, 0]], 'speed': 1.0}, 'NaN or infinite'),
    ('fraction', {'poses': [[0, 0]], 'speed': 1.0, 'bound_fraction': 1.5}, r'in \(0, 1\]'),
    ('too many', {'poses': np.zeros((MAX_REFERENCE_POINTS + 1, 2)), 'speed': 1.0}, 'at most'),
]


@pytest.mark.parametrize('kwargs, message', [case[1:] for case in BAD_PATHS],
                         ids=[case[0] for case in BAD_PATHS])
def test_a_bad_path_is_refused_with_one_line(kwargs, message):
    with pytest.raises(ValueError, match=message):
        path_reference(unicycle(), **kwargs)


def test_a_path_is_for_the_unicycle_only():
    with pytest.raises(ValueError, match="not model 'double_chain'"):
        path_reference(get_model('double_chain'), [[0, 0]], speed=1.0)


def test_a_user_model_names_its_angle_states_and_they_are_unwrapped():
    from gradnmpc_ros import UserModel
    from gradnmpc_ros.core.models import ModelError

    class Pendulum:
        state_dim, input_dim, angular_states = 2, 1, (0,)

        def f(self, x, u):
            return np.array([x[0] + 0.01 * x[1], x[1] + 0.01 * u[0]])

    model = UserModel(Pendulum(), 'pendulum')
    assert model.angular_states == (0,)
    reference = Reference(model, [0.0, 1.0], [[3.0, 0.0], [-3.0, 0.0]])
    np.testing.assert_allclose(reference.state(0.5), [math.pi, 0.0])
    Pendulum.angular_states = (2,)
    with pytest.raises(ModelError, match=r'angular_states must be state indices 0..1'):
        UserModel(Pendulum(), 'pendulum')
