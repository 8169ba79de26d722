"""CommandHistory: which commands act before the next one, and a timer loop that uses it."""

from gradnmpc_ros import CommandHistory, get_model, GradientNMPC, PAPER_EXAMPLES, Plant
import numpy as np
import pytest

TS = 0.01


def test_a_command_in_time_for_the_next_step_has_nothing_pending():
    history = CommandHistory([0.0, 0.0])
    history.record(0.0, [1.0, 1.0])
    assert history.pending(state_time=0.0, now=0.004, ts=TS, latency=0.001).shape == (0, 2)


def test_a_late_command_waits_for_the_steps_that_run_on_earlier_ones():
    history = CommandHistory([0.0])
    for k, t in enumerate([0.003, 0.013, 0.023]):
        history.record(t, [float(k + 1)])
    # State of t = 0.02, read at 0.029: the command sent now misses the step at 0.03, which
    # runs on the command sent at 0.023 (arrived 0.024); the step at 0.04 is ours.
    np.testing.assert_array_equal(history.pending(0.02, 0.029, TS, 0.002), [[3.0]])
    # Read at 0.035 (a stale state): the steps at 0.03 and 0.04... only 0.03 is before ours.
    np.testing.assert_array_equal(history.pending(0.02, 0.035, TS, 0.002), [[3.0]])
    # The state of t = 0.0 read at 0.025: steps 0.01 and 0.02 ran on the commands sent at
    # 0.003 and 0.013, and the step at 0.03 is ours.
    np.testing.assert_array_equal(history.pending(0.0, 0.025, TS, 0.002), [[1.0], [2.0]])


def test_before_any_command_the_plant_holds_u_d_and_the_count_is_bounded():
    history = CommandHistory([0.0, 0.0], max_steps=5)
    np.testing.assert_array_equal(history.pending(0.0, 0.0095, TS, 0.001), [[0.0, 0.0]])
    assert len(history.pending(0.0, 10.0, TS)) == 5
    assert len(history.pending(5.0, 1.0, TS)) == 0  # a stamp ahead of now: nothing pending


def test_old_commands_are_forgotten_but_the_one_in_effect_is_kept():
    history = CommandHistory([0.0], keep=0.05)
    history.record(0.0, [7.0])
    history.record(1.0, [8.0])
    assert history.applied_at(0.5, 0.0)[0] == 7.0
    assert history.applied_at(1.5, 0.0)[0] == 8.0
    history.record(0.5, [9.0])  # the clock went back (simulated time restarted)
    assert history.applied_at(0.6, 0.0)[0] == 9.0 and history.applied_at(0.4, 0.0)[0] == 0.0


def timer_loop(name, phase, latency, compensate, ticks=400):
    """
    Run a plant stepping at j ts and a controller ticking at j ts + phase, offline.

    The plant's step at (j + 1) ts uses the latest command that arrived before it (sent +
    latency); with phase + latency > ts a command misses the next step, the real-time case.
    Returns the first tick from which the state error stays below 1e-3.
    """
    example = PAPER_EXAMPLES[name]
    model = get_model(name)
    ctrl = GradientNMPC(model, example.horizon, initial_sequence=example.initial_sequence,
                        seed=1)
    plant = Plant(model, example.x0)
    history = CommandHistory(model.equilibrium_input)
    state, state_time, errors = plant.state, 0.0, []
    for j in range(ticks):
        now = j * TS + phase
        pending = history.pending(state_time, now, TS, latency) if compensate else None
        history.record(now, ctrl.step(state, pending))
        state = plant.step(history.applied_at((j + 1) * TS, latency))
        state_time = (j + 1) * TS
        errors.append(np.linalg.norm(state - ctrl.goal))
    outside = np.flatnonzero(np.array(errors) >= 1e-3)
    return int(outside[-1]) + 1 if outside.size else 0


@pytest.mark.parametrize('name', ['unicycle', 'double_chain', 'satellite'])
@pytest.mark.parametrize('phase,latency', [(0.002, 0.001), (0.006, 0.005), (0.009, 0.003)])
def test_a_timer_controller_with_compensation_converges_like_lockstep(name, phase, latency):
    lockstep = timer_loop(name, 0.0, 0.0, compensate=False)
    late = phase + latency > TS
    ticks = timer_loop(name, phase, latency, compensate=True)
    assert ticks <= lockstep + (1 if late else 0)
    if late:  # the reference: without compensation the same timing costs many ticks
        assert timer_loop(name, phase, latency, compensate=False) > 1.5 * lockstep


def test_memory_stays_bounded_by_keep_and_a_repeated_time_is_not_a_restart():
    history = CommandHistory([0.0], keep=0.05)
    for k in range(10000):
        history.record(0.01 * k, [float(k)])
    assert len(history._times) <= 7 and len(history._inputs) == len(history._times)
    history = CommandHistory([0.0], keep=0.05)
    history.record(0.0, [7.0])
    history.record(1.0, [8.0])
    history.record(1.0, [9.0])           # two commands in one clock reading: both kept
    assert history.applied_at(0.5, 0.0)[0] == 7.0 and history.applied_at(1.5, 0.0)[0] == 9.0


def test_a_step_exactly_at_the_arrival_counts_and_the_defaults_are_documented():
    history = CommandHistory([0.0])
    assert (history.max_steps, history.keep) == (50, 2.0)
    history.record(0.0, [1.0])
    # steps at 0.01, 0.02 and 0.03 <= now + latency = 0.03 (0.03 / 0.01 is 2.9999999999999996)
    assert history.pending(state_time=0.0, now=0.03, ts=0.01).shape == (3, 1)
    assert history.pending(state_time=0.0, now=0.025, ts=0.01, latency=0.005).shape == (3, 1)
    assert history.pending(state_time=0.0, now=10.0, ts=0.01).shape == (50, 1)
