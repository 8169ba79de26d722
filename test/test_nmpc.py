"""Algorithm 1: sensitivity matrix, update (12), Armijo rule, shift, settings and bad input."""

import time
import warnings

from gradnmpc_ros import (closed_loop, get_model, GradientNMPC, PAPER_EXAMPLES, Saturation,
                          sensitivity_matrix, UserModel)
from gradnmpc_ros.core import kernels
from gradnmpc_ros.core.models import Model
import numpy as np
import pytest


class Linear(Model):
    """x+ = A x + B u, a controllable LTI system in companion form."""

    name = 'linear'
    state_labels = ('a', 'b', 'c')
    input_labels = ('u',)
    has_continuous = False
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.5, -1.2, 1.3]])
    B = np.array([[0.0], [0.0], [1.0]])

    def f(self, x, u):
        return np.asarray(x) @ self.A.T + np.asarray(u) @ self.B.T

    def jacobians(self, x, u):
        batch = np.broadcast_shapes(np.shape(x)[:-1], np.shape(u)[:-1])
        return (np.broadcast_to(self.A, batch + (3, 3)).copy(),
                np.broadcast_to(self.B, batch + (3, 1)).copy())


@pytest.mark.parametrize('name', sorted(PAPER_EXAMPLES))
def test_sensitivity_matrix_matches_finite_differences_of_the_rollout(name):
    model = get_model(name)
    rng = np.random.default_rng(5)
    horizon = 6
    x = np.asarray(PAPER_EXAMPLES[name].x0, dtype=float)
    inputs = rng.normal(0.0, 0.5, (horizon, model.input_dim))
    states = model.rollout(x, inputs)
    jac = sensitivity_matrix(*model.jacobians(states[:-1], inputs))
    assert jac.shape == (model.state_dim, horizon * model.input_dim)
    flat = inputs.ravel()
    h = 1e-6
    columns = []
    for i in range(flat.size):
        step = np.zeros_like(flat)
        step[i] = h
        plus = model.rollout(x, (flat + step).reshape(inputs.shape))[-1]
        minus = model.rollout(x, (flat - step).reshape(inputs.shape))[-1]
        columns.append((plus - minus) / (2 * h))
    np.testing.assert_allclose(jac, np.stack(columns, axis=1), rtol=1e-5, atol=1e-8)


def test_linear_system_with_horizon_n_and_full_step_is_dead_beat():
    model = Linear()
    ctrl = GradientNMPC(model, horizon=3, h0=1.0)
    x = np.array([1.0, -2.0, 0.5])
    for _ in range(3):
        x = model.f(x, ctrl.step(x))
    np.testing.assert_allclose(x, 0.0, atol=1e-9)
    assert ctrl.last.predicted_error < 1e-9


def test_newton_step_makes_the_linearized_error_vanish():
    model = Linear()
    ctrl = GradientNMPC(model, horizon=5)
    ctrl.step([1.0, 2.0, 3.0])
    assert ctrl.last.step_size == 1.0 and ctrl.last.halvings == 0
    assert ctrl.last.predicted_error < 1e-9 < ctrl.last.predicted_error_before


def test_first_block_is_applied_and_the_plan_shifted_with_u_d():
    model = get_model('double_chain')
    ctrl = GradientNMPC(model, horizon=4)
    x = np.array(PAPER_EXAMPLES['double_chain'].x0)
    u = ctrl.step(x)
    np.testing.assert_allclose(model.rollout(x, np.vstack([u, ctrl.plan[:-1]]))[-1],
                               ctrl.predicted_states[-1])
    np.testing.assert_array_equal(ctrl.plan[-1], model.equilibrium_input)
    assert ctrl.predicted_states.shape == (5, 5)


def test_armijo_halves_until_the_predicted_error_decreases():
    model = get_model('satellite')
    ctrl = GradientNMPC(model, horizon=2, h0=64.0)
    ctrl.step([0.1, 0.1, 0.707])
    last = ctrl.last
    assert last.step_size == 64.0 / 2 ** last.halvings
    assert last.halvings >= 1 and last.predicted_error < last.predicted_error_before


def test_below_h_min_the_step_is_zero_and_the_tick_runs_open_loop():
    model = get_model('unicycle')
    ctrl = GradientNMPC(model, horizon=5, initial_sequence='zeros')
    ctrl.step([0.0, 0.0, 0.0])
    assert ctrl.last.predicted_error_before == 0.0
    assert ctrl.last.open_loop and ctrl.last.step_size == 0.0 and ctrl.last.halvings == 20


def test_error_tolerance_skips_the_futile_search():
    model = get_model('unicycle')
    ctrl = GradientNMPC(model, horizon=5, error_tolerance=1e-9)
    ctrl.step([0.0, 0.0, 0.0])
    assert ctrl.last.skipped and not ctrl.last.open_loop and ctrl.last.halvings == 0
    assert np.isnan(ctrl.last.sigma_min)


def test_rank_deficient_d_with_more_states_than_inputs_still_steps():
    model = get_model('grimm')
    ctrl = GradientNMPC(model, horizon=1)
    ctrl.step([5.0, 10.0])
    assert ctrl.last.sigma_min == 0.0
    assert ctrl.last.predicted_error < ctrl.last.predicted_error_before


