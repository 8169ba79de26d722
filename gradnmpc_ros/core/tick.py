"""The record of one tick of Algorithm 1 (:class:`~gradnmpc_ros.core.nmpc.GradientNMPC`)."""

import math
from typing import NamedTuple


class TickDiagnostics(NamedTuple):
    """
    What one pass of Algorithm 1 did.

    Attributes
    ----------
    predicted_error_before : float
        |e_{k,M}| under the sequence u_{k,M} the tick started from, eq. (6).
    predicted_error : float
        |phi_M(x_k, v_{k,M}) - x_d| under the refined sequence (the left side of (21)).
    state_error : float
        |x_k - x_d|; tracking, |x_k - r(t_k)| (angles modulo 2 pi), the tracking error.
    step_size : float
        h, the Armijo step; 0 when the search failed (open loop) or was skipped.
    halvings : int
        How many times h was halved.
    sigma_min : float
        Smallest singular value of D_k among its n rows (0 when n > mM); NaN when skipped.
    open_loop : bool
        True when no step decreased the predicted error (h = 0).
    skipped : bool
        True when |e_{k,M}| was at or below ``error_tolerance`` and the search was not run.
    compute_time : float
        Wall time of the tick in seconds.
    reseeded : str
        Why the plan was replaced by a fresh random sequence this tick ('' when it was not):
        ``'spent plan'`` (the plan had decayed to u_d while the state error was above
        ``reseed_threshold``) or ``'stall'`` (the search failed on such a plan).
    delay_steps : int
        d, the number of pending inputs applied to the measured state before planning.
    reference_time : float
        t_k on the reference's clock; NaN without a reference.

    """

    predicted_error_before: float
    predicted_error: float
    state_error: float
    step_size: float
    halvings: int
    sigma_min: float
    open_loop: bool
    skipped: bool
    compute_time: float
    reseeded: str = ''
    delay_steps: int = 0
    reference_time: float = math.nan
