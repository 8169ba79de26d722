"""The paper's claims in closed loop (Section III) and the Plant the simulator shares."""

from gradnmpc_ros import closed_loop, get_model, GradientNMPC, PAPER_EXAMPLES, Plant
import numpy as np
import pytest


def run(name, u_max=None, steps=300, horizon=None, x0=None, noise=0.0, seed=0, **kwargs):
    """Run a paper example with the paper's Algorithm 1 as printed (no re-seeding)."""
    kwargs.setdefault('reseed', 'off')
    example = PAPER_EXAMPLES[name]
    model = get_model(name)
    ctrl = GradientNMPC(model, horizon or example.horizon, u_max=u_max,
                        initial_sequence=example.initial_sequence, seed=seed, **kwargs)
    return closed_loop(model, ctrl, example.x0 if x0 is None else x0, steps,
                       process_noise=noise, seed=seed)


def assert_predicted_error_never_increases(traj):
    """Within a tick (21) and across the shift (22) with alpha = 1, up to rounding."""
    scale = 1e-12 * traj.predicted_error_before[0]
    assert np.all(traj.predicted_error <= traj.predicted_error_before + scale)
    assert np.all(traj.predicted_error_before[1:] <= traj.predicted_error[:-1] + scale)


@pytest.mark.parametrize('name', ['unicycle', 'double_chain', 'satellite', 'grimm'])
def test_unconstrained_examples_converge_in_well_under_a_second(name):
    traj = run(name, steps=200)
    assert_predicted_error_never_increases(traj)
    tick = traj.converged_tick(1e-3)
    assert tick is not None and tick * get_model(name).ts < 0.5
    assert traj.errors()[-1] < 1e-9


def test_constrained_satellite_converges_within_its_bound():
    traj = run('satellite', u_max=(20.0, 20.0), steps=300)
    assert np.all(np.abs(traj.inputs) <= 20.0)
    assert_predicted_error_never_increases(traj)
    assert traj.converged_tick(1e-3) is not None


def test_constrained_chain_converges_within_its_bound_in_about_two_and_a_half_minutes():
    traj = run('double_chain', u_max=(1.0, 1.0, 1.0), steps=16000)
    assert np.all(np.abs(traj.inputs) <= 1.0)
    assert_predicted_error_never_increases(traj)
    assert 100.0 < traj.converged_tick(1e-3) * 0.01 < 160.0


def test_constrained_unicycle_at_m_10_respects_the_bound_and_never_increases_the_error():
    traj = run('unicycle', u_max=(0.3, 0.3), steps=2000)
    assert np.all(np.abs(traj.inputs) <= 0.3)
    assert_predicted_error_never_increases(traj)
    assert traj.predicted_error[-1] < traj.predicted_error_before[0]


def test_constrained_unicycle_parks_with_a_long_horizon():
    traj = run('unicycle', u_max=(0.3, 0.3), steps=6000, horizon=100)
    assert np.all(np.abs(traj.inputs) <= 0.3)
    assert traj.converged_tick(1e-3) is not None


def test_grimm_with_state_noise_stays_bounded_near_the_noise_level():
    noise = 0.01
    traj = run('grimm', steps=2000, noise=noise, seed=4)
    assert np.max(traj.errors()[200:]) < 10 * noise
    assert np.mean(traj.errors()[200:]) < 3 * noise


@pytest.mark.parametrize('name', ['unicycle', 'double_chain', 'satellite', 'grimm'])
def test_random_initial_states_converge_too(name):
    model = get_model(name)
    rng = np.random.default_rng(11)
    for trial in range(3):
        x0 = rng.uniform(-3.0, 3.0, model.state_dim)
        if name == 'satellite':
            x0 *= rng.uniform(0.1, 0.9) / np.linalg.norm(x0)
        traj = run(name, x0=x0, steps=300, seed=trial)
        assert traj.converged_tick(1e-3) is not None, f'{name} from {x0}'


def test_closed_loop_is_deterministic_for_a_seed():
    first = run('grimm', steps=100, noise=0.05, seed=9)
    again = run('grimm', steps=100, noise=0.05, seed=9)
    other = run('grimm', steps=100, noise=0.05, seed=10)
    np.testing.assert_array_equal(first.states, again.states)
    assert not np.array_equal(first.states, other.states)


def test_closed_loop_equals_the_plant_and_controller_stepped_by_hand():
    model = get_model('unicycle')
    traj = closed_loop(model, GradientNMPC(model, 10, initial_sequence='random', seed=2),
                       (0.0, 5.0, 0.0), 50, process_noise=0.01, seed=3)
    ctrl = GradientNMPC(model, 10, initial_sequence='random', seed=2)
    plant = Plant(model, (0.0, 5.0, 0.0), process_noise=0.01, seed=3)
    for k in range(50):
        np.testing.assert_array_equal(plant.state, traj.states[k])
        plant.step(ctrl.step(plant.state))
    np.testing.assert_array_equal(plant.state, traj.states[-1])


def test_trajectory_shapes_and_diagnostics():
    traj = run('double_chain', steps=20)
    assert traj.states.shape == (21, 5) and traj.inputs.shape == (20, 3)
    assert traj.times[-1] == pytest.approx(0.2)
    for name in ('predicted_error', 'step_size', 'sigma_min', 'compute_time'):
        assert getattr(traj, name).shape == (20,)
    assert traj.halvings.dtype.kind == 'i' and traj.open_loop.dtype == bool


def test_rk4_plant_is_closer_to_the_exact_motion_than_euler():
    model = get_model('unicycle', ts=0.1)
    exact = np.array([np.sin(1.0), 1.0 - np.cos(1.0), 1.0])
    errors = {}
    for integrator in ('euler', 'rk4'):
        plant = Plant(model, (0.0, 0.0, 0.0), integrator=integrator, substeps=4)
        for _ in range(10):
            plant.step([1.0, 1.0])
        errors[integrator] = np.linalg.norm(plant.state - exact)
    assert errors['rk4'] < 1e-8 < errors['euler']


def test_plant_reset_restarts_the_noise_and_set_state_validates():
    model = get_model('double_chain')
    plant = Plant(model, np.zeros(5), process_noise=0.1, seed=1)
    first = plant.step(np.zeros(3))
    plant.reset()
    np.testing.assert_array_equal(plant.step(np.zeros(3)), first)
    with pytest.raises(ValueError, match='not finite'):
        plant.set_state([0.0, np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r'input has shape \(2,\)'):
        plant.step([1.0, 2.0])


@pytest.mark.parametrize('kwargs, match', [
    ({'integrator': 'midpoint'}, 'integrator must be one of euler, rk4'),
    ({'substeps': 0}, 'substeps must be'),
    ({'process_noise': -1.0}, 'process_noise must be'),
])
def test_plant_refuses_bad_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Plant(get_model('unicycle'), np.zeros(3), **kwargs)


def test_rk4_is_refused_for_a_discrete_time_model():
    with pytest.raises(ValueError, match='discrete-time'):
        Plant(get_model('grimm'), (5.0, 10.0), integrator='rk4')
