"""Tests of gradnmpc_ros.experiment.watch: the stop rule over the states seen (no ROS)."""

from gradnmpc_ros.experiment.watch import Watch
import pytest


def test_convergence_needs_the_error_below_tolerance_for_the_settle_time():
    watch = Watch([0.0, 0.0], 0.01, tolerance=0.1, settle_time=0.04)
    for k, error in enumerate([1.0, 0.05, 0.2, 0.05, 0.05, 0.05, 0.05, 0.05]):
        watch.on_state(100.0 + 0.01 * k, [error, 0.0])
        assert watch.converged == (k == 7), k
    assert watch.below_since == pytest.approx(0.03)


def test_states_after_the_time_limit_do_not_count():
    watch = Watch([0.0, 0.0], 0.01, tolerance=0.1, settle_time=0.02, max_time=0.03)
    for k, error in enumerate([1.0, 1.0, 1.0, 1.0, 0.05, 0.05, 0.05, 0.05]):
        watch.on_state(0.01 * k, [error, 0.0])
    assert watch.time == pytest.approx(0.03) and watch.states == 4 and not watch.converged


def test_a_state_offered_again_is_not_another_tick():
    # The lockstep simulator re-publishes state 0 until the first command: the convergence tick
    # counts plant steps, so it is the same with state 0 seen once or three times.
    ticks = []
    for repeats in (1, 3):
        watch = Watch([0.0, 0.0], 0.01, tolerance=0.1, settle_time=0.02)
        for k, error in enumerate([1.0, 0.5, 0.05, 0.05, 0.05]):
            for _ in range(repeats if k == 0 else 1):
                watch.on_state(0.01 * k, [error, 0.0])
        ticks.append((watch.convergence(), watch.states))
    assert ticks[0] == ticks[1] == ((2, pytest.approx(0.02)), 5), ticks


def test_a_tracking_run_stops_after_the_reference_end_and_measures_after_the_first_lap():
    # A reference that stays at its last point from t = 0.03 s: the robot sits there from the
    # start, but the run waits for the end plus settle_time; the tracking error counts from
    # the time given (the first lap), the position only for the unicycle.
    from gradnmpc_ros import get_model, Reference
    model = get_model('unicycle', ts=0.01)
    reference = Reference(model, [0.0, 0.03], [[0.0, 0.0, 0.0], [0.3, 0.4, 0.0]])
    watch = Watch(reference.goal, 0.01, tolerance=0.1, settle_time=0.02)
    watch.follow(model, reference, counted_from=0.015)
    for k in range(8):
        watch.on_state(5.0 + 0.01 * k, [0.3, 0.4, 0.05])
        assert watch.converged == (k >= 5), k
    errors = [0.5, 1 / 3, 1 / 6] + [0.0] * 5              # |(0.3, 0.4) - r(t)| from t = 0
    assert watch.tracking_errors == pytest.approx(errors)
    rms, peak, count = watch.tracking()
    assert count == 6 and peak == pytest.approx(1 / 6) and rms == pytest.approx(1 / 6 / 6 ** 0.5)
