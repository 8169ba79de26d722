"""The controller's safety rules, driven by injected timestamps (no ROS, no wall clock)."""

import math

from gradnmpc_ros import get_model
from gradnmpc_ros.core.watchdog import ClockMonitor, DivergenceMonitor, StateWatchdog, Throttle
import numpy as np
import pytest

UNICYCLE = get_model('unicycle')


def make_watchdog(timeout=0.5):
    """Return a watchdog on the unicycle's state check."""
    return StateWatchdog(UNICYCLE.check_state, timeout)


def test_no_state_yet_holds_with_the_reason():
    dog = make_watchdog()
    state, reason = dog.decide(now=10.0)
    assert state is None and reason == 'no state received yet'
    assert dog.age(now=10.0) is None


def test_the_staleness_rule_is_off_unless_a_timeout_is_given():
    dog = StateWatchdog(UNICYCLE.check_state)
    assert dog.timeout == 0.0
    dog.offer([0.0, 5.0, 0.0], now=1.0)
    assert dog.decide(now=1e6)[0] is not None and dog.age(now=11.0) == 10.0


def test_a_fresh_good_state_is_acted_on():
    dog = make_watchdog()
    assert dog.offer([0.0, 5.0, 0.0], now=1.0) is None
    state, reason = dog.decide(now=1.2)
    assert reason == '' and np.array_equal(state, [0.0, 5.0, 0.0])


def test_a_state_older_than_the_timeout_holds_until_a_new_one_arrives():
    dog = make_watchdog(timeout=0.5)
    dog.offer([0.0, 5.0, 0.0], now=1.0)
    assert dog.decide(now=1.5)[0] is not None
    state, reason = dog.decide(now=1.51)
    assert state is None and 'stale' in reason and '0.51' in reason
    dog.offer([0.0, 4.0, 0.0], now=2.0)
    assert np.array_equal(dog.decide(now=2.1)[0], [0.0, 4.0, 0.0])


def test_timeout_zero_disables_the_staleness_rule():
    dog = make_watchdog(timeout=0.0)
    dog.offer([0.0, 5.0, 0.0], now=1.0)
    assert dog.decide(now=1e6)[0] is not None


@pytest.mark.parametrize('bad, words', [
    ([math.nan, 5.0, 0.0], 'finite'),
    ([0.0, math.inf, 0.0], 'finite'),
    ([0.0, 5.0], '3'),
    ([0.0, 5.0, 0.0, 1.0], '3'),
])
def test_a_malformed_state_holds_until_a_good_one_arrives(bad, words):
    dog = make_watchdog()
    dog.offer([0.0, 5.0, 0.0], now=1.0)
    problem = dog.offer(bad, now=1.1)
    assert problem is not None and words in problem
    state, reason = dog.decide(now=1.1)
    assert state is None and reason == problem
    dog.offer([1.0, 1.0, 0.0], now=1.2)
    assert np.array_equal(dog.decide(now=1.2)[0], [1.0, 1.0, 0.0])


def test_a_state_outside_the_model_domain_is_malformed():
    satellite = get_model('satellite')

    def check(x):
        x = satellite.check_state(x)
        if not satellite.in_domain(x):
            raise ValueError('outside the domain')
        return x

    dog = StateWatchdog(check)
    assert 'domain' in dog.offer([1.0, 1.0, 1.0], now=0.0)
    assert dog.decide(now=0.0)[0] is None


def test_disabled_holds_whatever_the_state():
    dog = make_watchdog()
    dog.offer([0.0, 5.0, 0.0], now=1.0)
    dog.enabled = False
    state, reason = dog.decide(now=1.0)
    assert state is None and reason == 'disabled through ~/enable'
    dog.enabled = True
    assert dog.decide(now=1.0)[0] is not None


def test_the_rule_that_held_is_named_for_throttling_whatever_the_text():
    dog = make_watchdog(timeout=0.5)
    dog.decide(now=0.0)
    assert dog.held_by == 'no_state'
    dog.offer([0.0, 5.0, 0.0], now=1.0)
    texts = {dog.decide(now=t)[1] for t in (1.6, 1.7, 1.8)}
    assert len(texts) == 3 and dog.held_by == 'stale'  # the age is in the text, not the rule
    dog.offer([math.nan, 5.0, 0.0], now=2.0)
    dog.decide(now=2.0)
    assert dog.held_by == 'malformed'
    dog.offer([0.0, 5.0, 0.0], now=2.1)
    dog.decide(now=2.1)
    assert dog.held_by == ''
    dog.enabled = False
    dog.decide(now=2.1)
    assert dog.held_by == 'disabled'


