"""
Algorithm 1 of Wen & Jung: gradient-based NMPC on the M-step predicted state error.

Each tick, from the measured state x_k and the M-step-ahead input sequence u_{k,M} (5):

1. roll out the predicted states and the predicted error e_{k,M} = phi_M(x_k, u_{k,M}) - x_d (6);
2. build D_k = d phi_M / d u_{k,M} by the sensitivity recursion (13)-(14);
3. refine the sequence, v_{k,M} = u_{k,M} + h Delta u (7), with the Newton direction (10) found by
   solving (12), D_k Delta u = -e_{k,M}, in minimum norm, and the step h from Armijo halving as
   Section III states it (start at h0, halve until the predicted error decreases, h = 0 below
   h_min: the tick then runs open loop);
4. apply the first block u_k = Lambda v_{k,M} (8);
5. shift, u_{k+1,M} = Gamma v_{k,M} + Phi u~_k (9), with u~_k = u_d.

Two additions keep a robot's controller alive after its first parking (both documented in
:class:`GradientNMPC`, both off with ``reseed='off'`` and no ``pending``, the paper-exact rule):

* re-seeding: a plan that has decayed to u_d (the singular control the paper warns about) while
  the state error is large is replaced by u_d + a n_j, the random sequence of the remark after
  Theorem 1, and a tick whose search fails on such a plan is run again from the new one;
* actuation delay: the inputs already sent that will act before this tick's input does
  (``pending``) are applied to the measured state through the model first, so the plan starts
  from the state it will really act on.

With an input bound the sequence lives in the unbounded variable v of the transform (28) and the
plant sees s(v) (see :mod:`gradnmpc_ros.core.saturation`).
"""

import copy
import math
import time
from typing import NamedTuple

import numpy as np

from . import kernels, small_linalg
from .saturation import Saturation

__all__ = ['BACKENDS', 'GradientNMPC', 'MAGNITUDE_LIMIT', 'MAX_RESEED_CANDIDATES',
           'REFINEMENTS', 'RESEED_LOOP_BUDGET', 'RESEEDS',
           'TickDiagnostics', 'sensitivity_matrix']

REFINEMENTS = ('newton', 'steepest_descent', 'levenberg_marquardt')
INITIAL_SEQUENCES = ('zeros', 'random')
BACKENDS = ('auto', 'numpy', 'numba')
RESEEDS = ('auto', 'off')
# Largest |value| accepted for a goal component or an input bound: beyond it the squares in
# D_k D_k^T and |e|^2 leave double precision (1e308), and no robot's units need more.
MAGNITUDE_LIMIT = 1e12
# Most random sequences one re-seed may try (each costs M ticks of computation).
MAX_RESEED_CANDIDATES = 64
# Most horizon steps the predicted loops of one re-seed may roll out, K candidates x M ticks x
# M steps: the choice costs K M ticks on one tick (a push), growing as M^2 (K = 4 at M = 100
# took 120 ms, at M = 500 0.8 s). Within the budget (K = 4 up to M = 10: 3-8 ms) the mildest
# candidate is chosen; beyond it one sequence is drawn, as for K = 1.
RESEED_LOOP_BUDGET = 400


#: The attributes a tick changes; setting any other one is a change of settings.
_TICK_STATE = frozenset({'_sequence', '_expected', '_repeat', '_rng', 'last', 'predicted_states',
                         '_settings_version'})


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
        |x_k - x_d|.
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


def sensitivity_matrix(jac_a, jac_b):
    """
    Build D_k of eq. (14) from the Jacobians along the predicted trajectory, eq. (13).

    D_k = [A_{M-1} ... A_1 B_0 | ... | A_{M-1} B_{M-2} | B_{M-1}]: block i is S_i B_i with the
    suffix product S_i = A_{M-1} ... A_{i+1} (S_{M-1} = I). The suffix products come from a
    doubling scan, ceil(log2 M) batched matrix products instead of M sequential ones, so the cost
    stays linear in M with a small constant.

    Parameters
    ----------
    jac_a : ndarray, shape (M, n, n)
        A_i = df/dx at (x_{k+i}, u_{i+1}).
    jac_b : ndarray, shape (M, n, m)
        B_i = df/du at the same points.

    Returns
    -------
    ndarray, shape (n, M m)

    """
    horizon, n, m = jac_b.shape
    suffix = np.empty_like(jac_a)
    suffix[:-1] = jac_a[1:]
    suffix[-1] = np.eye(n)
    span = 1
    while span < horizon - 1:
        suffix[:-1 - span] = suffix[span:-1] @ suffix[:-1 - span]
        span *= 2
    return (suffix @ jac_b).transpose(1, 0, 2).reshape(n, horizon * m)


