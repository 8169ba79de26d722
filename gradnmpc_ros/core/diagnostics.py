"""
The controller's /diagnostics content: the tick statistics and the key-values of its status.

No ROS here: :class:`~.supervisor.Supervisor` counts the ticks and builds the status (its
``health``); the node writes it into a diagnostic_msgs/DiagnosticStatus (the levels below are
that message's OK, WARN and ERROR).
"""

import collections
import math

import numpy as np

from . import kernels

__all__ = ['diagnostic_text', 'diagnostic_values', 'ERROR', 'OK', 'RECENT_TICKS',
           'TickStatistics', 'WARN']

OK, WARN, ERROR = 0, 1, 2  # the levels of /diagnostics (diagnostic_msgs/DiagnosticStatus)
RECENT_TICKS = 10000  # ticks kept for the compute-time percentile on /diagnostics


def diagnostic_text(value):
    """Return a /diagnostics value as its text: ``n/a`` for None, 6 digits for a float."""
    if value is None:
        return 'n/a'
    return f'{value:.6g}' if isinstance(value, float) else str(value)


def diagnostic_values(stats, controller, age, enabled):
    """
    Return the key-values of /diagnostics, None where not known yet (:func:`diagnostic_text`).

    Parameters
    ----------
    stats : TickStatistics
        The counters of the ticks.
    controller : GradientNMPC
        Algorithm 1 (its model, backend and horizon).
    age : float or None
        Seconds since the latest good state was received (None: none yet).
    enabled : bool
        Whether the controller is enabled (``~/enable``).

    """
    last = stats.last
    times = stats.window_times
    recent = list(stats.recent_times)
    model = controller.model
    return {
        'model': model.name,
        'backend': kernels.backend_label(controller.backend, model),
        'horizon': controller.horizon,
        'predicted error': None if last is None else last.predicted_error,
        'state error': None if last is None else last.state_error,
        'sigma_min': None if last is None else last.sigma_min,
        'mean compute time [ms]': 1e3 * float(np.mean(times)) if times else None,
        'max compute time [ms]': 1e3 * float(np.max(times)) if times else None,
        f'mean compute time, last {RECENT_TICKS} ticks [ms]':
            1e3 * float(np.mean(recent)) if recent else None,
        f'p99 compute time, last {RECENT_TICKS} ticks [ms]':
            1e3 * float(np.percentile(recent, 99)) if recent else None,
        'max |u|': stats.max_input,
        'ticks': stats.ticks,
        'overruns': stats.overruns,
        'halvings': stats.halvings,
        'open-loop ticks': stats.open_loop,
        'held ticks (u_d)': stats.held,
        're-seeds': stats.reseeds,
        'last re-seed': stats.last_reseed,
        'failed steps': stats.failed,
        'state age [s]': age,
        'enabled': enabled,
    }


class TickStatistics:
    """Counters for /diagnostics: totals since start and a window since the last report."""

    def __init__(self):
        self.ticks = 0
        self.overruns = 0
        self.halvings = 0
        self.open_loop = 0
        self.held = 0
        self.failed = 0
        self.failure = None               # the last failed step's reason, while failing
        self.reseeds = 0
        self.last_reseed = None           # the reason of the last re-seed of the plan
        self.last = None
        self.max_input = 0.0
        self.recent_times = collections.deque(maxlen=RECENT_TICKS)
        self.new_window()

    def new_window(self):
        """Start a new reporting window."""
        self.window_times = []
        self.window_sigma = math.inf
        self.window_overruns = 0
        self.window_failed = 0
        self.window_reseeds = 0

    def fail(self, reason):
        """Count a tick whose step raised."""
        self.failed += 1
        self.window_failed += 1
        self.failure = reason

    def add(self, diag, tick_time, period, u):
        """
        Count one tick: core diagnostics, wall time of the whole tick [s], the command.

        The compute times kept are those of the whole tick (state checks, Algorithm 1, the
        command and every per-tick output), not only the core's step (``diag.compute_time``,
        on ``~/compute_time``): that is what must fit in ts.
        """
        self.ticks += 1
        self.failure = None
        self.last = diag
        self.max_input = max(self.max_input, float(np.max(np.abs(u))) if len(u) else 0.0)
        self.recent_times.append(float(tick_time))
        self.halvings += int(diag.halvings)
        self.open_loop += int(bool(diag.open_loop))
        if diag.reseeded:
            self.reseeds += 1
            self.window_reseeds += 1
            self.last_reseed = diag.reseeded
        self.window_times.append(float(tick_time))
        if math.isfinite(diag.sigma_min):
            self.window_sigma = min(self.window_sigma, float(diag.sigma_min))
        if tick_time > period:
            self.overruns += 1
            self.window_overruns += 1
