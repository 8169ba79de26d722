"""The paper's claims in closed loop (Section III) and the Plant the simulator shares."""

import collections
import re

import docs_text
from gradnmpc_ros import closed_loop, get_model, GradientNMPC, PAPER_EXAMPLES, Plant, Trajectory
from gradnmpc_ros.core.closed_loop import rk4
from gradnmpc_ros.core.models import Model
from gradnmpc_ros.paper import ROUNDING_SPREAD
import numpy as np
import pytest
import shared_runs

README = docs_text.DOCS  # the front page and doc/


def readme_convergence_rows():
    """Return the README's convergence table as {run: {column: cell}} (what it claims)."""
    table = re.search(r'<!-- convergence -->\n(.*?)<!-- end convergence -->', README, re.S)
    lines = [line for line in table.group(1).splitlines() if line.startswith('|')]
    header = [cell.strip() for cell in lines[0].strip('|').split('|')]
    rows = [dict(zip(header, (cell.strip() for cell in line.strip('|').split('|'))))
            for line in lines[2:]]
    return {row['run']: row for row in rows}


README_ROWS = readme_convergence_rows()


def run(name, u_max=None, steps=300, horizon=None, x0=None, noise=0.0, seed=0, shared=False,
        **kwargs):
    """
    Run a paper example with the paper's Algorithm 1 as printed (no re-seeding).

    ``shared``: the run as other tests compute it too (shared_runs.py; the core unpatched).
    """
    kwargs.setdefault('reseed', 'off')
    example = PAPER_EXAMPLES[name]
    model = get_model(name)
    ctrl = GradientNMPC(model, horizon or example.horizon, u_max=u_max,
                        initial_sequence=example.initial_sequence, seed=seed, **kwargs)
    loop = shared_runs.closed_loop if shared else closed_loop
    return loop(model, ctrl, example.x0 if x0 is None else x0, steps, process_noise=noise,
                seed=seed)


def run_readme_row(stem, steps, **kwargs):
    """Run the core on a README row's model, M, u_max and noise (seed 0, as the configs)."""
    row = README_ROWS[stem]
    u_max = None if row['u_max'] == 'none' else tuple(float(u) for u in row['u_max'].split(','))
    return run(row['example'], u_max=u_max, steps=steps, horizon=int(row['M']),
               noise=float(row['noise']), shared=True, **kwargs)


def stated_ticks(stem):
    """Return the README's ticks of a run as (first, last): a spread '12000-16000' or one tick."""
    cell = README_ROWS[stem]['core: tick']
    first, _, last = cell.partition('-')
    return int(first), int(last or first)


# Spreads over rounding, measured (issue 17) on two machines, with GRADNMPC_BACKEND=numpy and
# under OpenBLAS's Haswell, Sandybridge, Nehalem and Prescott kernels, then widened: ticks of
# runs that spend thousands of ticks saturated, where the last bits decide each Armijo halving.
# Short, unsaturated runs are stated to the tick. Measured: chain 13755, 14937, 14998, 14235,
# 13518, 15082; unicycle 2931, 2908, 3058, 2748, 3126, 2846; truncated chain 30444, 23409,
# 28319, 25693, 29202; |x| of the unicycle at M = 10 after 100 s 3.8, 3.71, 3.70, 3.73.
# The saturated rows' spreads are the ones `paper` states (one source); measured there up to
# 17485 ticks for the chain and 3909 for the unicycle with the numpy backend under other kernels.
CHAIN_TICKS = ROUNDING_SPREAD['double_chain_constrained']   # double chain, M = 10, u_max = 1
UNICYCLE_TICKS = ROUNDING_SPREAD['unicycle_constrained']    # unicycle, M = 100, u_max = 0.3
TRUNCATED_CHAIN_TICKS = (21000, 36000)  # the same chain with the pseudo-inverse cut at 1e-6


# run -> ticks to simulate: well past the README's tick, as long as the config's max_time at most
README_STEPS = {'unicycle': 300, 'double_chain': 300, 'satellite': 300,
                'satellite_constrained': 300, 'grimm': 300, 'grimm_disturbed': 2000,
                'unicycle_constrained': 5500, 'double_chain_constrained': 20500}