@pytest.mark.parametrize('refinement', ['newton', 'steepest_descent', 'levenberg_marquardt'])
def test_every_refinement_decreases_the_predicted_error(refinement):
    model = get_model('double_chain')
    ctrl = GradientNMPC(model, horizon=10, refinement=refinement)
    ctrl.step(PAPER_EXAMPLES['double_chain'].x0)
    assert ctrl.last.predicted_error < ctrl.last.predicted_error_before


def test_random_initial_sequence_is_seeded_and_bounded_by_the_state_error():
    model = get_model('unicycle')
    plans = []
    for _ in range(2):
        ctrl = GradientNMPC(model, horizon=10, initial_sequence='random', seed=7,
                            initial_scale=0.1, h0=1e-9, h_min=1e-9)
        ctrl._sequence = ctrl._initial(np.array([0.0, 5.0, 0.0]))
        plans.append(ctrl.plan)
    np.testing.assert_array_equal(plans[0], plans[1])
    assert np.all(np.linalg.norm(plans[0], axis=1) <= 0.1 * 5.0)
    assert np.linalg.norm(plans[0]) > 0.0


def test_reset_restarts_the_seeded_sequence():
    model = get_model('unicycle')
    ctrl = GradientNMPC(model, horizon=10, initial_sequence='random', seed=3)
    first = ctrl.step([0.0, 5.0, 0.0])
    ctrl.step([0.1, 5.0, 0.0])
    ctrl.reset()
    assert ctrl.last is None and ctrl.predicted_states is None and ctrl.plan is None
    np.testing.assert_array_equal(ctrl.step([0.0, 5.0, 0.0]), first)


def test_horizon_change_keeps_the_start_of_the_plan():
    model = get_model('double_chain')
    ctrl = GradientNMPC(model, horizon=10)
    ctrl.step(PAPER_EXAMPLES['double_chain'].x0)
    plan = ctrl.plan
    ctrl.horizon = 14
    np.testing.assert_array_equal(ctrl.plan[:10], plan)
    np.testing.assert_array_equal(ctrl.plan[10:], 0.0)
    ctrl.horizon = 4
    np.testing.assert_array_equal(ctrl.plan, plan[:4])
    ctrl.step(PAPER_EXAMPLES['double_chain'].x0)
    assert ctrl.predicted_states.shape == (5, 5)


def test_u_max_change_keeps_the_planned_inputs_inside_the_new_bound():
    model = get_model('double_chain')
    ctrl = GradientNMPC(model, horizon=10, u_max=[2.0, 2.0, 2.0])
    ctrl.step(PAPER_EXAMPLES['double_chain'].x0)
    plan = ctrl.plan
    ctrl.u_max = [5.0, 5.0, 5.0]
    np.testing.assert_allclose(ctrl.plan, plan, rtol=1e-9, atol=1e-12)
    ctrl.u_max = [1.0, 1.0, 1.0]
    assert np.all(np.abs(ctrl.plan) < 1.0)
    ctrl.u_max = None
    assert ctrl.u_max is None and np.all(np.abs(ctrl.plan) < 1.0)


def test_goal_change_applies_at_the_next_step():
    model = get_model('double_chain')
    ctrl = GradientNMPC(model, horizon=10)
    ctrl.goal = [1.0, 0.0, 0.0, 0.0, 0.0]
    ctrl.step(np.zeros(5))
    assert ctrl.last.state_error == pytest.approx(1.0)
    np.testing.assert_allclose(ctrl.predicted_states[-1], ctrl.goal, atol=1e-9)


def test_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError, match='horizn'):
        GradientNMPC(get_model('unicycle'), horizn=3)


@pytest.mark.parametrize('kwargs, match', [
    ({'horizon': 0}, 'horizon must be an integer >= 1'),
    ({'horizon': 2.5}, 'horizon must be an integer'),
    ({'horizon': 'ten'}, 'horizon must be a number'),
    ({'u_max': [0.3]}, '1 values, the model has 2'),
    ({'u_max': [0.3, 0.3, 0.3]}, '3 values'),
    ({'u_max': [0.3, -1.0]}, 'positive'),
    ({'u_max': 0.0}, 'positive'),
    ({'goal': [0.0, 0.0]}, r'goal has shape \(2,\)'),
    ({'goal': [0.0, np.nan, 0.0]}, 'goal is not finite'),
    ({'refinement': 'bfgs'}, 'refinement must be one of newton'),
    ({'initial_sequence': 'ones'}, 'initial_sequence must be one of'),
    ({'h0': 0.0}, 'h0 must be a positive'),
    ({'h_min': -1.0}, 'h_min must be a positive'),
    ({'error_tolerance': -1e-3}, 'error_tolerance must be'),
])
def test_bad_settings_raise_value_errors_that_say_what_was_wrong(kwargs, match):
    settings = {'horizon': 10, **kwargs}
    with pytest.raises(ValueError, match=match):
        GradientNMPC(get_model('unicycle'), **settings)


def test_goal_outside_the_domain_is_refused():
    with pytest.raises(ValueError, match='outside the domain'):
        GradientNMPC(get_model('satellite'), horizon=10, goal=[1.0, 1.0, 0.0])


@pytest.mark.parametrize('state, match', [
    ([0.0, 5.0], r'shape \(2,\)'),
    ([0.0, np.nan, 0.0], 'not finite'),
    ([np.inf, 0.0, 0.0], 'not finite'),
])
def test_bad_states_raise_and_leave_the_plan_untouched(state, match):
    ctrl = GradientNMPC(get_model('unicycle'), horizon=10, initial_sequence='random')
    ctrl.step([0.0, 5.0, 0.0])
    plan = ctrl.plan
    with pytest.raises(ValueError, match=match):
        ctrl.step(state)
    np.testing.assert_array_equal(ctrl.plan, plan)


