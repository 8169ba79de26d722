"""
The nodes' safety rules and health checks, in small ROS-free classes.

* :class:`StateWatchdog`: may the controller act on the latest state, and if not, why;
* :class:`StateCheck`: is a state sample well formed for the model (its check);
* :class:`DivergenceMonitor`: has the state error been growing for a while;
* :class:`ClockMonitor`: has the node clock (simulated time) stopped;
* :class:`Throttle`: say a repeated warning once per period and reason, not per text.

No ROS here: the node passes states and times in (its clock, so simulated time works, or the
wall clock where the node clock itself is watched) and publishes u_d (zero input) whenever
:meth:`StateWatchdog.decide` says hold.
"""

import collections
import math

import numpy as np

__all__ = ['ClockMonitor', 'DivergenceMonitor', 'StateCheck', 'StateWatchdog', 'Throttle',
           'WATCHDOG_RULES']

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
        self.held_by = 'no_state'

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
        except Exception as error:  # the check runs the model's (maybe user) code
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
            Why the controller holds (empty when ``state`` is not None). The rule that held
            is left in :attr:`held_by` (``'disabled'``, ``'malformed'``, ``'no_state'``,
            ``'stale'``, or ``''``): the text varies (ages, values), the rule does not, so
            repeated warnings are throttled by it.

        """
        verdict = self._verdict(now)
        self.held_by = verdict[2]
        return verdict[:2]

    def _verdict(self, now):
        if not self.enabled:
            return None, 'disabled through ~/enable', 'disabled'
        if self._problem is not None:
            return None, self._problem, 'malformed'
        if self._state is None:
            return None, 'no state received yet', 'no_state'
        age = self.age(now)
        if self._timeout > 0.0 and age > self._timeout:
            return None, (f'state is stale: last received {age:.3f} s ago '
                          f'(state_timeout {self._timeout:g} s)'), 'stale'
        return self._state, '', ''

    def reject(self, problem):
        """Record a sample that could not even be read (e.g. wrong state names)."""
        self._problem = f'dropped a malformed state: {problem}'
        return self._problem


class StateCheck:
    """
    The check of a state sample for :class:`StateWatchdog`: the model's, a magnitude, its domain.

    Parameters
    ----------
    model : Model
        Its ``check_state`` (shape, finite values) and ``in_domain``.
    magnitude : float
        A state with a component beyond +-magnitude is malformed (no robot's units need it).

    """

    def __init__(self, model, magnitude=math.inf):
        self.model = model
        self.magnitude = float(magnitude)

    def __call__(self, x):
        """Return ``x`` as a valid state or raise ValueError naming the problem."""
        x = self.model.check_state(x)
        if np.max(np.abs(x)) > self.magnitude:
            raise ValueError(f'state {np.array2string(np.asarray(x), precision=4)} has a '
                             f'component beyond +-{self.magnitude:g}')
        if not self.model.in_domain(x):
            raise ValueError(f'state {np.array2string(np.asarray(x), precision=4)} is outside '
                             f'the domain of model {self.model.name!r}')
        return x


class Throttle:
    """
    Decide when to say a repeated message: at most once per ``period`` for each reason.

    The reason is a key chosen by the caller (e.g. the watchdog rule ``'stale'``), never the
    text, which may carry a changing number (an age, a value).

    Parameters
    ----------
    period : float
        Seconds between two sayings of the same reason, on the caller's clock.

    """

    def __init__(self, period):
        self.period = float(period)
        self._said = {}

    def ready(self, key, now, changed=False):
        """
        Return whether to say the message of reason ``key`` at time ``now`` [s].

        True when ``changed`` (the caller's reason just changed: say it at once), or when
        ``key`` was not said within the last ``period``; the saying is then recorded.
        """
        if changed or now - self._said.get(key, -math.inf) >= self.period:
            self._said[key] = now
            return True
        return False


class DivergenceMonitor:
    """
    Tell whether the state error |x_k - x_d| has been growing for ``window`` seconds.

    The last ``window`` seconds of samples are cut into four equal quarters. The error is
    growing when the mean of each quarter exceeds the mean of the one before and the last
    quarter's mean is at least ``GROWTH`` times the first's: a jump (a push, a new goal)
    followed by convergence is not growth, a noisy equilibrium rarely quadruples in order,
    and a diverging loop is seen within one window. ``ERROR_GROWTH`` times is an error.

    Parameters
    ----------
    window : float
        Seconds of growth that make a divergence [caller's clock]; 0 disables the monitor.

    """

    GROWTH = 2.0
    ERROR_GROWTH = 10.0
    QUARTERS = 4

    def __init__(self, window):
        self.window = window
        self._samples = collections.deque()

    @property
    def window(self):
        """Seconds of growth that make a divergence; 0 disables."""
        return self._window

    @window.setter
    def window(self, value):
        value = float(value)
        if not math.isfinite(value) or value < 0.0:
            raise ValueError(f'window must be a finite number >= 0, got {value!r}')
        self._window = value

    def clear(self):
        """Forget the samples (e.g. after a new goal: the error jumps by design)."""
        self._samples.clear()

    def add(self, now, error):
        """Record the state error ``error`` at time ``now`` [s]."""
        samples = self._samples
        if samples and now < samples[-1][0]:
            samples.clear()  # the clock went back (a simulator restart): start again
        samples.append((float(now), float(error)))
        while samples and samples[0][0] < now - self._window:
            samples.popleft()

    def growth(self, now):
        """
        Return (ratio, first, last): the growth over the window, or None when not growing.

        ``first`` and ``last`` are the mean errors of the first and last quarter; ``ratio``
        is last / first. None when disabled, when the samples do not yet span most of the
        window, or when the quarters do not increase by ``GROWTH`` in all.
        """
        if self._window <= 0.0 or len(self._samples) < 2 * self.QUARTERS:
            return None
        start = now - self._window
        samples = [(t, e) for t, e in self._samples if t >= start]
        if not samples or samples[0][0] > start + self._window / self.QUARTERS:
            return None
        quarter = self._window / self.QUARTERS
        parts = [[] for _ in range(self.QUARTERS)]
        for t, e in samples:
            parts[min(int((t - start) / quarter), self.QUARTERS - 1)].append(e)
        if not all(parts):
            return None
        means = [sum(part) / len(part) for part in parts]
        increasing = all(b > a for a, b in zip(means, means[1:]))
        if not increasing or not means[-1] >= self.GROWTH * means[0]:
            return None
        ratio = means[-1] / means[0] if means[0] > 0.0 else math.inf
        return ratio, means[0], means[-1]


class ClockMonitor:
    """
    Tell whether a clock under watch (the node clock, simulated time) has stopped.

    The caller feeds the watched time together with a wall (steady) time; the clock has
    stopped when the watched time has not changed for ``timeout`` wall seconds.

    Parameters
    ----------
    timeout : float
        Wall seconds without a change that make a stopped clock; 0 disables the monitor.

    """

    def __init__(self, timeout):
        self.timeout = float(timeout)
        self._value = None
        self._since = None

    def stopped_for(self, value, wall):
        """Return the wall seconds the clock has stood at ``value``, or 0.0 when it runs."""
        if value != self._value:
            self._value, self._since = value, wall
            return 0.0
        held = wall - self._since
        return held if self.timeout > 0.0 and held >= self.timeout else 0.0
