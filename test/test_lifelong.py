"""
A controller's life after its first parking: pushes, new goals, stalls and actuation delay.

The references are independent runs of the same core: a fresh controller started from the
pushed state (what "converge again as from a fresh start" means), and the undelayed loop.
"""

import copy
import math

from gradnmpc_ros import closed_loop, get_model, GradientNMPC, PAPER_EXAMPLES, Plant
from gradnmpc_ros.core.nmpc import MAGNITUDE_LIMIT, RESEED_LOOP_BUDGET
import numpy as np
import pytest

# Pushes inside each model's domain, away from the goal (the origin) in every direction.
PUSHES = {
    'unicycle': [(0.0, 1.0, 0.0), (1.0, 1.0, 1.0), (3.0, -2.0, 0.3)],
    'double_chain': [(1.0, 1.0, 1.0, 1.0, 1.0), (0.0, 0.0, 2.0, 0.0, -2.0)],
    'satellite': [(0.1, 0.1, 0.3), (-0.3, 0.2, 0.0)],
    'grimm': [(1.0, 1.0), (-2.0, 3.0)],
}
CASES = [(name, push) for name, pushes in PUSHES.items() for push in pushes]
TOLERANCE = 1e-3


def controller(name, seed=0, **kwargs):
    example = PAPER_EXAMPLES[name]
    kwargs.setdefault('initial_sequence', example.initial_sequence)
    return GradientNMPC(get_model(name), example.horizon, seed=seed, **kwargs)


def park(ctrl, steps=600):
    """Run the paper's start to rest: the state and the plan decay to rounding level."""
    name = ctrl.model.name
    plant = Plant(ctrl.model, PAPER_EXAMPLES[name].x0)
    for _ in range(steps):
        plant.step(ctrl.step(plant.state))
    assert np.linalg.norm(plant.state - ctrl.goal) < 1e-12
    assert np.max(np.abs(ctrl.plan - ctrl.model.equilibrium_input)) < 1e-9
    return plant


def run_on(ctrl, plant, steps):
    """Go on controlling ``plant``; return (convergence tick, max |u|, re-seed reasons)."""
    errors, largest, reasons = [], 0.0, []
    for _ in range(steps):
        u = ctrl.step(plant.state)
        reasons.append(ctrl.last.reseeded)
        largest = max(largest, float(np.max(np.abs(u))))
        errors.append(np.linalg.norm(plant.step(u) - ctrl.goal))
    outside = np.flatnonzero(np.array(errors) >= TOLERANCE)
    tick = 0 if outside.size == 0 else int(outside[-1]) + 1
    return (tick if tick < steps else None), largest, reasons


def fresh_envelope(name, x0, seeds=range(20)):
    """
    Convergence ticks and max |u| of fresh starts from ``x0`` over several seeds.

    The unconstrained unicycle's max |u| is heavy-tailed over the random initial sequence
    (40 to 430 from (1, 1, 1) over 20 seeds), hence the envelope over seeds.
    """
    ticks, inputs = [], []
    for seed in seeds:
        ctrl = controller(name, seed=seed)
        traj = closed_loop(ctrl.model, ctrl, x0, 300)
        ticks.append(traj.converged_tick(TOLERANCE))
        inputs.append(np.max(np.abs(traj.inputs)))
    assert None not in ticks
    return max(ticks), max(inputs)


@pytest.mark.parametrize('name,push', CASES)
def test_a_push_after_parking_converges_as_from_a_fresh_start(name, push):
    ctrl = controller(name)
    plant = park(ctrl)
    plant.set_state(push)
    tick, largest, _ = run_on(ctrl, plant, 600)
    fresh_ticks, fresh_inputs = fresh_envelope(name, push)
    assert tick is not None and tick <= fresh_ticks + 2
    assert largest <= 2.0 * fresh_inputs


# New goals: any state is an equilibrium of a driftless model (u_d = 0). Grimm's map (32) is
# left out: its equilibria are (a, 0), and from its parking place, the origin, x1 = 0 stays 0
# under every input, so no other goal is reachable (a fresh start from there fails too).
GOALS = [(name, goal) for name, goals in PUSHES.items() if name != 'grimm' for goal in goals]


@pytest.mark.parametrize('name,goal', GOALS)
def test_a_new_goal_after_parking_converges_as_from_a_fresh_start(name, goal):
    ctrl = controller(name)
    plant = park(ctrl)
    ctrl.goal = goal
    tick, largest, _ = run_on(ctrl, plant, 600)
    reference = controller(name)
    reference.goal = goal
    fresh = closed_loop(reference.model, reference, plant.model.default_goal, 600)
    assert tick is not None and tick <= fresh.converged_tick(TOLERANCE) + 5
    assert largest <= 2.0 * np.max(np.abs(fresh.inputs)) + 1e-9