def test_a_refused_setting_changes_nothing():
    ctrl = GradientNMPC(get_model('unicycle'), horizon=10, u_max=[1.0, 1.0])
    with pytest.raises(ValueError):
        ctrl.u_max = [1.0]
    with pytest.raises(ValueError):
        ctrl.horizon = -3
    np.testing.assert_array_equal(ctrl.u_max, [1.0, 1.0])
    assert ctrl.horizon == 10


def test_without_numba_the_numpy_reference_runs(monkeypatch):
    from gradnmpc_ros.core import kernels
    monkeypatch.setattr(kernels, 'available', lambda: False)
    ctrl = GradientNMPC(get_model('unicycle'), 10, initial_sequence='random')
    assert ctrl.backend == 'numpy'
    ctrl.step([0.0, 5.0, 0.0])
    assert ctrl.last.predicted_error < ctrl.last.predicted_error_before
    with pytest.raises(ValueError, match='numba missing'):
        GradientNMPC(get_model('unicycle'), 10, backend='numba')


def test_importing_the_package_does_not_import_numba_or_rclpy():
    import subprocess
    import sys
    code = 'import sys, gradnmpc_ros; print(sorted({"numba", "rclpy"} & set(sys.modules)))'
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip() == '[]'


def test_diagnostics_are_plain_python_numbers():
    ctrl = GradientNMPC(get_model('unicycle'), 10, initial_sequence='random')
    ctrl.step([0.0, 5.0, 0.0])
    kinds = {name: type(value) for name, value in ctrl.last._asdict().items()}
    assert kinds == {'predicted_error_before': float, 'predicted_error': float,
                     'state_error': float, 'step_size': float, 'halvings': int,
                     'sigma_min': float, 'open_loop': bool, 'skipped': bool,
                     'compute_time': float, 'reseeded': str, 'delay_steps': int,
                     'reference_time': float}


# -- the refinements of step 1 against independent formulas -------------------------------------

def linear_sensitivity(horizon):
    """D = [A^{M-1} B | ... | A B | B] of the Linear model by matrix powers, not by eq. (13)."""
    power = np.linalg.matrix_power
    return np.hstack([power(Linear.A, horizon - 1 - i) @ Linear.B for i in range(horizon)])


def refined_sequence(ctrl, u_now):
    """v_{k,M} of the tick just run: u_k = its first block, the plan holds the rest (9)."""
    return np.vstack([u_now, ctrl.plan[:-1]])


def expected_linear_step(refinement, jac, error, lm_damping):
    """Delta u of each refinement from its textbook formula (no code of nmpc.py)."""
    if refinement == 'newton':
        return -np.linalg.pinv(jac) @ error           # minimum-norm solution of (12)
    gradient = jac.T @ error
    if refinement == 'steepest_descent':
        # exact line minimum of |e - s D g| over s: the Cauchy step
        scale = (error @ (jac @ gradient)) / np.sum((jac @ gradient) ** 2)
        return -scale * gradient
    damping = lm_damping * np.linalg.svd(jac, compute_uv=False)[0] ** 2
    # argmin |e + D du|^2 + mu |du|^2, solved in input space
    return -np.linalg.solve(jac.T @ jac + damping * np.eye(jac.shape[1]), gradient)


@pytest.mark.parametrize('refinement', ['newton', 'steepest_descent', 'levenberg_marquardt'])
def test_each_refinement_takes_its_own_step_on_a_linear_system(refinement):
    horizon, x0 = 6, np.array([1.0, -2.0, 0.5])
    ctrl = GradientNMPC(Linear(), horizon, refinement=refinement, lm_damping=0.3)
    jac = linear_sensitivity(horizon)
    error = np.linalg.matrix_power(Linear.A, horizon) @ x0   # zero inputs, x_d = 0
    step = expected_linear_step(refinement, jac, error, 0.3)
    u_now = ctrl.step(x0)
    assert ctrl.last.step_size == 1.0 and ctrl.last.halvings == 0
    np.testing.assert_allclose(refined_sequence(ctrl, u_now).ravel(), step, rtol=1e-9,
                               atol=1e-12)
    assert ctrl.last.predicted_error_before == pytest.approx(np.linalg.norm(error), rel=1e-12)
    assert ctrl.last.predicted_error == pytest.approx(np.linalg.norm(error + jac @ step),
                                                      rel=1e-7, abs=1e-12)


def fd_sensitivity(model, x, sequence, sat=None, h=1e-6):
    """D = d phi_M / d v by central differences of the rollout (v = sequence, u = s(v))."""
    inputs = (lambda v: v) if sat is None else sat
    flat = sequence.ravel()
    columns = []
    for i in range(flat.size):
        step = np.zeros_like(flat)
        step[i] = h
        plus = model.rollout(x, inputs((flat + step).reshape(sequence.shape)))[-1]
        minus = model.rollout(x, inputs((flat - step).reshape(sequence.shape)))[-1]
        columns.append((plus - minus) / (2 * h))
    return np.stack(columns, axis=1)