def test_every_readme_convergence_row_is_tested():
    assert set(README_ROWS) == set(README_STEPS)


@pytest.mark.parametrize('stem', [
    pytest.param(stem, marks=[pytest.mark.slow] if README_STEPS[stem] > 2000 else [])
    for stem in sorted(README_STEPS)])
def test_the_core_reproduces_each_row_of_the_readme_convergence_table(stem):
    row = README_ROWS[stem]
    traj = run_readme_row(stem, README_STEPS[stem])
    tick = traj.converged_tick(1e-3)
    if '-' in row['core: tick'].strip('-'):  # a saturated run: the spread over rounding
        first, last = stated_ticks(stem)
        assert tick is not None and first <= tick <= last, (stem, tick)
    else:
        assert ('-' if tick is None else str(tick)) == row['core: tick']
    # lockstep over ROS reproduces the core, so the table's ROS tick is the core's
    assert row['ROS: tick'] == row['core: tick']
    assert f'{np.abs(traj.inputs).max():.3g}' == row['max abs u']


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
    # the README's figures (13, 13, 14, 19 ticks) with a modest margin
    assert tick is not None and abs(tick - int(README_ROWS[name]['core: tick'])) <= 2
    assert traj.errors()[-1] < 1e-9


def test_constrained_satellite_converges_within_its_bound():
    traj = run('satellite', u_max=(20.0, 20.0), steps=300)
    assert np.all(np.abs(traj.inputs) <= 20.0)
    assert_predicted_error_never_increases(traj)
    assert traj.converged_tick(1e-3) is not None


@pytest.mark.slow
def test_constrained_chain_converges_within_its_bound_in_two_to_three_minutes():
    traj = run_readme_row('double_chain_constrained', README_STEPS['double_chain_constrained'])
    assert np.all(np.abs(traj.inputs) <= 1.0)
    assert_predicted_error_never_increases(traj)
    tick = traj.converged_tick(1e-3)
    assert tick is not None and CHAIN_TICKS[0] <= tick <= CHAIN_TICKS[1], tick


def test_constrained_unicycle_at_m_10_respects_the_bound_and_never_increases_the_error():
    traj = run('unicycle', u_max=(0.3, 0.3), steps=2000, shared=True)
    assert np.all(np.abs(traj.inputs) <= 0.3)
    assert_predicted_error_never_increases(traj)
    assert traj.predicted_error[-1] < traj.predicted_error_before[0]


@pytest.mark.slow
def test_constrained_unicycle_parks_with_a_long_horizon():
    traj = run_readme_row('unicycle_constrained', README_STEPS['unicycle_constrained'])
    assert np.all(np.abs(traj.inputs) <= 0.3)
    tick = traj.converged_tick(1e-3)
    assert tick is not None and UNICYCLE_TICKS[0] <= tick <= UNICYCLE_TICKS[1], tick


@pytest.mark.parametrize('horizon, h0, seed', [(1, 1.0, 4), (1, 1.0, 0), (2, 0.5, 0)])
def test_grimm_with_state_noise_stays_near_the_noise_level(horizon, h0, seed):
    # README: at M = 1, or M = 2 with h0 = 0.5, |x| stays near the noise level, mean 0.015
    traj = run('grimm', steps=2000, noise=0.01, seed=seed, horizon=horizon, h0=h0)
    assert np.max(traj.errors()[200:]) < 0.1
    assert 0.013 < np.mean(traj.errors()[200:]) < 0.017


def test_grimm_at_horizon_2_with_the_full_step_stalls_under_noise():
    # README: at M = 2 with h0 = 1 |x| stays near 11
    traj = run('grimm', steps=2000, noise=0.01, horizon=2)
    assert 10.0 < np.mean(traj.errors()[200:]) < 12.0


@pytest.mark.slow
def test_constrained_unicycle_at_the_papers_horizon_is_still_far_after_100_s():
    # README: |x| is 3.8 at 100 s (it parks only after 2137 s; too long to run here); 3.70
    # to 3.73 under other BLAS kernels
    traj = run('unicycle', u_max=(0.3, 0.3), steps=10000, shared=True)
    assert 3.5 < traj.errors()[-1] < 4.1


