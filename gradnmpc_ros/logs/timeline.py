"""
The one time line and convergence rule of a run, shared by ``experiment`` and ``plot``.

Tick k is the run's k-th state (state 0 = x0, the first state the simulator published); its
time is the state's stamp minus the stamp of state 0 (the simulator's clock: simulated time in
lockstep, the node clock in real time). The run converged at the first tick from which every
state error |x_k - x_d| stays below the tolerance. ``experiment`` applies the rule to the states
it watched, ``plot --convergence`` to the states of the log, so both name the same tick and
time for the same run. No ROS and no matplotlib here: both tools import it cheaply.
"""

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
