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