@pytest.mark.slow
def test_deep_in_saturation_d_is_very_ill_conditioned():
    # README: sigma_min(D_k) of the constrained chain is about 1e-8 on its way
    traj = run_readme_row('double_chain_constrained', README_STEPS['double_chain_constrained'])
    tick = traj.converged_tick(1e-3)
    assert 1e-9 < np.median(traj.sigma_min[:tick]) < 1e-7


@pytest.mark.slow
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


def test_rk4_is_exact_on_the_polynomial_motion_of_the_double_chain():
    # with u held, x2 and x4 are linear in t and x3, x5 quadratic: RK4 integrates them exactly
    model = get_model('double_chain', ts=0.1)
    x0, u = np.array([1.0, -2.0, 0.5, 3.0, -1.0]), np.array([0.7, -1.3, 2.1])
    plant = Plant(model, x0, integrator='rk4', substeps=3)
    for _ in range(5):
        plant.step(u)
    t = 0.5
    exact = [x0[0] + u[0] * t, x0[1] + u[1] * t, x0[2] + u[0] * (x0[1] * t + u[1] * t * t / 2),
             x0[3] + u[2] * t, x0[4] + u[0] * (x0[3] * t + u[2] * t * t / 2)]
    np.testing.assert_allclose(plant.state, exact, rtol=1e-13)
    euler = Plant(model, x0)
    for _ in range(5):
        euler.step(u)
    assert np.linalg.norm(euler.state - exact) > 1e-3


def test_plant_reset_to_a_new_initial_state_is_validated_and_kept():
    plant = Plant(get_model('unicycle'), (0.0, 5.0, 0.0))
    plant.step([1.0, 1.0])
    np.testing.assert_array_equal(plant.reset([1.0, 2.0, 3.0]), [1.0, 2.0, 3.0])
    plant.step([1.0, 1.0])
    np.testing.assert_array_equal(plant.reset(), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r'x0 has shape \(2,\)'):
        plant.reset([1.0, 2.0])


def test_closed_loop_defaults_seed_0_and_one_substep():
    model = get_model('unicycle')
    make = lambda: GradientNMPC(model, 10, initial_sequence='random')  # noqa: E731
    default = closed_loop(model, make(), (0.0, 5.0, 0.0), 20, process_noise=0.01)
    seeded = closed_loop(model, make(), (0.0, 5.0, 0.0), 20, process_noise=0.01, seed=0)
    np.testing.assert_array_equal(default.states, seeded.states)
    rk4 = closed_loop(model, make(), (0.0, 5.0, 0.0), 20, integrator='rk4')
    one = closed_loop(model, make(), (0.0, 5.0, 0.0), 20, integrator='rk4', substeps=1)
    np.testing.assert_array_equal(rk4.states, one.states)


@pytest.mark.parametrize('steps', [True, 2.5, -1, '3'])
def test_closed_loop_refuses_a_bad_number_of_steps(steps):
    model = get_model('grimm')
    with pytest.raises((ValueError, TypeError), match='steps'):
        closed_loop(model, GradientNMPC(model, 1), (5.0, 10.0), steps)


def test_closed_loop_of_zero_steps_is_the_initial_state():
    model = get_model('grimm')
    traj = closed_loop(model, GradientNMPC(model, 1), (5.0, 10.0), 0)
    np.testing.assert_array_equal(traj.states, [[5.0, 10.0]])
    assert traj.inputs.shape == (0, 1) and traj.predicted_error.shape == (0,)


def test_errors_are_measured_from_the_goal_and_skipped_ticks_are_booleans():
    model = get_model('double_chain')
    goal = np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    ctrl = GradientNMPC(model, 10, goal=goal, error_tolerance=1e-9)
    traj = closed_loop(model, ctrl, np.zeros(5), 30)
    np.testing.assert_allclose(traj.errors(), np.linalg.norm(traj.states - goal, axis=1))
    assert traj.errors()[0] == 1.0 and traj.errors()[-1] < 1e-9
    assert traj.skipped.dtype == bool and traj.skipped[-1] and not traj.skipped[0]
    np.testing.assert_array_equal(traj.goal, goal)