def tail_runs(name, seeds=range(20)):
    """
    Max |u| and convergence tick per push of ``PUSHES[name]`` and per seed.

    Two dicts push -> (peaks, ticks): fresh random starts from the push, and random-start
    controllers parked and then pushed (re-seeded).
    """
    fresh = {push: ([], []) for push in PUSHES[name]}
    pushed = {push: ([], []) for push in PUSHES[name]}
    for seed in seeds:
        parked = controller(name, seed=seed, initial_sequence='random')
        closed_loop(parked.model, parked, PAPER_EXAMPLES[name].x0, 600)
        for push in PUSHES[name]:
            ctrl = copy.deepcopy(parked)
            traj = closed_loop(ctrl.model, ctrl, push, 200)
            assert traj.reseeded[0] == 'spent plan'
            for runs, run in ((pushed, traj), (fresh, None)):
                if run is None:
                    start = controller(name, seed=seed, initial_sequence='random')
                    run = closed_loop(start.model, start, push, 200)
                runs[push][0].append(np.max(np.abs(run.inputs)))
                runs[push][1].append(run.converged_tick(TOLERANCE))
    return fresh, pushed


@pytest.mark.parametrize('name', ['unicycle', 'double_chain', 'satellite'])
def test_the_worst_re_seeded_command_stays_within_twice_a_median_fresh_start(name):
    # The commands after a random sequence are heavy-tailed over the seed (the unicycle from
    # (3, -2, 0.3): max |u| median 190, largest of 20 seeds 872). A single re-seed draw
    # inherits that tail (1772 there, 4.7 times the bound below); the best of
    # reseed_candidates = 4 draws (the default) by the predicted loop keeps the worst of 20
    # pushes within twice the fresh starts' median (at most 0.83 times the bound).
    fresh, pushed = tail_runs(name)
    for push in PUSHES[name]:
        (fresh_peaks, fresh_ticks), (peaks, ticks) = fresh[push], pushed[push]
        assert max(peaks) <= 2.0 * np.median(fresh_peaks), push
        assert None not in ticks and max(ticks) <= max(fresh_ticks) + 2, push


def test_re_seed_candidates_pick_the_mildest_predicted_loop_deterministically():
    # The plant is the model, so the first M ticks are the predicted loop of the chosen
    # candidate; the single draw is the first candidate, so the choice can only lower them.
    name, push, horizon = 'unicycle', (3.0, -2.0, 0.3), PAPER_EXAMPLES['unicycle'].horizon
    lowered = 0
    for seed in range(10):
        first_ticks = {}
        for candidates in (1, 4, 4):
            ctrl = controller(name, seed=seed, reseed_candidates=candidates)
            closed_loop(ctrl.model, ctrl, PAPER_EXAMPLES[name].x0, 600)
            traj = closed_loop(ctrl.model, ctrl, push, horizon)
            first_ticks.setdefault(candidates, []).append(traj.inputs)
        single, (chosen, again) = first_ticks[1][0], first_ticks[4]
        np.testing.assert_array_equal(chosen, again)
        assert np.max(np.abs(chosen)) <= np.max(np.abs(single))
        lowered += np.max(np.abs(chosen)) < np.max(np.abs(single))
    assert lowered >= 5


def test_re_seed_candidates_are_not_drawn_when_every_input_is_bounded():
    # |u| < u_max already; the predicted loops would cost K M ticks for nothing.
    runs = []
    for candidates in (1, 8):
        ctrl = controller('satellite', seed=2, initial_sequence='random', u_max=(20.0, 20.0),
                          reseed_candidates=candidates)
        closed_loop(ctrl.model, ctrl, PAPER_EXAMPLES['satellite'].x0, 300)
        runs.append(closed_loop(ctrl.model, ctrl, (-0.3, 0.2, 0.0), 300))
    assert runs[0].reseeded[0] == runs[1].reseeded[0] == 'spent plan'
    np.testing.assert_array_equal(runs[0].inputs, runs[1].inputs)


def test_a_candidate_whose_predicted_loop_stalls_is_never_chosen_for_its_small_inputs(
        monkeypatch):
    # u = 0 is the unicycle's singular control: from (0, 1, 0) its predicted loop never moves
    # (peak 0, every tick open loop); a moving candidate with a larger peak must win.
    ctrl = GradientNMPC(get_model('unicycle'), 10, initial_sequence='random',
                        reseed_candidates=2)
    x = np.array([0.0, 1.0, 0.0])
    stalled, moving = np.zeros((10, 2)), ctrl._initial(x, 'random')
    assert ctrl._predicted_loop(x, stalled)[0] == 1
    assert ctrl._predicted_loop(x, moving)[0] == 0 and ctrl._predicted_loop(x, moving)[1] > 0
    draws = iter([stalled, moving])
    monkeypatch.setattr(ctrl, '_initial', lambda origin, kind=None: next(draws))
    np.testing.assert_array_equal(ctrl._reseeded(x), moving)