def second_tick(name, horizon, refinement='newton', u_max=None, **kwargs):
    """
    Run two ticks; return (model, x1, v0, v1, ctrl) with v0 the sequence tick 2 started from.

    The first tick only makes a generic, non-zero sequence; everything is read through the
    public plan (physical inputs, mapped back to the planning variable v when bounded).
    """
    model = get_model(name)
    example = PAPER_EXAMPLES[name]
    ctrl = GradientNMPC(model, horizon, u_max=u_max, refinement=refinement,
                        initial_sequence='random', seed=4, **kwargs)
    x0 = np.asarray(example.x0, dtype=float)
    x1 = model.f(x0, ctrl.step(x0))
    sat = None if u_max is None else Saturation(u_max, model.input_dim)
    to_v = (lambda u: u) if sat is None else sat.inverse
    v0 = to_v(ctrl.plan)
    u1 = ctrl.step(x1)
    v1 = to_v(refined_sequence(ctrl, u1))
    return model, x1, v0, v1, ctrl, sat


@pytest.mark.parametrize('refinement', ['newton', 'steepest_descent', 'levenberg_marquardt'])
@pytest.mark.parametrize('u_max', [None, [20.0, 15.0]])
def test_the_step_direction_matches_finite_differences_on_the_unicycle(refinement, u_max):
    model, x1, v0, v1, ctrl, sat = second_tick('unicycle', 5, refinement, u_max,
                                               lm_damping=0.05)
    jac = fd_sensitivity(model, x1, v0, sat)
    error = model.rollout(x1, v0 if sat is None else sat(v0))[-1]
    expected = expected_linear_step(refinement, jac, error, 0.05)
    h = ctrl.last.step_size
    assert h >= 0.125
    np.testing.assert_allclose((v1 - v0).ravel() / h, expected, rtol=1e-4,
                               atol=1e-5 * np.abs(expected).max())


@pytest.mark.parametrize('name, horizon', [('unicycle', 5), ('double_chain', 4),
                                           ('satellite', 3), ('grimm', 4)])
@pytest.mark.parametrize('refinement', ['newton', 'steepest_descent', 'levenberg_marquardt'])
def test_sigma_min_is_the_smallest_singular_value_of_d(name, horizon, refinement):
    model, x1, v0, _, ctrl, sat = second_tick(name, horizon, refinement)
    assert model.state_dim <= model.input_dim * horizon
    singular = np.linalg.svd(fd_sensitivity(model, x1, v0), compute_uv=False)
    assert singular[-1] < 0.9 * singular[0]
    assert ctrl.last.sigma_min == pytest.approx(singular[-1], rel=1e-5)


def test_sigma_min_of_a_bounded_plan_includes_the_saturation_slope():
    model, x1, v0, _, ctrl, sat = second_tick('satellite', 3, u_max=[0.5, 0.5])
    singular = np.linalg.svd(fd_sensitivity(model, x1, v0, sat), compute_uv=False)
    unbounded = np.linalg.svd(fd_sensitivity(model, x1, sat(v0)), compute_uv=False)
    assert abs(singular[-1] - unbounded[-1]) > 1e-3 * unbounded[-1]
    assert ctrl.last.sigma_min == pytest.approx(singular[-1], rel=1e-5)


# -- the random initial sequence u_d + a n_j, a = initial_scale |x0 - x_d| ------------------------

def initial_sequence(x0, goal=None, initial_scale=0.1, seed=7, horizon=10):
    """u_{0,M} as applied: a huge error_tolerance skips the search, so v = u_{0,M}."""
    ctrl = GradientNMPC(get_model('unicycle'), horizon, goal=goal, initial_sequence='random',
                        seed=seed, initial_scale=initial_scale, error_tolerance=1e12)
    u_now = ctrl.step(x0)
    assert ctrl.last.skipped
    return refined_sequence(ctrl, u_now)


def test_random_initial_sequence_scales_with_the_distance_to_the_goal():
    base = initial_sequence([0.0, 5.0, 0.0])
    np.testing.assert_allclose(initial_sequence([0.0, 10.0, 0.0]), 2.0 * base, rtol=1e-12)
    np.testing.assert_allclose(initial_sequence([3.0, 4.0, 0.0]), base, rtol=1e-12)
    # the distance to x_d, not to the origin
    np.testing.assert_allclose(initial_sequence([1.0, 7.0, 0.5], goal=[1.0, 2.0, 0.5]), base,
                               rtol=1e-12)
    np.testing.assert_allclose(initial_sequence([0.0, 5.0, 0.0], initial_scale=0.3),
                               3.0 * base, rtol=1e-12)
    assert not np.any(initial_sequence([0.0, 5.0, 0.0], initial_scale=0.0))


def test_random_initial_sequence_fills_the_ball_of_radius_a():
    a = 0.1 * 5.0
    radii = np.linalg.norm(initial_sequence([0.0, 5.0, 0.0], horizon=200), axis=1) / a
    assert radii.max() <= 1.0 and radii.max() > 0.95 and radii.min() < 0.05
    assert 0.4 < radii.mean() < 0.6          # |n_j| uniform on [0, 1]


# -- user models (the non-batched line search) --------------------------------------------------

class PointwiseSatellite:
    """The satellite as a user would write it: one state at a time, no batching."""

    state_dim, input_dim = 3, 2

    def __init__(self):
        self._model = get_model('satellite')

    def f(self, x, u):
        return self._model.f(x, u)

    def jacobians(self, x, u):
        return self._model.jacobians(x, u)

    def in_domain(self, x):
        return self._model.in_domain(x)