def trajectory_with_errors(errors):
    """Return a Trajectory of a scalar state whose |x - x_d| are ``errors`` (goal 0)."""
    steps = len(errors) - 1
    empty = np.zeros(steps)
    return Trajectory(times=np.arange(steps + 1) * 0.01, states=np.array(errors)[:, None],
                      inputs=np.zeros((steps, 1)), goal=np.zeros(1), predicted_error=empty,
                      predicted_error_before=empty, state_error=empty, step_size=empty,
                      halvings=empty.astype(int), sigma_min=empty, open_loop=empty.astype(bool),
                      skipped=empty.astype(bool), compute_time=empty)


@pytest.mark.parametrize('errors, tolerance, tick', [
    ([5.0, 2.0, 5e-4, 2e-3, 1e-4, 1e-5], 1e-3, 4),   # re-entering the ball counts from then
    ([5.0, 2.0, 1e-3, 5e-4, 1e-4], 1e-3, 3),         # |x - x_d| = tolerance is still outside
    ([5.0, 2.0, 5e-4, 2e-3, 1e-4, 1e-5], None, 4),   # the default tolerance is 1e-3
    ([5e-4, 1e-4], 1e-3, 0),                         # inside from the start
    ([5.0, 2.0, 1.5], 1e-3, None),                   # never converged
    ([5.0, 2.0, 1.5], 3.0, 1),
])
def test_converged_tick_is_the_first_tick_from_which_the_error_stays_inside(errors, tolerance,
                                                                            tick):
    traj = trajectory_with_errors(errors)
    found = traj.converged_tick() if tolerance is None else traj.converged_tick(tolerance)
    assert found == tick


@pytest.mark.slow
def test_truncating_the_pseudo_inverse_at_1e_6_slows_the_constrained_chain(monkeypatch):
    # README: numpy's machine-precision cut-off, not 1e-6 (1.5 to 2 times the time)
    from gradnmpc_ros.core import small_linalg
    monkeypatch.setattr(small_linalg, 'lstsq',
                        lambda a, b: np.linalg.lstsq(a, b, rcond=1e-6)[0])
    traj = run('double_chain', u_max=(1.0, 1.0, 1.0), steps=TRUNCATED_CHAIN_TICKS[1])
    tick = traj.converged_tick(1e-3)
    assert tick is not None and TRUNCATED_CHAIN_TICKS[0] <= tick, tick
    assert TRUNCATED_CHAIN_TICKS[0] > CHAIN_TICKS[1]  # longer than any untruncated run


@pytest.mark.slow
@pytest.mark.parametrize('stem', sorted(README_STEPS))
def test_re_seeding_may_change_only_the_constrained_chain_of_the_shipped_examples(stem):
    # README: only the constrained double chain may change (up to two stalls re-seeded, as
    # rounding has it; it still converges within its spread)
    paper = run_readme_row(stem, README_STEPS[stem])
    auto = run_readme_row(stem, README_STEPS[stem], reseed='auto')
    if stem == 'double_chain_constrained':
        assert np.count_nonzero(auto.reseeded != '') <= 2  # measured: 2, 1, 1, 0, 0, 0
        tick = auto.converged_tick(1e-3)
        assert tick is not None and CHAIN_TICKS[0] <= tick <= CHAIN_TICKS[1], tick
    else:
        assert np.all(auto.reseeded == '')
        np.testing.assert_array_equal(auto.states, paper.states)


class Growth(Model):
    """xdot = u x in one state: the exact motion is x exp(u t), one RK4 step its Taylor part."""

    name = 'growth'
    state_labels = ('x',)
    input_labels = ('u',)

    def continuous(self, x, u):
        return np.asarray(u) * np.asarray(x)

    def continuous_jacobians(self, x, u):
        return np.asarray(u)[..., None], np.asarray(x)[..., None]


def rk4_of_growth(x, a, steps):
    """RK4 on xdot = a x in ``steps`` equal steps: each multiplies by 1 + z + ... + z^4/24."""
    z = a / steps
    return x * (1.0 + z + z ** 2 / 2.0 + z ** 3 / 6.0 + z ** 4 / 24.0) ** steps