def test_a_check_that_raises_anything_drops_the_state_as_malformed():
    def check(x):
        raise RuntimeError('the user domain check broke')

    dog = StateWatchdog(check)
    assert 'the user domain check broke' in dog.offer([0.0], now=0.0)
    assert dog.decide(now=0.0)[0] is None and dog.held_by == 'malformed'


def test_the_throttle_says_a_reason_once_per_period_and_a_changed_reason_at_once():
    throttle = Throttle(5.0)
    said = [t for t in np.arange(0.0, 12.0, 0.01) if throttle.ready('stale', t)]
    assert said == pytest.approx([0.0, 5.0, 10.0])
    assert throttle.ready('malformed', 10.5)      # another reason has its own period
    assert not throttle.ready('stale', 10.6)
    assert throttle.ready('stale', 10.6, changed=True)


def errors_over(times, errors):
    """Return a monitor of window 2 s fed these samples."""
    monitor = DivergenceMonitor(2.0)
    for t, e in zip(times, errors):
        monitor.add(t, e)
    return monitor


def test_a_state_error_growing_for_the_window_is_a_divergence():
    times = np.arange(0.0, 3.0, 0.01)
    growing = errors_over(times, np.exp(times))   # e^2 = 7.4-fold over 2 s
    ratio, first, last = growing.growth(times[-1])
    # the quarter means of e^t over [t - 2, t]: an independent closed form
    quarter = [np.mean(np.exp(times[(times >= times[-1] - 2 + q / 2)
                                    & (times < times[-1] - 2 + (q + 1) / 2 - 1e-9)]))
               for q in (0, 3)]
    assert (first, last) == pytest.approx(quarter, rel=0.02)
    assert 2.0 <= ratio < DivergenceMonitor.ERROR_GROWTH
    assert errors_over(times, np.exp(2 * times)).growth(times[-1])[0] >= 10.0


@pytest.mark.parametrize('name, errors', [
    ('converging', lambda t: np.exp(-t)),
    ('constant', lambda t: np.full_like(t, 3.0)),
    ('a push, then convergence', lambda t: np.where(t < 1.5, 1e-9, 5.0 * np.exp(-(t - 1.5)))),
    ('growing by less than two-fold', lambda t: 5.0 + 0.5 * t),
    ('noise at equilibrium', lambda t: 0.1 + 0.05 * np.random.default_rng(1).random(t.size)),
])
def test_no_divergence_without_sustained_growth(name, errors):
    times = np.arange(0.0, 3.0, 0.01)
    assert errors_over(times, errors(times)).growth(times[-1]) is None, name


def test_divergence_needs_samples_over_the_whole_window_and_zero_disables():
    times = np.arange(0.0, 1.0, 0.01)
    assert errors_over(times, np.exp(5 * times)).growth(1.0) is None   # only half a window
    off = DivergenceMonitor(0.0)
    for t in np.arange(0.0, 3.0, 0.01):
        off.add(t, math.exp(t))
    assert off.growth(3.0) is None
    times = np.arange(0.0, 3.0, 0.01)
    cleared = errors_over(times, np.exp(times))
    cleared.clear()
    assert cleared.growth(3.0) is None


def test_a_clock_that_stands_still_for_the_timeout_has_stopped():
    monitor = ClockMonitor(1.0)
    assert monitor.stopped_for(5.0, wall=0.0) == 0.0
    assert monitor.stopped_for(5.0, wall=0.9) == 0.0
    assert monitor.stopped_for(5.0, wall=1.5) == pytest.approx(1.5)
    assert monitor.stopped_for(5.01, wall=1.6) == 0.0          # it moves again
    monitor.timeout = 0.0
    assert monitor.stopped_for(5.01, wall=100.0) == 0.0       # 0 disables


def test_a_negative_or_nan_timeout_is_refused():
    for value in (-1.0, math.nan):
        with pytest.raises(ValueError, match='timeout'):
            make_watchdog(timeout=value)


def test_a_sample_that_could_not_be_read_holds_like_a_malformed_one():
    dog = make_watchdog()
    dog.offer([0.0, 5.0, 0.0], now=1.0)
    problem = dog.reject("names ['a', 'b', 'c'] are not x, y, theta")
    assert problem == "dropped a malformed state: names ['a', 'b', 'c'] are not x, y, theta"
    assert dog.decide(now=1.0) == (None, problem)
    dog.offer([0.0, 4.0, 0.0], now=1.1)
    assert np.array_equal(dog.decide(now=1.1)[0], [0.0, 4.0, 0.0])