def _solve_min_norm(jac, error, gram, rcond):
    """
    Minimum-norm solution of D du = -e, eq. (12), and sigma_min of D (n rows).

    Solves the n x n system D D^T y = e through the eigen-decomposition of the gram matrix when
    it is well conditioned, lambda_min > rcond lambda_max (then du = -D^T y, the right inverse
    (11)); otherwise falls back to the SVD least-squares solution with numpy's machine-precision
    cut-off, which is D^+ e of (10) also when D is rank deficient or n > mM.
    """
    eigvals, eigvecs = small_linalg.eigh(gram)
    top = eigvals[-1]
    sigma_min = math.sqrt(max(eigvals[0], 0.0)) if jac.shape[0] <= jac.shape[1] else 0.0
    if top > 0.0 and eigvals[0] > rcond * top:
        return -(jac.T @ (eigvecs @ ((eigvecs.T @ error) / eigvals))), sigma_min
    step = small_linalg.lstsq(jac, -error)
    return step, sigma_min


class GradientNMPC:
    """
    The controller of Algorithm 1, one :meth:`step` per tick.

    Parameters
    ----------
    model : Model
        The prediction model x_{k+1} = f(x_k, u_k), eq. (3).
    horizon : int
        M, the number of steps of the look-ahead sequence (5).
    u_max : None, float or array_like, shape (m,)
        Input bounds for the transform (28); None is unconstrained; inf leaves a channel free.
    goal : None or array_like, shape (n,)
        x_d; the model's default goal (the origin) when None. Must lie in the model's domain.
    h0 : float
        First Armijo step size (1 is the full Newton step).
    h_min : float
        Smallest step tried; below it h = 0 and the tick runs open loop.
    refinement : {'newton', 'steepest_descent', 'levenberg_marquardt'}
        Step 1 of Algorithm 1: the Newton update (10), the steepest-descent direction -D^T e with
        its Cauchy step, or the damped Newton step -D^T (D D^T + mu I)^-1 e.
    initial_sequence : {'zeros', 'random'}
        u_{0,M}: all u_d, or u_d + a n_j with |n_j| <= 1 random and a = initial_scale |x0 - x_d|
        (the remark after Theorem 1; the unicycle needs it, u = 0 being singular).
    seed : int
        Seed of the random initial sequence; :meth:`reset` starts the same stream again.
    error_tolerance : float
        Skip the search when |e_{k,M}| is at or below it; 0, the default, never skips (the
        paper's rule).
    initial_scale : float
        The factor a / |x0 - x_d| of the random initial sequence.
    lm_damping : float
        mu / lambda_max(D D^T) for the Levenberg-Marquardt refinement.
    rcond : float
        Relative eigenvalue of D D^T below which (12) is solved by the SVD rather than through
        D D^T (whose condition number is the square of D's).
    backend : {'auto', 'numpy', 'numba'}
        Where rollouts, Jacobians and D_k are computed: the numpy reference, or the compiled
        kernels of :mod:`~gradnmpc_ros.core.kernels` (built-in models only; same results to
        rounding). 'auto' takes numba when it is installed and the model is built in, unless
        the environment sets ``GRADNMPC_BACKEND=numpy``.
    reseed : {'auto', 'off'}
        'off' is the paper's Algorithm 1 as printed. 'auto' (the default) replaces a spent plan
        by a fresh random one (remark after Theorem 1) before the tick when the state error
        |x - x_d| exceeds ``reseed_threshold``: when the initial sequence is 'random' and every
        planned input is within ``reseed_spent`` a of u_d (a = initial_scale |x - x_d|, the
        fresh start's amplitude), and for any initial sequence when the search then fails on
        such a plan (the tick is run again from the fresh plan). So a robot pushed, sent a new
        goal or restarted after it parked starts again as from a fresh start; a plan that is
        still moving the robot is never touched, so the paper's runs are unchanged.
    reseed_threshold : float
        |x - x_d| above which a spent plan is re-seeded.
    reseed_spent : float
        Max |u_j - u_d| of a spent plan, as a fraction of the fresh amplitude a.
    reseed_candidates : int
        K, how many random sequences u_d + a n_j a re-seed draws from the seeded stream. The
        remark after Theorem 1 asks only for a random bounded n_j, and the commands that follow
        one are heavy-tailed (the unconstrained unicycle's max |u| over the seed reaches 30
        times its median), so each candidate is run through the predicted closed loop, M ticks
        of this algorithm with the model as the plant from the state the plan starts at, and
        the one whose loop drives the predicted error to rounding level with the smallest peak
        |u - u_d| is used (the first drawn on a tie). Deterministic for a seed; costs K M ticks
        of computation on the tick that re-seeds. 1 draws one sequence and uses it (the
        behaviour before). Skipped when every input channel is bounded by ``u_max`` (the
        commands are within it anyway) and when K M^2 exceeds RESEED_LOOP_BUDGET (K = 4: M
        above 10), where the choice would take many ticks' time. Fresh starts draw one
        sequence, as the paper does.

    Notes
    -----
    The step sizes must satisfy h_min <= h0 (else the search would never run), and goals and
    input bounds must stay within MAGNITUDE_LIMIT; :meth:`configure` changes several settings
    at once, checked together.

    """

    def __init__(self, model, horizon, u_max=None, goal=None, h0=1.0, h_min=1e-6,
                 refinement='newton', initial_sequence='zeros', seed=0, error_tolerance=0.0,
                 initial_scale=0.1, lm_damping=1e-3, rcond=1e-10, backend='auto',
                 reseed='auto', reseed_threshold=1e-3, reseed_spent=1e-3,
                 reseed_candidates=4):
        self.model = model
        self._expected = None
        self._repeat = None
        self._use_backend(backend)
        self._sat = None
        self._sequence = None
        self._horizon = None
        self._h0 = self._h_min = None
        self.horizon = horizon
        self.u_max = u_max
        self.goal = goal
        self.h0 = h0
        self.h_min = h_min
        self.reseed = reseed
        self.reseed_threshold = reseed_threshold
        self.reseed_spent = reseed_spent
        self.reseed_candidates = reseed_candidates
        self.refinement = refinement
        self.initial_sequence = initial_sequence
        self.error_tolerance = error_tolerance
        self.initial_scale = initial_scale
        self.lm_damping = lm_damping
        self.rcond = _positive('rcond', rcond)
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)
        self.last = None
        self.predicted_states = None
        self._expected = None

    # -- settings, each validated; they take effect at the next step -------------------------

    @property
    def horizon(self):
        """M; a change keeps the start of the plan and extends it with u_d or truncates it."""
        return self._horizon

    @horizon.setter
    def horizon(self, value):
        if isinstance(value, bool) or not _number('horizon', value).is_integer() or value < 1:
            raise ValueError(f'horizon must be an integer >= 1 (got {value!r})')
        value = int(value)
        if self._sequence is not None and value != self._horizon:
            if value < self._horizon:
                self._sequence = self._sequence[:value].copy()
            else:
                tail = np.tile(self._hold, (value - self._horizon, 1))
                self._sequence = np.vstack([self._sequence, tail])
        self._horizon = value

    @property
    def u_max(self):
        """Input bounds of the transform (28), or None; a change keeps the planned inputs."""
        return None if self._sat is None else self._sat.u_max.copy()

    @u_max.setter
    def u_max(self, value):
        if value is not None and np.size(value) == 0:
            value = None
        new = None if value is None else Saturation(value, self.model.input_dim)
        if new is not None and np.any(new.u_max[np.isfinite(new.u_max)] > MAGNITUDE_LIMIT):
            raise ValueError(f'u_max must be at most {MAGNITUDE_LIMIT:g} per channel (inf for '
                             f'no bound; got {new.u_max.tolist()})')
        if self._sequence is not None:
            planned = self._inputs(self._sequence)
            converted = planned if new is None else new.inverse(planned)
            if not np.all(np.isfinite(converted)):
                raise ValueError(f'u_max {new.u_max.tolist()} cannot represent the current plan')
            self._sequence = converted
        self._sat = new
        # u~_k of the shift (9) in the planning variable: u_d (alpha_k = 1 for driftless).
        u_d = self.model.equilibrium_input
        self._hold = u_d if new is None else new.inverse(u_d)

    @property
    def goal(self):
        """x_d, the desired state (4)."""
        return self._goal.copy()

    @goal.setter
    def goal(self, value):
        if value is None or np.size(value) == 0:
            value = self.model.default_goal
        goal = self.model.check_state(value, what='goal')
        if np.any(np.abs(goal) > MAGNITUDE_LIMIT):
            raise ValueError(f'goal {goal.tolist()} has a component beyond {MAGNITUDE_LIMIT:g}')
        if not self.model.in_domain(goal):
            raise ValueError(f'goal {goal.tolist()} is outside the domain of model '
                             f"{self.model.name}'")
        self._goal = goal

    @property
    def h0(self):
        """First Armijo step size."""
        return self._h0

    @h0.setter
    def h0(self, value):
        value = _positive('h0', value)
        _check_steps(value, self._h_min)
        self._h0 = value

    @property
    def h_min(self):
        """Smallest Armijo step size tried (at most h0)."""
        return self._h_min

    @h_min.setter
    def h_min(self, value):
        value = _positive('h_min', value)
        _check_steps(self._h0, value)
        self._h_min = value

    @property
    def reseed(self):
        """'auto' (re-seed spent plans) or 'off' (the paper's rule as printed)."""
        return self._reseed

    @reseed.setter
    def reseed(self, value):
        self._reseed = _choice('reseed', value, RESEEDS)

    @property
    def reseed_threshold(self):
        """|x - x_d| above which a spent plan is re-seeded."""
        return self._reseed_threshold

    @reseed_threshold.setter
    def reseed_threshold(self, value):
        self._reseed_threshold = _non_negative('reseed_threshold', value)

    @property
    def reseed_spent(self):
        """Max |u_j - u_d| of a spent plan, relative to the fresh amplitude."""
        return self._reseed_spent

    @reseed_spent.setter
    def reseed_spent(self, value):
        self._reseed_spent = _non_negative('reseed_spent', value)

    @property
    def reseed_candidates(self):
        """K, the random sequences a re-seed draws (the mildest predicted loop is used)."""
        return self._reseed_candidates

    @reseed_candidates.setter
    def reseed_candidates(self, value):
        if isinstance(value, bool) or not _number('reseed_candidates', value).is_integer() \
                or not 1 <= value <= MAX_RESEED_CANDIDATES:
            raise ValueError(f'reseed_candidates must be an integer from 1 to '
                             f'{MAX_RESEED_CANDIDATES} (got {value!r})')
        self._reseed_candidates = int(value)

    def configure(self, **settings):
        """
        Change several settings at once, all or none: each is checked on a copy first.

        Settings are the constructor's keyword arguments that have a property (``horizon``,
        ``u_max``, ``goal``, ``h0``, ``h_min``, ``refinement``, ``error_tolerance``, ...).
        Raises ValueError naming the first refused value; nothing changes then.
        """
        trial = copy.copy(self)
        trial._sequence = None if self._sequence is None else self._sequence.copy()
        steps = {name: settings.pop(name) for name in ('h0', 'h_min') if name in settings}
        if steps:
            h0, h_min = steps.get('h0', self._h0), steps.get('h_min', self._h_min)
            trial._h0 = trial._h_min = None
            trial.h0, trial.h_min = h0, h_min
        for name, value in settings.items():
            if not isinstance(getattr(type(self), name, None), property):
                raise ValueError(f'unknown setting {name!r}')
            setattr(trial, name, value)
        self.__dict__.update(trial.__dict__)

    @property
    def refinement(self):
        """Step 1 of Algorithm 1: one of REFINEMENTS."""
        return self._refinement

    @refinement.setter
    def refinement(self, value):
        self._refinement = _choice('refinement', value, REFINEMENTS)

    @property
    def initial_sequence(self):
        """'zeros' or 'random': how u_{0,M} is chosen."""
        return self._initial_sequence

    @initial_sequence.setter
    def initial_sequence(self, value):
        self._initial_sequence = _choice('initial_sequence', value, INITIAL_SEQUENCES)

    @property
    def error_tolerance(self):
        """|e_{k,M}| at or below which the search is skipped (0 = never)."""
        return self._error_tolerance

    @error_tolerance.setter
    def error_tolerance(self, value):
        self._error_tolerance = _non_negative('error_tolerance', value)

    @property
    def initial_scale(self):
        """Get or set a / |x0 - x_d|, the scale of the random initial sequence."""
        return self._initial_scale

    @initial_scale.setter
    def initial_scale(self, value):
        self._initial_scale = _non_negative('initial_scale', value)

    @property
    def lm_damping(self):
        """Relative damping of the Levenberg-Marquardt refinement."""
        return self._lm_damping

    @lm_damping.setter
    def lm_damping(self, value):
        self._lm_damping = _positive('lm_damping', value)

    @property
    def plan(self):
        """Return the physical inputs of the current sequence, shape (M, m); None before a tick."""
        return None if self._sequence is None else self._inputs(self._sequence)

    @property
    def backend(self):
        """Return 'numpy' or 'numba', the path that computes rollouts, Jacobians and D_k."""
        return self._backend

    def _use_backend(self, backend):
        _choice('backend', backend, BACKENDS)
        forced = backend == 'auto' and kernels.forced_numpy()
        fast = None if backend == 'numpy' or forced else kernels.kernels_for(self.model)
        if backend == 'numba' and fast is None:
            raise ValueError(f"backend 'numba' needs numba installed and a built-in model "
                             f"(got '{self.model.name}', numba "
                             f"{'installed' if kernels.available() else 'missing'})")
        self._backend = 'numpy' if fast is None else 'numba'
        self._rollout = self.model.rollout if fast is None else fast.rollout
        self._jacobians = self.model.jacobians if fast is None else fast.jacobians
        self._sensitivity = sensitivity_matrix if fast is None else fast.sensitivity

    def __setattr__(self, name, value):
        """Set an attribute; any but the plan's own state counts as a change of settings."""
        if name not in _TICK_STATE:
            object.__setattr__(self, '_settings_version',
                               self.__dict__.get('_settings_version', 0) + 1)
        object.__setattr__(self, name, value)

    def reset(self):
        """Forget the sequence (it is chosen afresh at the next step) and restart the seed."""
        self._sequence = None
        self._rng = np.random.default_rng(self.seed)
        self.last = None
        self.predicted_states = None
        self._expected = None
        self._repeat = None

    # -- Algorithm 1 -----------------------------------------------------------------------

    def step(self, x, pending=None):
        """
        Run one pass of Algorithm 1 from the measured state ``x`` and return u_k, eq. (8).

        Parameters
        ----------
        x : array_like, shape (n,)
            The measured state x_k.
        pending : None or array_like, shape (d, m)
            Inputs already sent that will act on the plant, in order, before the input returned
            now does (actuation delay). The plan is made from x^ = phi_d(x_k, pending), the
            state this tick's input will act on; None or d = 0 plans from x_k.

        Returns
        -------
        ndarray, shape (m,)
            The input to apply now (within u_max when bounded). Diagnostics in :attr:`last`.
            Raises ValueError (and keeps the plan) when the state or the pending inputs are
            invalid or the model predicts a non-finite state.

        """
        start = time.perf_counter()
        model = self.model
        x = model.check_state(x)
        origin, delay = x, 0
        if pending is not None and np.size(pending):
            pending = np.asarray(pending, dtype=float).reshape(-1, model.input_dim)
            if not np.all(np.isfinite(pending)):
                raise ValueError('pending inputs must be finite')
            delay = len(pending)
            origin = np.asarray(self.model.rollout(x, pending)[-1], dtype=float)
            if not np.all(np.isfinite(origin)):
                raise ValueError(f"model '{model.name}' predicted a non-finite state from "
                                 f'{x.tolist()} under the pending inputs')
        inputs = self._tick_inputs(x, origin, delay)
        if inputs is not None and self._repeat is not None and self._repeat[0] == inputs:
            return self._repeated(start)
        reseeded = ''
        if self._sequence is None:
            sequence = self._initial(origin)
        else:
            sequence = self._sequence
            if self._initial_sequence == 'random' and self._may_reseed(origin) \
                    and self._moved(origin) and self._spent(sequence, origin):
                sequence, reseeded = self._reseeded(origin), 'spent plan'
        result = self._refine(origin, sequence)
        if result[0] and not reseeded and self._may_reseed(origin) \
                and self._spent(sequence, origin):
            sequence, reseeded = self._reseeded(origin), 'stall'
            result = self._refine(origin, sequence)
        open_loop, refined, states, error_norm, refined_norm, step_size, halvings, sigma_min, \
            skipped = result
        u_now = self._inputs(refined[0])
        self._sequence = np.concatenate([refined[1:], self._hold[None, :]])
        self.predicted_states = states
        self._expected = (states[1].copy(), self._goal)
        self.last = TickDiagnostics(
            predicted_error_before=error_norm, predicted_error=float(refined_norm),
            state_error=_norm(x - self._goal), step_size=float(step_size),
            halvings=int(halvings), sigma_min=float(sigma_min), open_loop=open_loop,
            skipped=skipped, compute_time=time.perf_counter() - start, reseeded=reseeded,
            delay_steps=delay)
        # A tick that drew no random numbers is a function of its inputs: keep it for a repeat.
        self._repeat = None if reseeded or inputs is None else (
            inputs, u_now.copy(), self._sequence, states, self._expected, self.last)
        return u_now

    def _tick_inputs(self, x, origin, delay):
        """
        Everything a tick's result depends on, or None before the first tick.

        A tick that re-seeds none is a deterministic function of the measured state, the state
        it plans from, the sequence, the state the last tick predicted, the goal and the
        settings (counted by ``_settings_version``); the random stream is only drawn from by a
        re-seed. So when all of these repeat exactly, bit for bit, as at a parked robot whose
        state stands still (a lockstep simulation, an odometry at rest), the tick's result is
        the last one's (:meth:`_repeated`): the paper's rule then runs its whole futile search
        again for the same answer.
        """
        if self._sequence is None or self._expected is None:
            return None
        return (x.tobytes(), origin.tobytes(), delay, self._sequence.tobytes(),
                self._expected[0].tobytes(), self._settings_version)

    def _repeated(self, start):
        """Give the result of the last tick again, as its inputs repeat (:meth:`_tick_inputs`)."""
        _, u_now, sequence, states, expected, last = self._repeat
        self._sequence, self.predicted_states, self._expected = sequence, states, expected
        self.last = last._replace(compute_time=time.perf_counter() - start)
        return u_now.copy()

    def _refine(self, origin, sequence):
        """Run steps 1-2 of Algorithm 1 from ``origin``: the predicted error, D_k, the search."""
        inputs = self._inputs(sequence)
        states = self._rollout(origin, inputs)
        error = states[-1] - self._goal
        error_norm = _norm(error)
        if not np.isfinite(error_norm):
            raise ValueError(f"model '{self.model.name}' predicted a non-finite state from "
                             f'{origin.tolist()} under the current sequence')
        step_size, halvings, sigma_min = 0.0, 0, math.nan
        refined_norm, refined, skipped = error_norm, sequence, True
        if self._error_tolerance == 0.0 or error_norm > self._error_tolerance:
            skipped = False
            direction, sigma_min = self._direction(states, sequence, inputs, error)
            found = None
            if np.all(np.isfinite(direction)):
                found = self._line_search(origin, sequence, direction, error_norm)
            if found is not None:
                step_size, halvings, refined, refined_norm, states = found
            else:
                halvings = self._candidate_count()
        open_loop = bool(not skipped and step_size == 0.0)
        return (open_loop, refined, states, error_norm, refined_norm, step_size, halvings,
                sigma_min, skipped)

    def _may_reseed(self, origin):
        return self._reseed == 'auto' and _norm(origin - self._goal) > self._reseed_threshold

    def _moved(self, origin):
        """
        Tell whether the problem changed since the last tick.

        It did for a new goal, or a state away from the one the last tick predicted by more
        than half its distance to the goal (a push, a restart, a robot moved while the
        controller was disabled).
        """
        if self._expected is None:
            return True
        expected, goal = self._expected
        if goal is not self._goal:
            return True
        return _norm(origin - expected) > 0.5 * _norm(origin - self._goal)

    def _spent(self, sequence, origin):
        """Whether every planned input is within reseed_spent a of u_d (a: fresh amplitude)."""
        amplitude = self._initial_scale * _norm(origin - self._goal)
        deviation = np.max(np.abs(self._inputs(sequence) - self.model.equilibrium_input))
        return bool(deviation <= self._reseed_spent * amplitude)

    def _reseeded(self, origin):
        """
        Draw ``reseed_candidates`` random sequences; return the one with the mildest loop.

        Each is ranked by :meth:`_predicted_loop`; ties keep the first drawn, so the choice is
        deterministic for a seed.
        """
        count = self._reseed_candidates
        if self._sat is not None and np.all(np.isfinite(self._sat.u_max)):
            count = 1
        if count * self._horizon ** 2 > RESEED_LOOP_BUDGET:  # a real-time tick's worth at most
            count = 1
        candidates = [self._initial(origin, 'random') for _ in range(count)]
        if count == 1:
            return candidates[0]
        scores = [self._predicted_loop(origin, candidate) for candidate in candidates]
        return candidates[min(range(count), key=scores.__getitem__)]

    def _predicted_loop(self, origin, sequence):
        """
        Run Algorithm 1 for M ticks on the model as the plant, from ``origin`` and ``sequence``.

        Returns the candidate's rank, smaller is better: (0, peak) when the last tick's
        predicted error (21) is at rounding level, 1e-9 |origin - x_d|, with peak the largest
        |u_k - u_d| the loop commanded; else (1, that predicted error) (inf when the prediction
        left the finite numbers), so a plan that stalls is never preferred for its small inputs.
        """
        x, peak, u_d = origin, 0.0, self.model.equilibrium_input
        tolerance = 1e-9 * _norm(origin - self._goal)
        refined_norm = math.inf
        for _ in range(self._horizon):
            try:
                result = self._refine(x, sequence)
            except ValueError:  # a non-finite prediction
                return 1, math.inf
            refined, refined_norm = result[1], result[4]
            u_now = self._inputs(refined[0])
            peak = max(peak, float(np.max(np.abs(u_now - u_d))))
            x = np.asarray(self.model.f(x, u_now), dtype=float)
            sequence = np.concatenate([refined[1:], self._hold[None, :]])
        if refined_norm <= tolerance and np.isfinite(peak):
            return 0, peak
        return 1, refined_norm if np.isfinite(peak) else math.inf

    def _inputs(self, sequence):
        return sequence if self._sat is None else self._sat(sequence)

    def _initial(self, x, kind=None):
        """u_{0,M}: u_d everywhere, or u_d + a n_j (remark after Theorem 1); kind overrides."""
        horizon, m = self._horizon, self.model.input_dim
        inputs = np.tile(self.model.equilibrium_input, (horizon, 1))
        if (kind or self._initial_sequence) == 'random':
            directions = self._rng.standard_normal((horizon, m))
            directions /= np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-300)
            radii = self._rng.uniform(0.0, 1.0, (horizon, 1))
            inputs = inputs + self._initial_scale * _norm(x - self._goal) * radii * directions
        return inputs if self._sat is None else self._sat.inverse(inputs)

    def _direction(self, states, sequence, inputs, error):
        """Delta u for h = 1 by the chosen refinement, and sigma_min(D_k) (inputs: s(sequence))."""
        jac_a, jac_b = self._jacobians(states[:-1], inputs)
        if self._sat is not None:
            jac_b = jac_b * self._sat.derivative(sequence)[:, None, :]
        jac = self._sensitivity(jac_a, jac_b)
        gram = jac @ jac.T
        if self._refinement == 'newton':
            step, sigma_min = _solve_min_norm(jac, error, gram, self.rcond)
        else:
            eigvals = np.linalg.eigvalsh(gram)
            sigma_min = math.sqrt(max(eigvals[0], 0.0)) if jac.shape[0] <= jac.shape[1] else 0.0
            if self._refinement == 'steepest_descent':
                gradient = jac.T @ error
                curvature = _norm(jac @ gradient) ** 2
                scale = _norm(gradient) ** 2 / curvature if curvature > 0.0 else 0.0
                step = -scale * gradient
            else:
                damping = self._lm_damping * max(eigvals[-1], np.finfo(float).tiny)
                step = -(jac.T @ np.linalg.solve(gram + damping * np.eye(len(error)), error))
        return step.reshape(sequence.shape), sigma_min

    def _candidate_count(self):
        """Count the step sizes h0, h0/2, ... that are not below h_min."""
        if self._h0 < self._h_min:
            return 0
        return int(math.floor(math.log2(self._h0 / self._h_min) + 1e-12)) + 1

    def _line_search(self, x, sequence, direction, error_norm):
        """
        Armijo halving of Section III: the largest h = h0 / 2^j with a smaller error.

        The first candidate is tried alone (it is accepted on most ticks); the rest are rolled out
        together as one batch. Returns (h, j, sequence, error, states) or None.
        """
        count = self._candidate_count()
        if count == 0:
            return None
        steps = self._h0 * 0.5 ** np.arange(count)
        first = self._try(x, sequence + steps[0] * direction, error_norm)
        if first is not None:
            return (steps[0], 0) + first
        if count == 1:
            return None
        candidates = sequence + steps[1:, None, None] * direction
        if self.model.batched:
            rolled = self._rollout(x, self._inputs(candidates))
            with np.errstate(invalid='ignore', over='ignore'):
                norms = np.linalg.norm(rolled[:, -1, :] - self._goal, axis=-1)
            better = np.flatnonzero(norms < error_norm)
            if better.size == 0:
                return None
            j = better[0]
            return steps[j + 1], int(j + 1), candidates[j], float(norms[j]), rolled[j]
        for j, candidate in enumerate(candidates, start=1):
            found = self._try(x, candidate, error_norm)
            if found is not None:
                return (steps[j], j) + found
        return None

    def _try(self, x, candidate, error_norm):
        states = self._rollout(x, self._inputs(candidate))
        with np.errstate(invalid='ignore', over='ignore'):
            norm = _norm(states[-1] - self._goal)
        if norm < error_norm:
            return candidate, norm, states
        return None


def _norm(vector):
    return float(np.sqrt(np.dot(vector, vector)))


def _check_steps(h0, h_min):
    if h0 is not None and h_min is not None and h_min > h0:
        raise ValueError(f'h_min ({h_min:g}) must not exceed h0 ({h0:g}): the Armijo search '
                         'would never try a step')


def _choice(name, value, choices):
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(choices)} (got {value!r})")
    return value


def _positive(name, value):
    value = _number(name, value)
    if not value > 0.0 or not np.isfinite(value):
        raise ValueError(f'{name} must be a positive finite number (got {value!r})')
    return value


def _non_negative(name, value):
    value = _number(name, value)
    if not value >= 0.0 or not np.isfinite(value):
        raise ValueError(f'{name} must be a finite number >= 0 (got {value!r})')
    return value


def _number(name, value):
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a number (got {value!r})') from None