def test_one_rk4_step_is_the_fourth_order_taylor_polynomial_and_substeps_split_it():
    model = Growth(ts=0.5)
    for substeps in (1, 3):
        np.testing.assert_allclose(rk4(model.continuous, np.array([2.0]), np.array([1.5]), 0.5,
                                       substeps), rk4_of_growth(2.0, 0.75, substeps), rtol=1e-14)
    # the default is one step, for the function and for the plant
    np.testing.assert_allclose(rk4(model.continuous, np.array([2.0]), np.array([1.5]), 0.5),
                               rk4_of_growth(2.0, 0.75, 1), rtol=1e-14)
    plant = Plant(model, [2.0], integrator='rk4')
    np.testing.assert_allclose(plant.step([1.5]), rk4_of_growth(2.0, 0.75, 1), rtol=1e-14)
    assert rk4_of_growth(2.0, 0.75, 1) != pytest.approx(rk4_of_growth(2.0, 0.75, 2), rel=1e-6)


def test_the_plant_noise_is_sigma_times_the_seeded_standard_normal_draws():
    # x_{k+1} = f(x_k, u_k) + sigma w_k, w_k ~ N(0, I) from default_rng(seed); seed 0 by default
    model = get_model('double_chain')
    x0, u = np.array([1.0, -2.0, 0.5, 3.0, -1.0]), np.array([0.7, -1.3, 2.1])
    for kwargs, seed in (({}, 0), ({'seed': 5}, 5)):
        draws = np.random.default_rng(seed).standard_normal((2, 5))
        plant = Plant(model, x0, process_noise=0.2, **kwargs)
        first = model.f(x0, u) + 0.2 * draws[0]
        np.testing.assert_allclose(plant.step(u), first, rtol=1e-14)
        np.testing.assert_allclose(plant.step(u), model.f(first, u) + 0.2 * draws[1], rtol=1e-14)
    # noise-free steps draw nothing: switched on later, the noise starts at the stream's start
    plant = Plant(model, x0)
    plant.step(u)
    plant.process_noise = 0.2
    first_draw = np.random.default_rng(0).standard_normal(5)
    np.testing.assert_allclose(plant.step(u), model.f(model.f(x0, u), u) + 0.2 * first_draw,
                               rtol=1e-14)


@pytest.mark.parametrize('kwargs, message', [
    ({'integrator': 'midpoint'}, "integrator must be one of euler, rk4 (got 'midpoint')"),
    ({'substeps': 0}, 'substeps must be an integer >= 1 (got 0)'),
    ({'substeps': 2.5}, 'substeps must be an integer >= 1 (got 2.5)'),
    ({'substeps': True}, 'substeps must be an integer >= 1 (got True)'),
    ({'process_noise': -1.0}, 'process_noise must be a finite number >= 0 (got -1.0)'),
    ({'process_noise': np.nan}, 'process_noise must be a finite number >= 0 (got nan)'),
    ({'x0': [0.0, 5.0]}, "x0 has shape (2,), model 'unicycle' expects (3,): x, y, theta"),
])
def test_plant_refuses_bad_settings_with_a_message_naming_the_setting(kwargs, message):
    kwargs = {'x0': np.zeros(3), **kwargs}
    with pytest.raises(ValueError) as caught:
        Plant(get_model('unicycle'), **kwargs)
    assert str(caught.value) == message


def test_rk4_for_a_discrete_time_model_is_refused_saying_why():
    with pytest.raises(ValueError) as caught:
        Plant(get_model('grimm'), (5.0, 10.0), integrator='rk4')
    assert str(caught.value) == ("model 'grimm' is discrete-time: only the 'euler' integrator "
                                 '(its own map) applies')
    Plant(get_model('unicycle'), (5.0, 10.0, 0.0), integrator='rk4')   # continuous: accepted