def test_a_user_model_halves_like_the_built_in_one():
    user = UserModel(PointwiseSatellite(), 'pointwise_satellite')
    assert not user.batched
    results = []
    for model in (get_model('satellite'), user):
        ctrl = GradientNMPC(model, horizon=2, h0=64.0)
        u = ctrl.step([0.1, 0.1, 0.707])
        results.append((u, ctrl.plan, ctrl.last))
    (u_builtin, plan_builtin, last_builtin), (u_user, plan_user, last_user) = results
    assert last_user.halvings == last_builtin.halvings >= 2
    assert last_user.step_size == last_builtin.step_size
    np.testing.assert_allclose(u_user, u_builtin, rtol=1e-12)
    np.testing.assert_allclose(plan_user, plan_builtin, rtol=1e-12, atol=1e-15)


def test_a_user_model_closes_the_loop_like_the_built_in_one():
    user = UserModel(PointwiseSatellite(), 'pointwise_satellite')
    builtin = get_model('satellite')
    x0 = PAPER_EXAMPLES['satellite'].x0
    runs = [closed_loop(model, GradientNMPC(model, 10, h0=4.0, backend='numpy'), x0, 60)
            for model in (builtin, user)]
    assert runs[1].halvings.sum() > 0
    np.testing.assert_allclose(runs[1].states, runs[0].states, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(runs[1].halvings, runs[0].halvings)
    assert runs[1].errors()[-1] < 1e-9


# -- (10)-(12) in minimum norm where D is rank deficient, and the Armijo rule of Section III -----

@pytest.mark.parametrize('name, horizon, x0, h0', [
    ('satellite', 2, [0.1, 0.1, 0.707], 64.0),    # D = [B B]: rank 2 < n = 3 <= mM = 4
    ('double_chain', 4, [-5.0, 5.0, 10.0, -20.0, 8.0], 1.0),   # rank 3 < n = 5
    ('grimm', 1, [5.0, 10.0], 1.0),               # n = 2 > mM = 1: least squares
    ('grimm', 1, [5.0, 10.0], 3.0),
])
def test_the_step_is_the_pseudo_inverse_one_at_the_largest_h_that_decreases_the_error(
        name, horizon, x0, h0):
    model = get_model(name)
    x0 = np.asarray(x0, dtype=float)
    zeros = np.zeros((horizon, model.input_dim))
    error = model.rollout(x0, zeros)[-1]
    direction = -np.linalg.pinv(fd_sensitivity(model, x0, zeros)) @ error
    steps = [h0 / 2 ** j * direction.reshape(zeros.shape) for j in range(21)]
    norms = [np.linalg.norm(model.rollout(x0, step)[-1]) for step in steps]
    expected = next(j for j, norm in enumerate(norms) if norm < np.linalg.norm(error))
    ctrl = GradientNMPC(model, horizon, h0=h0, reseed='off')
    u_now = ctrl.step(x0)
    assert ctrl.last.halvings == expected and ctrl.last.step_size == h0 / 2 ** expected
    assert ctrl.last.predicted_error == pytest.approx(norms[expected], rel=1e-6)
    np.testing.assert_allclose(refined_sequence(ctrl, u_now).ravel(),
                               h0 / 2 ** expected * direction, rtol=1e-6,
                               atol=1e-9 * np.abs(direction).max())
    if h0 > 1.0:
        assert expected >= 1


def test_the_defaults_are_the_documented_ones():
    ctrl = GradientNMPC(get_model('double_chain'), 10)
    assert (ctrl.h0, ctrl.h_min, ctrl.error_tolerance) == (1.0, 1e-6, 0.0)
    assert (ctrl.refinement, ctrl.initial_sequence, ctrl.seed) == ('newton', 'zeros', 0)
    assert (ctrl.initial_scale, ctrl.lm_damping) == (0.1, 1e-3)
    # backend 'auto': numba for a built-in model, unless GRADNMPC_BACKEND=numpy forces numpy
    assert ctrl.u_max is None and ctrl.backend == ('numpy' if kernels.forced_numpy() else 'numba')
    np.testing.assert_array_equal(ctrl.goal, np.zeros(5))


def test_configure_sets_either_step_size_alone_or_both_in_any_order():
    ctrl = GradientNMPC(get_model('grimm'), 1)
    ctrl.configure(h0=10.0, h_min=5.0)      # raising both: the new h_min exceeds the old h0
    assert (ctrl.h0, ctrl.h_min) == (10.0, 5.0)
    ctrl.configure(h0=20.0)
    assert (ctrl.h0, ctrl.h_min) == (20.0, 5.0)
    ctrl.configure(h_min=1e-3)
    assert (ctrl.h0, ctrl.h_min) == (20.0, 1e-3)
    with pytest.raises(ValueError, match='h_min'):
        ctrl.configure(h_min=30.0)
    assert (ctrl.h0, ctrl.h_min) == (20.0, 1e-3)


# -- re-seeding with the goal away from the origin (distances are to x_d, not to 0) -------------

def parked_unicycle(goal, ticks=150):
    """Return (model, controller, state): the unicycle driven to ``goal`` and parked there."""
    model = get_model('unicycle')
    ctrl = GradientNMPC(model, 10, goal=goal, initial_sequence='random', seed=2)
    x = np.array([0.0, 5.0, 0.0])
    for _ in range(ticks):
        x = model.f(x, ctrl.step(x))
    assert np.linalg.norm(x - goal) < 1e-9
    return model, ctrl, x


def test_a_robot_parked_at_its_goal_is_never_re_seeded():
    goal = np.array([1.0, 2.0, 0.5])
    model, ctrl, x = parked_unicycle(goal)
    for _ in range(100):
        x = model.f(x, ctrl.step(x))
        assert ctrl.last.reseeded == '' and np.linalg.norm(x - goal) < 1e-9


@pytest.mark.parametrize('push', [1.0, 0.1])
def test_a_push_or_a_new_goal_re_seeds_the_spent_plan_at_once(push):
    goal = np.array([1.0, 2.0, 0.5])
    model, ctrl, x = parked_unicycle(goal)
    ctrl.step(x + [0.0, push, 0.0])               # away from the prediction: a push
    assert ctrl.last.reseeded == 'spent plan'
    model, ctrl, x = parked_unicycle(goal)
    ctrl.goal = [1.0, 1.0, 0.5]
    ctrl.step(x)
    assert ctrl.last.reseeded == 'spent plan'


@pytest.mark.parametrize('refinement', ['newton', 'steepest_descent', 'levenberg_marquardt'])
def test_sigma_min_is_zero_when_d_has_more_rows_than_columns_and_not_when_square(refinement):
    ctrl = GradientNMPC(get_model('grimm'), 1, refinement=refinement)
    ctrl.step([5.0, 10.0])
    assert ctrl.last.sigma_min == 0.0                       # n = 2 > mM = 1
    model, x1, v0, _, ctrl, _ = second_tick('grimm', 2, refinement)   # n = mM = 2
    singular = np.linalg.svd(fd_sensitivity(model, x1, v0), compute_uv=False)
    assert ctrl.last.sigma_min == pytest.approx(singular[-1], rel=1e-5) and singular[-1] > 0.0


@pytest.mark.parametrize('refinement', ['newton', 'steepest_descent', 'levenberg_marquardt'])
def test_at_the_goal_every_refinement_runs_open_loop_without_error(refinement):
    ctrl = GradientNMPC(get_model('unicycle'), 5, refinement=refinement, h_min=2.0 ** -3)
    np.testing.assert_array_equal(ctrl.step([0.0, 0.0, 0.0]), [0.0, 0.0])
    # h = 1, 1/2, 1/4, 1/8: h_min itself is tried when h0 / h_min is a power of two
    assert ctrl.last.open_loop and ctrl.last.halvings == 4


@pytest.mark.parametrize('h_min, halvings', [(3.0, 0), (1.5, 1)])
def test_the_smallest_step_tried_is_h_min_itself(h_min, halvings):
    # Grimm from (5, 10) with h0 = 3: the full step fails, h = 1.5 decreases the error
    ctrl = GradientNMPC(get_model('grimm'), 1, h0=3.0, h_min=h_min)
    ctrl.step([5.0, 10.0])
    if halvings == 0:
        assert ctrl.last.open_loop and ctrl.last.step_size == 0.0 and ctrl.last.halvings == 1
    else:
        assert not ctrl.last.open_loop and ctrl.last.step_size == 1.5
        assert ctrl.last.halvings == halvings


def test_a_single_candidate_h0_equal_to_h_min_is_tried():
    ctrl = GradientNMPC(get_model('grimm'), 1, h0=1.5, h_min=1.5)
    ctrl.step([5.0, 10.0])
    assert not ctrl.last.open_loop and ctrl.last.step_size == 1.5 and ctrl.last.halvings == 0


@pytest.mark.parametrize('pending', [[[None, 0.0]], [[np.nan, 0.0]], [[0.0, np.inf]]])
def test_pending_inputs_that_are_missing_or_not_finite_are_refused_saying_so(pending):
    ctrl = GradientNMPC(get_model('unicycle'), 10, initial_sequence='random')
    with pytest.raises(ValueError) as caught:
        ctrl.step([0.0, 5.0, 0.0], pending)
    assert str(caught.value) == 'pending inputs must be finite'
    assert ctrl.plan is None


def test_pending_inputs_that_drive_the_model_out_of_range_are_refused_naming_the_model():
    # double chain: x2 = 1 + ts 1e308 = 1e306 after the first, then x3 += ts u1 x2 = inf
    ctrl = GradientNMPC(get_model('double_chain'), 10)
    with np.errstate(over='ignore'), pytest.raises(ValueError) as caught:
        ctrl.step(np.ones(5), [[1e308] * 3] * 2)
    assert str(caught.value) == ("model 'double_chain' predicted a non-finite state from "
                                 '[1.0, 1.0, 1.0, 1.0, 1.0] under the pending inputs')
    assert ctrl.plan is None


def test_a_single_pending_input_is_applied_once_through_the_model():
    model = get_model('grimm')
    ctrl, twin = GradientNMPC(model, 1), GradientNMPC(model, 1)
    ahead = model.f(np.array([5.0, 10.0]), [0.2])   # eq. (32): (x1 (1 - u), |x| u)
    np.testing.assert_allclose(ahead, [4.0, 0.2 * np.sqrt(125.0)], rtol=1e-15)
    np.testing.assert_array_equal(ctrl.step([5.0, 10.0], [0.2]), twin.step(ahead))
    assert ctrl.last.delay_steps == 1
    np.testing.assert_array_equal(ctrl.predicted_states[0], ahead)


def test_the_state_error_is_the_distance_to_the_goal_and_the_tick_time_is_measured():
    model = get_model('double_chain')
    goal = np.array([1.0, -2.0, 0.5, 0.0, 3.0])
    ctrl = GradientNMPC(model, 10, goal=goal)
    x = np.array([0.5, 1.0, -1.0, 2.0, 0.0])
    before = time.perf_counter()
    ctrl.step(x)
    elapsed = time.perf_counter() - before
    assert ctrl.last.state_error == pytest.approx(np.sqrt(0.25 + 9.0 + 2.25 + 4.0 + 9.0))
    assert 0.0 < ctrl.last.compute_time <= elapsed


def test_the_re_seeding_defaults_are_the_documented_ones():
    # README: reseed 'auto', threshold 0.001, a plan is spent within 1e-3 a of u_d
    ctrl = GradientNMPC(get_model('unicycle'), 10)
    assert (ctrl.reseed, ctrl.reseed_threshold, ctrl.reseed_spent) == ('auto', 1e-3, 1e-3)


@pytest.mark.parametrize('rcond, shown', [(0.0, '0.0'), (-1e-10, '-1e-10'), (np.inf, 'inf')])
def test_a_bad_rcond_is_refused_naming_it(rcond, shown):
    with pytest.raises(ValueError) as caught:
        GradientNMPC(get_model('unicycle'), 10, rcond=rcond)
    assert str(caught.value) == f'rcond must be a positive finite number (got {shown})'


def test_before_the_first_tick_and_after_a_reset_there_is_no_plan_and_no_diagnostics():
    ctrl = GradientNMPC(get_model('unicycle'), 10, initial_sequence='random')
    assert ctrl.last is None and ctrl.predicted_states is None and ctrl.plan is None
    ctrl.step([0.0, 5.0, 0.0])
    assert ctrl.last is not None and ctrl.predicted_states.shape == (11, 3)
    ctrl.reset()
    assert ctrl.last is None and ctrl.predicted_states is None and ctrl.plan is None


def test_a_plan_whose_prediction_overflows_is_refused_naming_the_model_and_state():
    # double chain from x2 = 1e150 with a random plan of amplitude a = 1e149: x3 reaches ~1e297
    # and |e|^2 leaves double precision
    ctrl = GradientNMPC(get_model('double_chain'), 10, initial_sequence='random')
    with np.errstate(over='ignore'), pytest.raises(ValueError) as caught:
        ctrl.step([0.0, 1e150, 0.0, 0.0, 0.0])
    assert str(caught.value) == ("model 'double_chain' predicted a non-finite state from "
                                 '[0.0, 1e+150, 0.0, 0.0, 0.0] under the current sequence')
    assert ctrl.plan is None and ctrl.last is None


@pytest.mark.parametrize('tolerance, skipped', [(5.0, True), (4.999, False)])
def test_the_search_is_skipped_when_the_predicted_error_is_at_or_below_the_tolerance(
        tolerance, skipped):
    # driftless: u = u_d = 0 holds the state, so |e_{k,M}| of the zero plan is |x - x_d| = 5
    ctrl = GradientNMPC(get_model('double_chain'), 10, error_tolerance=tolerance)
    ctrl.step([3.0, 4.0, 0.0, 0.0, 0.0])
    assert ctrl.last.predicted_error_before == 5.0
    assert ctrl.last.skipped is skipped and not ctrl.last.open_loop
    if skipped:
        assert (ctrl.last.step_size, ctrl.last.halvings) == (0.0, 0)
        assert ctrl.last.predicted_error == 5.0
    else:
        assert ctrl.last.step_size == 1.0 and ctrl.last.predicted_error < 5.0


@pytest.mark.parametrize('backend', ['numpy', 'numba'])
def test_candidates_whose_error_overflows_are_refused_without_warning(backend):
    # h0 = 1e100 on the double chain: the first candidates reach x3 ~ 1e198 (finite), whose
    # |e|^2 leaves double precision; they are refused and the halving goes on, silently
    ctrl = GradientNMPC(get_model('double_chain'), 10, h0=1e100, backend=backend)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        ctrl.step([1.0, 1.0, 1.0, 1.0, 1.0])
    assert ctrl.last.halvings > 300 and not ctrl.last.open_loop
    assert ctrl.last.predicted_error < ctrl.last.predicted_error_before


class Drift(Model):
    """x+ = x + ts (u - 1): u_d = 1 holds the state (a model whose u_d is not zero)."""

    name = 'drift'
    state_labels = ('x',)
    input_labels = ('u',)
    has_continuous = False

    @property
    def equilibrium_input(self):
        return np.ones(1)

    def f(self, x, u):
        return np.asarray(x, dtype=float) + self.ts * (np.asarray(u, dtype=float) - 1.0)

    def jacobians(self, x, u):
        batch = np.broadcast_shapes(np.shape(x)[:-1], np.shape(u)[:-1])
        return np.ones(batch + (1, 1)), np.full(batch + (1, 1), self.ts)


def test_a_plan_spent_onto_a_non_zero_u_d_is_re_seeded_after_a_push():
    model = Drift(ts=0.1)
    ctrl = GradientNMPC(model, 5, initial_sequence='random', seed=0)
    x = np.array([2.0])
    for _ in range(100):
        x = model.f(x, ctrl.step(x))
    assert abs(x[0]) < 1e-12 and np.max(np.abs(ctrl.plan - 1.0)) < 1e-9   # parked on u_d
    ctrl.step(x + 1.0)
    assert ctrl.last.reseeded == 'spent plan'


class Recomputing(GradientNMPC):
    """The same controller without the repeat shortcut: every tick runs Algorithm 1 in full."""

    def _tick_inputs(self, x, origin, delay):
        return None


def _life(ctrl, model, events, pending=None):
    """Run a scripted life; return every tick's (x, u, diagnostics without the time)."""
    x, rows = np.array([0.0, 5.0, 0.0]), []
    for k in range(events['ticks']):
        if k in events:
            kind, value = events[k]
            if kind == 'state':
                x = np.asarray(value, dtype=float)
            else:
                setattr(ctrl, kind, value)
        u = ctrl.step(x, pending)
        rows.append((x.tobytes(), u.tobytes(), ctrl.last._replace(compute_time=0.0),
                     ctrl.predicted_states.tobytes()))
        x = model.rollout(x, np.vstack([pending, u[None]]))[-1] if pending is not None \
            else model.f(x, u)
    return rows


LIFE = {'ticks': 260, 40: ('goal', [0.0, 1.0, 0.0]), 80: ('error_tolerance', 1e-6),
        100: ('error_tolerance', 0.0), 120: ('state', [0.5, 0.0, 0.2]),
        170: ('h0', 0.5), 190: ('u_max', [0.8, 0.8]), 230: ('goal', [0.0, 0.0, 0.0])}


@pytest.mark.parametrize('pending', [None, [[0.0, 0.0]]])
def test_a_repeated_tick_gives_exactly_what_recomputing_it_gives(pending):
    # A parked unicycle repeats its tick; goals, settings and a push then change the inputs.
    model = get_model('unicycle', ts=0.01)
    settings = {'initial_sequence': 'random', 'seed': 3}
    fast = _life(GradientNMPC(model, 10, **settings), model, LIFE, pending)
    full = _life(Recomputing(model, 10, **settings), model, LIFE, pending)
    assert [row[0] for row in fast] == [row[0] for row in full]   # the states
    for k, (a, b) in enumerate(zip(fast, full)):
        assert a == b, f'tick {k} differs'


def test_a_parked_robot_whose_inputs_repeat_is_not_recomputed(monkeypatch):
    model = get_model('unicycle', ts=0.01)
    ctrl = GradientNMPC(model, 10, initial_sequence='random', seed=0)
    x = np.array([0.0, 5.0, 0.0])
    for _ in range(60):  # parks at tick ~16: the state and plan then stand still
        x = model.f(x, ctrl.step(x))
    refines = []
    real = GradientNMPC._refine
    monkeypatch.setattr(GradientNMPC, '_refine', lambda *a: refines.append(1) or real(*a))
    for _ in range(20):
        x = model.f(x, ctrl.step(x))
    assert not refines and ctrl.last.open_loop and ctrl.last.halvings == 20
    ctrl.goal = [0.0, 0.1, 0.0]           # any setting changed: computed again
    ctrl.step(x)
    assert refines


@pytest.mark.parametrize('rows, cols, rank', [(5, 30, 5), (5, 30, 3), (3, 2, 2), (4, 4, 1),
                                              (6, 100, 6)])
def test_the_tick_solvers_give_numpys_bits(rows, cols, rank):
    # small_linalg calls numpy's LAPACK gufuncs without the wrappers: same bits, also for the
    # rank-deficient D_k deep in saturation, and the same LinAlgError for a non-finite matrix.
    from gradnmpc_ros.core import small_linalg
    assert small_linalg.eigh is not small_linalg._public_eigh, 'the fast path is not in use'
    rng = np.random.default_rng(rows * cols + rank)
    for _ in range(20):
        matrix = rng.standard_normal((rows, rank)) @ rng.standard_normal((rank, cols))
        rhs = rng.standard_normal(rows) * 10.0 ** rng.integers(-12, 12)
        gram = matrix @ matrix.T
        values, vectors = small_linalg.eigh(gram)
        reference = np.linalg.eigh(gram)
        assert values.tobytes() == reference[0].tobytes()
        assert vectors.tobytes() == reference[1].tobytes()
        assert small_linalg.lstsq(matrix, rhs).tobytes() == \
            np.linalg.lstsq(matrix, rhs, rcond=None)[0].tobytes()
    # A singular value between the cut-offs eps min(rows, cols) and eps max(rows, cols) (numpy's
    # rcond=None) is dropped: the solution depends on the cut-off.
    left = np.linalg.qr(rng.standard_normal((rows, rows)))[0]
    right = np.linalg.qr(rng.standard_normal((cols, cols)))[0]
    sigma = np.zeros((rows, cols))
    np.fill_diagonal(sigma, [1.0] * (min(rows, cols) - 1) + [
        0.5 * (min(rows, cols) + max(rows, cols)) * np.finfo(float).eps])
    matrix = left @ sigma @ right.T
    rhs = rng.standard_normal(rows)
    assert small_linalg.lstsq(matrix, rhs).tobytes() == \
        np.linalg.lstsq(matrix, rhs, rcond=None)[0].tobytes()
    bad = np.full((rows, rows), np.nan)
    with pytest.raises(np.linalg.LinAlgError):
        small_linalg.eigh(bad)
    with pytest.raises(np.linalg.LinAlgError):
        small_linalg.lstsq(np.full((rows, cols), np.nan), np.ones(rows))
