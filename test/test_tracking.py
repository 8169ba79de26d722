"""Tests of core/tracking.py: time zero, the tick clock and the progress of a reference."""

from gradnmpc_ros import get_model
from gradnmpc_ros.core.reference import Reference
from gradnmpc_ros.core.tracking import Tracking
import numpy as np

MODEL = get_model('double_chain', ts=0.01)


def reference(count=11, span=1.0):
    """Return a straight reference of ``count`` points over ``span`` seconds."""
    times = np.linspace(0.0, span, count)
    return Reference(MODEL, times, np.outer(times, np.ones(MODEL.state_dim)))


def test_counted_ticks_plan_at_the_times_closed_loop_uses_bit_for_bit():
    # the lockstep simulator's stamps k * 10 ms, read as k * 1e7 * 1e-9 s, are not k * 0.01
    # in floating point for a quarter of the k; the counted clock is
    tracking = Tracking(0.01, counted=True)
    tracking.follow(reference(), 'reference')
    times = [tracking.tick_time(k * 10**7 * 1e-9 + 3.0) for k in range(3000)]
    assert times == [0.0 + k * 0.01 for k in range(3000)]
    assert sum(k * 10**7 * 1e-9 != k * 0.01 for k in range(3000)) > 500


def test_a_state_left_unanswered_restarts_the_count_from_the_state_time():
    tracking = Tracking(0.01, counted=True)
    tracking.follow(reference(), 'reference', start=1.0)
    assert tracking.tick_time(1.0) == 0.0 and tracking.tick_time(1.01) == 0.01
    assert tracking.tick_time(1.03) == 1.03 - 1.0          # 1.02 was skipped
    assert tracking.tick_time(1.04) == (1.03 - 1.0) + 0.01


def test_timer_ticks_take_the_state_time_from_the_start_or_the_first_tick():
    tracking = Tracking(0.01)
    assert tracking.tick_time(5.0) is None                  # not tracking
    tracking.follow(reference(), 'plan')
    assert tracking.tick_time(5.0) == 0.0 and tracking.tick_time(5.013) == 5.013 - 5.0
    tracking.follow(reference(), 'plan', start=4.0)
    assert tracking.tick_time(5.013) == 5.013 - 4.0


def test_progress_counts_the_points_passed_and_the_end_is_said_once():
    tracking = Tracking(0.1)
    line = tracking.follow(reference(), 'reference')
    assert line == 'reference: tracking 11 points over 1 s (0 .. 1 s) from the next tick'
    assert tracking.progress() == 'tracking 11 points: waiting for the first tick'
    assert tracking.ticked(tracking.tick_time(0.0), 0.5) is None
    assert tracking.ticked(tracking.tick_time(0.45), 0.012) is None
    assert tracking.progress() == 'tracking 5 of 11 points, error 0.012'
    said = tracking.ticked(tracking.tick_time(1.0), 0.001)
    assert said.startswith('reference: reached the end of the reference (11 points)')
    assert tracking.ticked(tracking.tick_time(1.1), 0.001) is None
    assert tracking.progress() == 'reached end of the 11 points, error 0.001'
    assert tracking.cancel() and not tracking.cancel() and tracking.progress() is None
