"""
The validated settings of :class:`~gradnmpc_ros.core.nmpc.GradientNMPC` (Algorithm 1's knobs).

Each setting is a property that checks its value and takes effect at the next tick: the
horizon M, the bound u_max of the transform (28), the goal x_d, the Armijo steps h0 and h_min,
the refinement, the initial sequence and the re-seed rules. Algorithm 1 itself is in
:mod:`~gradnmpc_ros.core.nmpc`.
"""

import copy

import numpy as np

from . import kernels
from .reference import Reference
from .saturation import Saturation
from .sensitivity import sensitivity_matrix

__all__ = ['BACKENDS', 'ControllerSettings', 'INITIAL_SEQUENCES', 'MAGNITUDE_LIMIT',
           'MAX_RESEED_CANDIDATES', 'REFINEMENTS', 'RESEED_LOOP_BUDGET', 'RESEEDS']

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
                         '_settings_version', '_clock', '_aim'})


class ControllerSettings:
    """
    The settings of Algorithm 1, each validated when set (the base of ``GradientNMPC``).

    Setting any attribute but the plan's own state bumps a version counter, so a tick knows
    its settings changed (a repeated tick reuses its result only while they did not).
    """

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
    def reference(self):
        """
        Get or set the :class:`~gradnmpc_ros.core.reference.Reference` tracked (None: goal).

        Setting one starts its clock at its start time (see ``step(x, t=...)``) and keeps the
        plan; None goes back to the set-point ``goal``.
        """
        return self._reference

    @reference.setter
    def reference(self, value):
        if value is not None:
            if not isinstance(value, Reference):
                raise ValueError(f'reference must be a Reference or None (got '
                                 f'{type(value).__name__})')
            value.check_model(self.model)
        self._reference = value
        self._clock = None if value is None else (value.start_time, 0)
        self._aim = None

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
