"""
The one time line and convergence rule of a run, shared by ``experiment`` and ``plot``.

Tick k is the run's k-th state (state 0 = x0, the first state the simulator published); its
time is the state's stamp minus the stamp of state 0 (the simulator's clock: simulated time in
lockstep, the node clock in real time). The run converged at the first tick from which every
state error |x_k - x_d| stays below the tolerance. ``experiment`` applies the rule to the states
it watched, ``plot --convergence`` to the states of the log, so both name the same tick and
time for the same run. ``plot`` zooms by default to the action, where :func:`action_end`
says. No ROS and no matplotlib here: both tools import it cheaply.
"""

import math
from typing import Optional, Sequence

import numpy as np


def convergence_tick(errors: Sequence[float], tolerance: float) -> Optional[int]:
    """
    Return the first tick from which every error stays below ``tolerance``, or None.

    Parameters
    ----------
    errors : (K,) array_like
        State error per tick.
    tolerance : float
        Threshold (strict: an error equal to it does not count as converged).

    """
    values = np.asarray(errors, dtype=float)
    above = np.nonzero(~(values < tolerance))[0]
    if not len(values):
        return None
    if not len(above):
        return 0
    return None if above[-1] == len(values) - 1 else int(above[-1] + 1)


#: ``plot`` zooms by default to this many times a run's settling time (the action)...
ACTION_SPAN = 3.0
#: ... where a run has settled once its state error stays below this fraction of its largest
#: error (the rule above with a tolerance relative to the run, so it needs no unit) ...
SETTLED_FRACTION = 1e-3
#: ... and shows at least this many ticks.
ACTION_MIN_TICKS = 20


def action_end(t: Sequence[float], errors: Sequence[float], ts: float) -> Optional[float]:
    """
    Return where ``plot``'s default window ends, or None to show the whole run.

    The run settles at the first tick from which its error stays below
    :data:`SETTLED_FRACTION` of its largest error (:func:`convergence_tick`); the window ends
    :data:`ACTION_SPAN` settling times after the run's start, and no sooner than
    :data:`ACTION_MIN_TICKS` ticks of ``ts``. None when the run never settles or the window
    would hold the whole run anyway.

    Parameters
    ----------
    t : (K,) array_like
        Time of each tick [s] (the run's start is ``t[0]``).
    errors : (K,) array_like
        State error per tick.
    ts : float
        Sampling period [s] (``inf`` when unknown: the minimum is then ignored).

    """
    t, values = np.asarray(t, dtype=float), np.asarray(errors, dtype=float)
    finite = values[np.isfinite(values)]
    if len(t) < 2 or not len(finite) or not finite.max() > 0:
        return None
    settled = convergence_tick(values, SETTLED_FRACTION * float(finite.max()))
    if settled is None:
        return None
    span = ACTION_SPAN * (t[settled] - t[0])
    if math.isfinite(ts):
        span = max(span, ACTION_MIN_TICKS * ts)
    end = t[0] + span
    return float(end) if end < t[-1] else None
