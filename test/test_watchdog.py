"""The controller's safety rules, driven by injected timestamps (no ROS, no wall clock)."""

import math

from gradnmpc_ros import get_model
from gradnmpc_ros.core.watchdog import StateWatchdog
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
