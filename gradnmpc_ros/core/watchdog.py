"""
The controller's safety rules in one small class: may it act on the latest state, and if not, why.

No ROS here: the node passes states and times in (its clock, so simulated time works) and
publishes u_d (zero input) whenever :meth:`StateWatchdog.decide` says hold.
"""

import math

import numpy as np

__all__ = ['StateWatchdog', 'WATCHDOG_RULES']

WATCHDOG_RULES = (
    'disabled through ~/enable -> publish u_d',
    'no state received yet -> publish u_d',
    'the latest state message is malformed (wrong size, non-finite, names that do not match the '
    "model's state labels, outside the model's domain) -> drop it, publish u_d until a good one "
    'arrives',
    'the latest good state was received more than state_timeout seconds ago on the node clock '
    '(0 disables the rule) -> publish u_d',
    'otherwise run one step of Algorithm 1 on the latest state',
)


class StateWatchdog:
    """
    Decide in one place whether the controller may act on the latest state.

    The rules, checked in this order (see ``WATCHDOG_RULES``):

    1. disabled -> hold (publish u_d);
    2. no state received yet -> hold;
    3. the latest state sample was malformed -> hold until a good one arrives;
    4. the latest good state is older than ``timeout`` seconds (``0`` disables) -> hold;
    5. otherwise act on the latest state.

    Time is whatever clock the caller passes (the node clock, so simulated time works), which
    lets tests inject timestamps.  The age of a state is measured from when it was received,
    not from its header stamp, so a robot whose clock has another epoch is judged correctly.

    Parameters
    ----------
    check : callable
        ``check(x) -> ndarray`` returns the state as a float array of shape (n,) or raises
        ValueError naming the problem (e.g. ``Model.check_state`` plus a domain test).
    timeout : float
        Maximum age of the latest state [s]; ``0`` disables the staleness rule.

    """

    def __init__(self, check, timeout=0.0):
        self._check = check
        self.timeout = timeout
        self.enabled = True
        self._state = None
        self._received = None
        self._problem = None

    @property
    def timeout(self):
        """Maximum state age [s]; ``0`` disables the staleness rule."""
        return self._timeout

    @timeout.setter
    def timeout(self, value):
        value = float(value)
        if not math.isfinite(value) or value < 0.0:
            raise ValueError(f'timeout must be a finite number >= 0, got {value!r}')
        self._timeout = value

    def offer(self, x, now):
        """
        Take a state sample received at time ``now`` [s].

        Parameters
        ----------
        x : array_like, shape (n,)
            The measured state.
        now : float
            Receipt time on the node clock [s].

        Returns
        -------
        str or None
            The reason the sample was dropped, or None when it was accepted.

        """
        try:
            state = self._check(x)
        except (ValueError, TypeError) as error:
            self._problem = f'dropped a malformed state: {error}'
            return self._problem
        self._state = np.array(state, dtype=float)
        self._received = float(now)
        self._problem = None
        return None

    def age(self, now):
        """Seconds since the latest good state was received, or None if there is none."""
        if self._received is None:
            return None
        return float(now) - self._received

    def decide(self, now):
        """
        Apply the rules at time ``now`` [s].

        Returns
        -------
        state : ndarray, shape (n,), or None
            The state to act on, or None when the controller must publish u_d.
        reason : str
            Why the controller holds (empty when ``state`` is not None).

        """
        if not self.enabled:
            return None, 'disabled through ~/enable'
        if self._problem is not None:
            return None, self._problem
        if self._state is None:
            return None, 'no state received yet'
        age = self.age(now)
        if self._timeout > 0.0 and age > self._timeout:
            return None, (f'state is stale: last received {age:.3f} s ago '
                          f'(state_timeout {self._timeout:g} s)')
        return self._state, ''

    def reject(self, problem):
        """Record a sample that could not even be read (e.g. wrong state names)."""
        self._problem = f'dropped a malformed state: {problem}'
        return self._problem