def test_before_any_decision_the_rule_that_holds_is_no_state():
    assert make_watchdog().held_by == 'no_state'


def quarters(means, window=2.0, per_quarter=10, now=10.0):
    """Return a monitor fed piecewise-constant errors: ``means[q]`` over quarter q."""
    monitor = DivergenceMonitor(window)
    step = window / len(means) / per_quarter
    for q, mean in enumerate(means):
        for i in range(per_quarter):
            monitor.add(now - window + (q * per_quarter + i) * step, mean)
    monitor.add(now, means[-1])
    return monitor


@pytest.mark.parametrize('means, ratio', [
    ((1.0, 1.2, 1.5, 2.5), 2.5),          # growing; only the last quarter is twice the first
    ((1.0, 1.5, 1.8, 2.0), 2.0),          # exactly two-fold counts
    ((0.5, 1.0, 1.5, 2.0), 4.0),
    ((0.0, 1.0, 2.0, 3.0), math.inf),     # from zero
    ((1.0, 1.0, 2.0, 3.0), None),         # a plateau is not growth
    ((1.0, 3.0, 2.0, 4.0), None),         # nor a dip
    ((1.0, 1.4, 1.8, 2.5), 2.5),
    ((1.0, 1.4, 1.8, 1.99), None),        # short of two-fold
])
def test_growth_compares_the_quarter_means(means, ratio):
    found = quarters(means).growth(10.0)
    if ratio is None:
        assert found is None
    else:
        assert found == (pytest.approx(ratio), means[0], means[-1])


def test_growth_needs_eight_samples_and_none_when_the_samples_are_old():
    sparse = DivergenceMonitor(2.0)
    for t, e in zip((8.1, 8.6, 9.1, 9.6), (1.0, 2.0, 3.0, 4.0)):
        sparse.add(t, e)
    assert sparse.growth(9.9) is None                   # one sample per quarter is too few
    assert quarters((1.0, 2.0, 3.0, 4.0), per_quarter=2).growth(10.0) is not None
    assert quarters((1.0, 2.0, 3.0, 4.0)).growth(30.0) is None   # nothing in the window


def test_a_clock_monitor_measures_from_when_the_value_last_changed():
    monitor = ClockMonitor(1.0)
    monitor.stopped_for(5.0, wall=100.0)
    assert monitor.stopped_for(5.0, wall=101.0) == 1.0    # exactly the timeout: stopped
    assert monitor.stopped_for(5.0, wall=102.5) == 2.5


def test_eight_samples_with_one_at_the_start_of_the_window_are_enough():
    monitor = DivergenceMonitor(2.0)
    for t, e in zip((8.0, 8.6, 8.7, 9.1, 9.2, 9.6, 9.7, 9.8), (1, 2, 2, 3, 3, 4, 4, 4)):
        monitor.add(t, float(e))
    assert monitor.growth(10.0) == (4.0, 1.0, 4.0)


def test_a_short_window_sees_growth_too():
    assert quarters((1.0, 2.0, 3.0, 4.0), window=0.5).growth(10.0) is not None


def fed(samples, window=2.0):
    """Return a DivergenceMonitor that was given the (time, error) ``samples`` in order."""
    monitor = DivergenceMonitor(window)
    for t, e in samples:
        monitor.add(t, e)
    return monitor


# every 0.25 s over [8, 10]: quarters [8, 8.5) .. [9.5, 10] hold (0, 2), (3, 3), (4, 4), (6, 6, 6)
EDGE = list(zip(np.arange(8.0, 10.01, 0.25), (0.0, 2.0, 3.0, 3.0, 4.0, 4.0, 6.0, 6.0, 6.0)))


def test_the_sample_at_the_window_start_belongs_to_the_first_quarter():
    # first quarter mean (0 + 2) / 2 = 1, last 6: by hand
    assert fed(EDGE).growth(10.0) == (6.0, 1.0, 6.0)


def test_a_repeated_time_is_not_a_clock_going_back():
    assert fed(EDGE + [(10.0, 6.0)]).growth(10.0) == (6.0, 1.0, 6.0)
    assert fed(EDGE + [(9.9, 6.0)]).growth(10.0) is None     # back in time: start again


def test_a_zero_window_is_off_even_with_many_samples_at_one_time():
    assert fed([(1.0, float(k)) for k in range(10)], window=0.0).growth(1.0) is None