def test_re_seed_candidates_beyond_the_loop_budget_draw_one_sequence():
    # K M^2 > RESEED_LOOP_BUDGET: the choice would cost many ticks' time on the pushed tick (K =
    # 4 at M = 100 took 120 ms), so one sequence is drawn as with K = 1; within it K counts.
    model = get_model('unicycle')
    for horizon, same in ((int(math.isqrt(RESEED_LOOP_BUDGET // 4)), False),
                          (int(math.isqrt(RESEED_LOOP_BUDGET // 4)) + 1, True)):
        runs = []
        for candidates in (1, 4):
            ctrl = GradientNMPC(model, horizon, seed=3, initial_sequence='random',
                                reseed_candidates=candidates)
            closed_loop(model, ctrl, PAPER_EXAMPLES['unicycle'].x0, 600)
            runs.append(closed_loop(model, ctrl, (3.0, -2.0, 0.3), horizon))
        assert runs[0].reseeded[0] == runs[1].reseeded[0] == 'spent plan', horizon
        assert np.array_equal(runs[0].inputs, runs[1].inputs) == same, horizon


@pytest.mark.parametrize('value', [0, 65, 2.5, True, 'four', None])
def test_bad_re_seed_candidates_are_refused(value):
    ctrl = GradientNMPC(get_model('unicycle'), 10, reseed_candidates=64)
    with pytest.raises(ValueError, match='reseed_candidates'):
        ctrl.reseed_candidates = value
    assert ctrl.reseed_candidates == 64
    ctrl.configure(reseed_candidates=1)
    assert ctrl.reseed_candidates == 1


def test_the_stuck_unicycle_is_re_seeded_once_and_says_why():
    ctrl = controller('unicycle')
    plant = park(ctrl)
    plant.set_state((0.0, 1.0, 0.0))
    tick, _, reasons = run_on(ctrl, plant, 400)
    assert tick is not None
    assert reasons.count('spent plan') == 1 and reasons[0] == 'spent plan'
    assert set(reasons) <= {'', 'spent plan'}


def test_paper_exact_setting_keeps_the_printed_algorithm_and_its_standstill():
    ctrl = controller('unicycle', reseed='off')
    plant = park(ctrl)
    plant.set_state((0.0, 1.0, 0.0))
    tick, largest, reasons = run_on(ctrl, plant, 400)
    assert tick is None and largest == 0.0 and set(reasons) == {''}
    assert ctrl.last.open_loop and ctrl.last.sigma_min == 0.0


def test_a_stalled_zero_plan_is_re_seeded_and_the_tick_is_run_again():
    # u = 0 is the unicycle's singular control: from (0, 1, 0) with a zero plan the search
    # fails (e is outside the range of D_k); the paper's remark: use a random sequence.
    model = get_model('unicycle')
    off = GradientNMPC(model, 10, initial_sequence='zeros', reseed='off')
    off.step([0.0, 1.0, 0.0])
    assert off.last.open_loop and off.last.reseeded == ''
    auto = GradientNMPC(model, 10, initial_sequence='zeros')
    u = auto.step([0.0, 1.0, 0.0])
    assert auto.last.reseeded == 'stall' and not auto.last.open_loop
    assert np.linalg.norm(u) > 0.0
    assert auto.last.predicted_error < auto.last.predicted_error_before


def test_a_plan_still_moving_the_robot_is_never_re_seeded():
    # The constrained unicycle runs long stretches open loop; the state follows the plan, so
    # nothing is re-seeded and the run equals the paper's rule tick for tick.
    model = get_model('unicycle')
    runs = [closed_loop(model, GradientNMPC(model, 100, u_max=(0.3, 0.3), seed=1,
                                            initial_sequence='random', reseed=mode),
                        (0.0, 5.0, 0.0), 3000) for mode in ('auto', 'off')]
    assert np.all(runs[0].reseeded == '')
    np.testing.assert_array_equal(runs[0].states, runs[1].states)


@pytest.mark.parametrize('name', ['unicycle', 'double_chain', 'satellite', 'grimm'])
def test_one_tick_of_actuation_delay_converges_like_no_delay(name):
    example = PAPER_EXAMPLES[name]
    model = get_model(name)
    kwargs = {'initial_sequence': example.initial_sequence, 'seed': 1}
    prompt = closed_loop(model, GradientNMPC(model, example.horizon, **kwargs), example.x0, 400)
    late = closed_loop(model, GradientNMPC(model, example.horizon, **kwargs), example.x0, 400,
                       delay=1)
    assert late.converged_tick(TOLERANCE) <= prompt.converged_tick(TOLERANCE) + 1
    np.testing.assert_array_equal(late.inputs[0], model.equilibrium_input)
    if name != 'grimm':
        # Driftless: u_d holds the state, so the run is the undelayed one a tick later.
        assert late.converged_tick(TOLERANCE) == prompt.converged_tick(TOLERANCE) + 1
        np.testing.assert_allclose(late.commands, prompt.commands, rtol=1e-9, atol=1e-9)


def test_uncompensated_delay_is_what_the_compensation_removes():
    # The reference for the claim above: without compensation the same delay costs ~10x.
    model = get_model('double_chain')
    x0 = PAPER_EXAMPLES['double_chain'].x0
    late = closed_loop(model, GradientNMPC(model, 10), x0, 400, delay=1, compensate=False)
    assert late.converged_tick(TOLERANCE) > 100


def test_pending_inputs_are_applied_through_the_model_before_planning():
    model = get_model('unicycle')
    pending = np.array([[1.0, 0.5], [0.5, -0.2]])
    ahead = model.rollout(np.array([0.0, 5.0, 0.0]), pending)[-1]
    ctrl = GradientNMPC(model, 10, initial_sequence='random', seed=3)
    twin = GradientNMPC(model, 10, initial_sequence='random', seed=3)
    np.testing.assert_array_equal(ctrl.step([0.0, 5.0, 0.0], pending), twin.step(ahead))
    assert ctrl.last.delay_steps == 2 and twin.last.delay_steps == 0
    assert ctrl.last.state_error == pytest.approx(5.0)  # the measured state's error
    np.testing.assert_array_equal(ctrl.predicted_states[0], ahead)


@pytest.mark.parametrize('pending', [[[np.nan, 0.0]], [[1.0, 2.0, 3.0]]])
def test_bad_pending_inputs_are_refused_and_the_plan_is_kept(pending):
    ctrl = GradientNMPC(get_model('unicycle'), 10, initial_sequence='random')
    ctrl.step([0.0, 5.0, 0.0])
    plan = ctrl.plan
    with pytest.raises(ValueError):
        ctrl.step([0.0, 5.0, 0.0], pending)
    np.testing.assert_array_equal(ctrl.plan, plan)


def test_h_min_above_h0_is_refused_alone_and_together():
    model = get_model('unicycle')
    with pytest.raises(ValueError, match='h_min'):
        GradientNMPC(model, 10, h0=1e-7, h_min=1e-6)
    ctrl = GradientNMPC(model, 10)
    with pytest.raises(ValueError, match='h_min'):
        ctrl.h_min = 2.0
    with pytest.raises(ValueError, match='h_min'):
        ctrl.configure(h0=1e-3, h_min=1e-2)
    assert (ctrl.h0, ctrl.h_min) == (1.0, 1e-6)
    ctrl.configure(h0=1e-7, h_min=1e-8)  # lowering both at once is fine in any order
    assert (ctrl.h0, ctrl.h_min) == (1e-7, 1e-8)


def test_configure_changes_all_or_nothing():
    ctrl = GradientNMPC(get_model('unicycle'), 10, initial_sequence='random')
    ctrl.step([0.0, 5.0, 0.0])
    plan = ctrl.plan
    with pytest.raises(ValueError, match='refinement'):
        ctrl.configure(horizon=20, refinement='nope')
    assert ctrl.horizon == 10 and ctrl.refinement == 'newton'
    np.testing.assert_array_equal(ctrl.plan, plan)
    with pytest.raises(ValueError, match='unknown setting'):
        ctrl.configure(horizn=5)
    ctrl.configure(horizon=20, u_max=[0.5, 0.5])
    assert ctrl.horizon == 20 and ctrl.plan.shape == (20, 2)
    assert np.all(np.abs(ctrl.plan) < 0.5)


@pytest.mark.parametrize('setting,value', [
    ('u_max', [1e308, 1e308]), ('u_max', [2 * MAGNITUDE_LIMIT, 1.0]),
    ('goal', [1e308, 0.0, 0.0]), ('goal', [0.0, 2 * MAGNITUDE_LIMIT, 0.0])])
def test_values_that_would_poison_the_plan_are_refused(setting, value):
    ctrl = GradientNMPC(get_model('unicycle'), 10, initial_sequence='random')
    ctrl.step([0.0, 5.0, 0.0])
    plan = ctrl.plan
    with pytest.raises(ValueError, match=setting):
        setattr(ctrl, setting, value)
    np.testing.assert_array_equal(ctrl.plan, plan)
    assert np.all(np.isfinite(ctrl.step([0.0, 4.9, 0.0])))
    ctrl.u_max = None  # and every accepted value leaves a working controller
    assert np.all(np.isfinite(ctrl.step([0.0, 4.8, 0.0])))