def test_plant_reset_names_a_bad_initial_state_x0():
    plant = Plant(get_model('unicycle'), (0.0, 5.0, 0.0))
    with pytest.raises(ValueError) as caught:
        plant.reset([1.0, np.nan, 3.0])
    assert str(caught.value) == 'x0 is not finite in y: [1.0, nan, 3.0]'


@pytest.mark.parametrize('setting, value, message', [
    ('steps', True, 'steps must be an integer >= 0 (got True)'),
    ('steps', 2.5, 'steps must be an integer >= 0 (got 2.5)'),
    ('steps', -1, 'steps must be an integer >= 0 (got -1)'),
    ('delay', True, 'delay must be an integer >= 0 (got True)'),
    ('delay', 1.5, 'delay must be an integer >= 0 (got 1.5)'),
    ('delay', -1, 'delay must be an integer >= 0 (got -1)'),
])
def test_closed_loop_refuses_a_bad_step_count_or_delay_naming_it(setting, value, message):
    model = get_model('grimm')
    settings = {'steps': 3, 'delay': 0, setting: value}
    with pytest.raises(ValueError) as caught:
        closed_loop(model, GradientNMPC(model, 1), (5.0, 10.0), **settings)
    assert str(caught.value) == message


class Baseline:
    """A double-chain controller that is not a GradientNMPC: step(x), no 'reseeded' in last."""

    Last = collections.namedtuple('Last', 'predicted_error predicted_error_before state_error '
                                  'step_size halvings sigma_min open_loop skipped compute_time')

    def __init__(self, gain, goal):
        self.gain, self.goal, self.last = gain, np.asarray(goal, dtype=float), None

    def step(self, x):
        error = int(np.linalg.norm(x - self.goal) > 1.0)   # ints where the fields are floats
        self.last = self.Last(error, error, error, 1, 0, 0, False, False, 0)
        return -self.gain * (x - self.goal)[[0, 1, 3]]


@pytest.mark.parametrize('delay', [0, 2])
def test_any_controller_with_step_and_last_closes_the_loop(delay):
    # a constant-gain baseline on the double chain (u = -10 (x1, x2, x4)), stepped by hand;
    # it takes no pending inputs, so the delayed run does not compensate
    model = get_model('double_chain')
    traj = closed_loop(model, Baseline(10.0, np.zeros(5)), np.full(5, 0.5), 4, delay=delay,
                       compensate=delay == 0)
    x, in_flight = np.full(5, 0.5), [np.zeros(3)] * delay
    for k in range(4):
        np.testing.assert_array_equal(traj.states[k], x)
        in_flight.append(-10.0 * x[[0, 1, 3]])
        x = model.f(x, in_flight.pop(0))
    np.testing.assert_array_equal(traj.states[-1], x)
    np.testing.assert_array_equal(traj.inputs[:delay], np.zeros((delay, 3)))
    np.testing.assert_array_equal(traj.commands[0], -5.0 * np.ones(3))
    assert traj.reseeded.tolist() == [''] * 4
    for name in ('predicted_error', 'step_size', 'sigma_min', 'compute_time'):
        assert getattr(traj, name).dtype == float, name
    assert traj.halvings.dtype.kind == 'i' and traj.skipped.dtype == bool


def test_a_run_of_zero_ticks_keeps_the_field_types():
    model = get_model('grimm')
    traj = closed_loop(model, GradientNMPC(model, 1), (5.0, 10.0), 0)
    assert traj.halvings.dtype.kind == 'i' and traj.reseeded.dtype.kind == 'U'
    assert traj.open_loop.dtype == bool and traj.skipped.dtype == bool
    assert traj.commands.shape == (0, 1) and traj.times.tolist() == [0.0]


def test_closed_loop_records_why_the_plan_was_re_seeded():
    # u = 0 is the unicycle's singular control: from (0, 1, 0) with a zero plan e is outside
    # the range of D_k = [B .. B] (B = ts g(x) has no y-row at theta = 0), so tick 0 stalls
    model = get_model('unicycle')
    traj = closed_loop(model, GradientNMPC(model, 10), (0.0, 1.0, 0.0), 5)
    assert traj.reseeded.tolist() == ['stall', '', '', '', '']
    np.testing.assert_array_equal(traj.commands, traj.inputs)
