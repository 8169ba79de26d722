"""The paper's four systems: analytic Jacobians, vectorized rollouts, domains, labels."""

import warnings

from gradnmpc_ros import get_model, PAPER_EXAMPLES
from gradnmpc_ros.core.models import central_difference_jacobians
import numpy as np
import pytest


NAMES = sorted(PAPER_EXAMPLES)


def random_points(model, rng, count=50):
    """Random states in the model's domain and random inputs."""
    n, m = model.state_dim, model.input_dim
    states = rng.uniform(-3.0, 3.0, (count, n))
    if model.name == 'satellite':
        radii = rng.uniform(0.0, 0.95, (count, 1))
        states *= radii / np.linalg.norm(states, axis=1, keepdims=True)
    return states, rng.normal(0.0, 2.0, (count, m))


@pytest.mark.parametrize('name', NAMES)
def test_jacobians_match_central_differences_at_random_points(name):
    model = get_model(name)
    rng = np.random.default_rng(1)
    for x, u in zip(*random_points(model, rng)):
        jac_a, jac_b = model.jacobians(x, u)
        fd_a, fd_b = central_difference_jacobians(model.f, x, u)
        np.testing.assert_allclose(jac_a, fd_a, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(jac_b, fd_b, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize('name', NAMES)
def test_batched_jacobians_equal_pointwise(name):
    model = get_model(name)
    states, inputs = random_points(model, np.random.default_rng(2), 7)
    jac_a, jac_b = model.jacobians(states, inputs)
    for k in range(7):
        single_a, single_b = model.jacobians(states[k], inputs[k])
        np.testing.assert_array_equal(jac_a[k], single_a)
        np.testing.assert_array_equal(jac_b[k], single_b)


@pytest.mark.parametrize('name', NAMES)
def test_rollout_equals_stepping_f_bit_for_bit(name):
    model = get_model(name)
    rng = np.random.default_rng(3)
    x0 = random_points(model, rng, 1)[0][0]
    inputs = rng.normal(0.0, 1.0, (4, 12, model.input_dim))
    rolled = model.rollout(x0, inputs)
    assert rolled.shape == (4, 13, model.state_dim)
    for batch in range(4):
        x = x0
        for j in range(12):
            x = model.f(x, inputs[batch, j])
            np.testing.assert_array_equal(rolled[batch, j + 1], x)


@pytest.mark.parametrize('name', ['unicycle', 'double_chain', 'satellite'])
def test_driftless_models_are_the_euler_discretization_of_g(name):
    model = get_model(name, ts=0.05)
    x, u = (v[0] for v in random_points(model, np.random.default_rng(4), 1))
    np.testing.assert_allclose(model.f(x, u), x + 0.05 * model.continuous(x, u))
    np.testing.assert_array_equal(model.f(x, np.zeros(model.input_dim)), x)


def test_unicycle_equations_29():
    model = get_model('unicycle', ts=0.1)
    np.testing.assert_allclose(model.continuous([0.0, 0.0, np.pi / 2], [2.0, 0.5]),
                               [0.0, 2.0, 0.5], atol=1e-15)
    assert model.state_labels == ('x', 'y', 'theta')
    assert model.input_labels == ('v', 'omega')


def test_double_chain_equations_30():
    model = get_model('double_chain')
    xdot = model.continuous([1.0, 2.0, 3.0, 4.0, 5.0], [0.5, -1.0, 2.0])
    np.testing.assert_allclose(xdot, [0.5, -1.0, 1.0, 2.0, 2.0])


def test_satellite_equations_31_and_domain():
    model = get_model('satellite')
    x = np.array([0.1, 0.2, 0.3])
    w = np.array([1.0, -2.0, 0.0])
    expected = 0.5 * (-np.cross(x, w) + np.sqrt(1 - x @ x) * w)
    np.testing.assert_allclose(model.continuous(x, w[:2]), expected)
    assert model.in_domain([0.1, 0.1, 0.707])
    assert not model.in_domain([0.8, 0.8, 0.0])


def test_grimm_equations_32_and_its_jacobian_at_the_origin():
    model = get_model('grimm')
    np.testing.assert_allclose(model.f([3.0, 4.0], [0.5]), [1.5, 2.5])
    jac_a, jac_b = model.jacobians([0.0, 0.0], [0.3])
    assert np.all(np.isfinite(jac_a)) and np.all(np.isfinite(jac_b))
    assert not model.has_continuous
    with pytest.raises(NotImplementedError, match='grimm'):
        model.continuous([1.0, 1.0], [0.0])


@pytest.mark.parametrize('name', NAMES)
def test_goal_is_an_equilibrium_with_u_d(name):
    model = get_model(name)
    np.testing.assert_array_equal(
        model.f(model.default_goal, model.equilibrium_input), model.default_goal)


@pytest.mark.parametrize('bad, match', [
    ([1.0, 2.0], r'shape \(2,\).*expects \(3,\)'),
    ([1.0, np.nan, 0.0], 'not finite in y'),
    ([1.0, np.inf, 0.0], 'not finite'),
    ('abc', 'not numeric'),
])
def test_check_state_says_what_is_wrong(bad, match):
    with pytest.raises(ValueError, match=match):
        get_model('unicycle').check_state(bad)


@pytest.mark.parametrize('ts', [0.0, -1.0, float('nan')])
def test_sampling_period_must_be_positive(ts):
    with pytest.raises(ValueError, match='ts must be a positive'):
        get_model('unicycle', ts=ts)


@pytest.mark.parametrize('name', NAMES)
def test_one_state_broadcasts_against_many_inputs_and_back(name):
    model = get_model(name)
    states, inputs = random_points(model, np.random.default_rng(6), 5)
    for jac_a, jac_b, k in [(*model.jacobians(states[0], inputs), None),
                            (*model.jacobians(states, inputs[0]), 'x')]:
        assert jac_a.shape == (5, model.state_dim, model.state_dim)
        assert jac_b.shape == (5, model.state_dim, model.input_dim)
        for j in range(5):
            x, u = (states[0], inputs[j]) if k is None else (states[j], inputs[0])
            single_a, single_b = model.jacobians(x, u)
            np.testing.assert_array_equal(jac_a[j], single_a)
            np.testing.assert_array_equal(jac_b[j], single_b)
    np.testing.assert_array_equal(model.f(states[0], inputs)[3], model.f(states[0], inputs[3]))
    np.testing.assert_array_equal(model.f(states, inputs[0])[3], model.f(states[3], inputs[0]))


@pytest.mark.parametrize('name', ['unicycle', 'double_chain', 'satellite'])
def test_continuous_form_batches_and_its_jacobians_match_differences(name):
    model = get_model(name)
    states, inputs = random_points(model, np.random.default_rng(7), 6)
    batched = model.continuous(states, inputs)
    assert batched.shape == (6, model.state_dim)
    jx, ju = model.continuous_jacobians(states, inputs)
    for k in range(6):
        np.testing.assert_array_equal(batched[k], model.continuous(states[k], inputs[k]))
        fd_x, fd_u = central_difference_jacobians(model.continuous, states[k], inputs[k])
        np.testing.assert_allclose(jx[k], fd_x, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(ju[k], fd_u, rtol=1e-6, atol=1e-8)


def test_satellite_domain_includes_its_boundary_where_the_jacobians_stay_finite():
    model = get_model('satellite')
    assert model.in_domain([1.0, 0.0, 0.0]) and model.in_domain([0.0, 0.6, 0.8])
    assert not model.in_domain([0.0, 0.6, 0.81]) and not model.in_domain([np.nan, 0.0, 0.0])
    jac_a, jac_b = model.jacobians([0.0, 0.6, 0.8], [0.5, -0.3])
    assert np.all(np.isfinite(jac_a)) and np.all(np.isfinite(jac_b))


def test_grimm_jacobians_near_and_at_the_origin():
    model = get_model('grimm')
    for x in ([0.3, -0.2], [0.03, 0.04], [0.0, 0.5]):
        jac_a, jac_b = model.jacobians(x, [0.4])
        fd_a, fd_b = central_difference_jacobians(model.f, x, [0.4])
        np.testing.assert_allclose(jac_a, fd_a, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(jac_b, fd_b, rtol=1e-6, atol=1e-8)
    jac_a, jac_b = model.jacobians([0.0, 0.0], [0.3])
    # the square root's gradient row is taken as zero at the origin (the docstring's choice)
    np.testing.assert_array_equal(jac_a, [[0.7, 0.0], [0.0, 0.0]])
    np.testing.assert_array_equal(jac_b, [[0.0], [0.0]])
    with pytest.raises(NotImplementedError, match='grimm'):
        model.continuous_jacobians([1.0, 1.0], [0.0])


def test_models_describe_themselves():
    assert repr(get_model('double_chain', ts=0.05)) == \
        "<DoubleChain 'double_chain' n=5 m=3 ts=0.05>"


def test_grimm_jacobians_at_the_origin_warn_of_nothing():
    # a tick at the goal divides 0 / |x| = 0 / 0 where the row is taken as zero: no warning
    # (the controller would print one every tick while parked)
    model = get_model('grimm')
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        jac_a, _ = model.jacobians(np.array([[0.0, 0.0], [3.0, 4.0]]), [0.5])
    np.testing.assert_array_equal(jac_a[0], [[0.5, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(jac_a[1], [[0.5, 0.0], [0.3, 0.4]], rtol=1e-15)


def test_satellite_jacobians_on_the_boundary_drop_the_unbounded_term_without_warning():
    # |x| = 1: c = sqrt(1 - |x|^2) = 0 and the term w x^T / c of d(g u)/dx is unbounded; it is
    # dropped there, leaving 1/2 [w]x, and no division warning reaches the log
    model = get_model('satellite')
    x, u = np.array([0.0, 0.6, 0.8]), np.array([0.5, -0.3])
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        jx, g = model.continuous_jacobians(x, u)
    w = np.array([0.5, -0.3, 0.0])
    cross_w = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    np.testing.assert_allclose(jx, 0.5 * cross_w, atol=1e-15)
    np.testing.assert_allclose(g, 0.5 * np.array([[0.0, 0.8], [-0.8, 0.0], [0.6, 0.0]]),
                               atol=1e-15)
