"""
Algorithm 1 of Wen & Jung: gradient-based NMPC on the M-step predicted state error.

Each tick, from the measured state x_k and the M-step-ahead input sequence u_{k,M} (5):

1. roll out the predicted states and the predicted error e_{k,M} = phi_M(x_k, u_{k,M}) - x_d (6)
   (tracking a reference r(t): e_{k,M} = phi_M(x_k, u_{k,M}) - r(t_k + M ts), below);
2. build D_k = d phi_M / d u_{k,M} by the sensitivity recursion (13)-(14);
3. refine the sequence, v_{k,M} = u_{k,M} + h Delta u (7), with the Newton direction (10) found by
   solving (12), D_k Delta u = -e_{k,M}, in minimum norm, and the step h from Armijo halving as
   Section III states it (start at h0, halve until the predicted error decreases, h = 0 below
   h_min: the tick then runs open loop);
4. apply the first block u_k = Lambda v_{k,M} (8);
5. shift, u_{k+1,M} = Gamma v_{k,M} + Phi u~_k (9), with u~_k = u_d.

Tracking (:mod:`~gradnmpc_ros.core.reference`): the target of the predicted error (6) is the
reference where the horizon ends, r(t_k + (d + M) ts), angles modulo 2 pi; a feedforward input
of the reference replaces u_d in u~_k of (9) and in u_{0,M}. The rest is unchanged; after its
last time the reference's last point is the goal.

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

import math
import time

import numpy as np

from .reference import advance_clock, wrap_angles
from .sensitivity import refinement_step, sensitivity_matrix
from .settings import (  # noqa: F401 (re-exported: the public names of Algorithm 1)
    _positive, BACKENDS, ControllerSettings, INITIAL_SEQUENCES, MAGNITUDE_LIMIT,
    MAX_RESEED_CANDIDATES, REFINEMENTS, RESEED_LOOP_BUDGET, RESEEDS)
from .tick import TickDiagnostics

__all__ = ['BACKENDS', 'GradientNMPC', 'MAGNITUDE_LIMIT', 'MAX_RESEED_CANDIDATES',
           'REFINEMENTS', 'RESEED_LOOP_BUDGET', 'RESEEDS',
           'TickDiagnostics', 'sensitivity_matrix']


class GradientNMPC(ControllerSettings):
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
        self._reference = None
        self._clock = None
        self._aim = None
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

    def reset(self):
        """Forget the sequence (it is chosen afresh at the next step) and restart the seed."""
        self._sequence = None
        self._rng = np.random.default_rng(self.seed)
        self.last = None
        self.predicted_states = None
        self._expected = None
        self._repeat = None
        self._aim = None
        if self._reference is not None:
            self._clock = (self._reference.start_time, 0)

    # -- Algorithm 1 -----------------------------------------------------------------------

    def step(self, x, pending=None, t=None):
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
        t : None or float
            t_k, the time of ``x`` on the reference's clock [s] (ignored without a
            :attr:`reference`); None takes the reference's start time at the first tick after
            it was set and adds ts at each tick after.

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
        now = self._reference_time(t)
        self._aim = None if now is None else self._targets(now, delay)
        now_target = self._goal if now is None else self._aim[1]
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
        self._sequence = np.concatenate([refined[1:], self._tail()[None, :]])
        self.predicted_states = states
        self._expected = (states[1].copy(), self._target_key())
        self.last = TickDiagnostics(
            predicted_error_before=error_norm, predicted_error=float(refined_norm),
            state_error=_norm(self._error(x, now_target)), step_size=float(step_size),
            halvings=int(halvings), sigma_min=float(sigma_min), open_loop=open_loop,
            skipped=skipped, compute_time=time.perf_counter() - start, reseeded=reseeded,
            delay_steps=delay, reference_time=math.nan if now is None else now)
        # A tick that drew no random numbers is a function of its inputs: keep it for a repeat.
        self._repeat = None if reseeded or inputs is None else (
            inputs, u_now.copy(), self._sequence, states, self._expected, self.last)
        return u_now

    def _reference_time(self, t):
        """Return t_k on the reference's clock (None without one) and advance the clock."""
        if self._reference is None:
            return None
        now, self._clock = advance_clock(self._clock, t, self.model.ts)
        return now

    def _targets(self, now, delay):
        """
        Return the predicted error's target (6), r(t_k), u~_k of (9) and the base of u_{0,M}.

        Without a reference: x_d, x_d, u_d and None (u_d everywhere); tracking, those of
        :meth:`Reference.horizon_targets`, u~_k in the planning variable (u_d where the
        reference has no input).
        """
        if now is None:
            return self._goal, self._goal, self._hold, None
        end, current, feedforward, base = self._reference.horizon_targets(
            now, delay, self._horizon, self.model.ts, self.model.equilibrium_input)
        hold = self._hold if feedforward is None else self._planning(feedforward)
        return end, current, hold, base

    def _planning(self, inputs):
        """Physical inputs in the planning variable v of the transform (28)."""
        return inputs if self._sat is None else self._sat.inverse(inputs)

    def _target(self):
        """Return the target of this tick's predicted error (6): x_d, or r(t_k + (d + M) ts)."""
        return self._goal if self._aim is None else self._aim[0]

    def _tail(self):
        """Return u~_k of the shift (9) in the planning variable: u_d or the feedforward."""
        return self._hold if self._aim is None else self._aim[2]

    def _target_key(self):
        """Return what the plan aims at: the goal object, or the reference while tracking."""
        return self._goal if self._reference is None else self._reference

    def _error(self, state, target):
        """Return state - target, eq. (6); tracking, with the angle states modulo 2 pi."""
        error = state - target
        if self._reference is not None and self.model.angular_states:
            error = wrap_angles(error, self.model.angular_states)
        return error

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
                self._expected[0].tobytes(), self._target().tobytes(),
                self._tail().tobytes(), self._settings_version)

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
        error = self._error(states[-1], self._target())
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
        return self._reseed == 'auto' and \
            _norm(self._error(origin, self._target())) > self._reseed_threshold

    def _moved(self, origin):
        """
        Tell whether the problem changed since the last tick.

        It did for a new goal or reference, or a state away from the one the last tick
        predicted by more than half its distance to the target (a push, a restart, a robot
        moved while the controller was disabled).
        """
        if self._expected is None:
            return True
        expected, key = self._expected
        if key is not self._target_key():
            return True
        return _norm(origin - expected) > 0.5 * _norm(self._error(origin, self._target()))

    def _spent(self, sequence, origin):
        """Whether every planned input is within reseed_spent a of u_d (a: fresh amplitude)."""
        amplitude = self._initial_scale * _norm(self._error(origin, self._target()))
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
        Tracking, the target stays the one of this tick (a ranking, not a forecast).
        """
        x, peak, u_d = origin, 0.0, self.model.equilibrium_input
        tolerance = 1e-9 * _norm(self._error(origin, self._target()))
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
        """
        u_{0,M}: u_d everywhere, or u_d + a n_j (remark after Theorem 1); kind overrides.

        Tracking with feedforward inputs, the reference's inputs over the horizon take the
        place of u_d and the random part is added to them.
        """
        horizon, m = self._horizon, self.model.input_dim
        inputs = np.tile(self.model.equilibrium_input, (horizon, 1))
        if self._aim is not None and self._aim[3] is not None:
            inputs = self._aim[3]
        if (kind or self._initial_sequence) == 'random':
            directions = self._rng.standard_normal((horizon, m))
            directions /= np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-300)
            radii = self._rng.uniform(0.0, 1.0, (horizon, 1))
            inputs = inputs + self._initial_scale * _norm(self._error(x, self._target())) * \
                radii * directions
        return inputs if self._sat is None else self._sat.inverse(inputs)

    def _direction(self, states, sequence, inputs, error):
        """Delta u for h = 1 by the chosen refinement, and sigma_min(D_k) (inputs: s(sequence))."""
        jac_a, jac_b = self._jacobians(states[:-1], inputs)
        if self._sat is not None:
            jac_b = jac_b * self._sat.derivative(sequence)[:, None, :]
        jac = self._sensitivity(jac_a, jac_b)
        step, sigma_min = refinement_step(jac, error, self._refinement, self.rcond,
                                          self._lm_damping)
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
                norms = np.linalg.norm(self._error(rolled[:, -1, :], self._target()), axis=-1)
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
            norm = _norm(self._error(states[-1], self._target()))
        if norm < error_norm:
            return candidate, norm, states
        return None


def _norm(vector):
    return float(np.sqrt(np.dot(vector, vector)))
