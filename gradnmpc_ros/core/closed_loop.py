"""
The plant and the offline closed loop: Plant + GradientNMPC in one deterministic loop.

The plant integrates the model: ``'euler'`` is exactly the model's f, the finite difference (2)
(and the map (32) for Grimm's example); ``'rk4'`` integrates the continuous-time g(x) u over one
sampling period with ``substeps`` classical Runge-Kutta steps, for a plant finer than the model.
The simulator node uses the same Plant, so a lockstep ROS run reproduces :func:`closed_loop`.
"""

from dataclasses import dataclass

import numpy as np

from .reference import wrap_angles

__all__ = ['INTEGRATORS', 'Plant', 'Trajectory', 'closed_loop']

INTEGRATORS = ('euler', 'rk4')


class Plant:
    """
    A model stepped one sampling period at a time, with optional Gaussian process noise.

    Parameters
    ----------
    model : Model
    x0 : array_like, shape (n,)
    integrator : {'euler', 'rk4'}
    substeps : int
        RK4 steps per sampling period (ignored by 'euler').
    process_noise : float
        Standard deviation sigma of the noise added after each step:
        x_{k+1} = step(x_k, u_k) + sigma * w_k, w_k ~ N(0, I), drawn from
        ``numpy.random.default_rng(seed)``.
    seed : int

    """

    def __init__(self, model, x0, integrator='euler', substeps=1, process_noise=0.0, seed=0):
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)} "
                             f'(got {integrator!r})')
        if integrator == 'rk4' and not model.has_continuous:
            raise ValueError(f"model '{model.name}' is discrete-time: only the 'euler' "
                             'integrator (its own map) applies')
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise ValueError(f'substeps must be an integer >= 1 (got {substeps!r})')
        self.model = model
        self.integrator = integrator
        self.substeps = int(substeps)
        self.process_noise = process_noise
        self.seed = int(seed)
        self._x0 = model.check_state(x0, what='x0')
        self.reset()

    @property
    def process_noise(self):
        """Get or set the standard deviation of the additive state noise (0 = none)."""
        return self._noise

    @process_noise.setter
    def process_noise(self, value):
        value = float(value)
        if not np.isfinite(value) or value < 0.0:
            raise ValueError(f'process_noise must be a finite number >= 0 (got {value})')
        self._noise = value

    @property
    def state(self):
        """Return a copy of the current state, shape (n,)."""
        return self._x.copy()

    def reset(self, x0=None):
        """Go back to ``x0`` (or the initial state) and restart the noise stream from the seed."""
        if x0 is not None:
            self._x0 = self.model.check_state(x0, what='x0')
        self._x = self._x0.copy()
        self._rng = np.random.default_rng(self.seed)
        return self.state

    def set_state(self, x):
        """Put the plant at ``x`` (validated) without touching the noise stream."""
        self._x = self.model.check_state(x)
        return self.state

    def step(self, u):
        """Apply ``u`` for one sampling period and return the new state."""
        u = self.model.check_input(u)
        if self.integrator == 'euler':
            x = np.asarray(self.model.f(self._x, u), dtype=float)
        else:
            x = rk4(self.model.continuous, self._x, u, self.model.ts, self.substeps)
        if self._noise > 0.0:
            x = x + self._noise * self._rng.standard_normal(x.shape)
        self._x = x
        return self.state


def rk4(rhs, x, u, duration, substeps=1):
    """Integrate xdot = rhs(x, u) with u held over ``duration``, classical Runge-Kutta."""
    h = duration / substeps
    for _ in range(substeps):
        k1 = rhs(x, u)
        k2 = rhs(x + 0.5 * h * k1, u)
        k3 = rhs(x + 0.5 * h * k2, u)
        k4 = rhs(x + h * k3, u)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


@dataclass
class Trajectory:
    """
    A closed-loop run as numpy arrays; per-tick fields have one entry per tick k.

    Attributes
    ----------
    times : ndarray, shape (steps + 1,)
        k ts, seconds.
    states : ndarray, shape (steps + 1, n)
        x_0 .. x_steps.
    inputs : ndarray, shape (steps, m)
        u_0 .. u_{steps-1}.
    goal : ndarray, shape (n,)
    predicted_error, predicted_error_before, state_error, step_size, sigma_min, compute_time :
        ndarray, shape (steps,), float; see :class:`~gradnmpc_ros.core.nmpc.TickDiagnostics`.
    halvings : ndarray, shape (steps,), int
    open_loop, skipped : ndarray, shape (steps,), bool
    reseeded : ndarray, shape (steps,), str
        Why the plan was re-seeded at tick k ('' when it was not).
    commands : ndarray, shape (steps, m)
        The controller's output at tick k; equal to ``inputs`` without actuation delay, else
        ``inputs[k + delay] == commands[k]`` (the plant applies u_d before the first arrives).
    reference : None or ndarray, shape (steps + 1, n)
        r(t_k) of a tracking run (None for a set-point run); ``times`` are then the
        reference's times t_k.
    angular_states : tuple of int
        The model's angle states (taken modulo 2 pi by :meth:`tracking_errors`).

    """

    times: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    goal: np.ndarray
    predicted_error: np.ndarray
    predicted_error_before: np.ndarray
    state_error: np.ndarray
    step_size: np.ndarray
    halvings: np.ndarray
    sigma_min: np.ndarray
    open_loop: np.ndarray
    skipped: np.ndarray
    compute_time: np.ndarray
    reseeded: np.ndarray = None
    commands: np.ndarray = None
    reference: np.ndarray = None
    angular_states: tuple = ()

    def errors(self):
        """|x_k - x_d| for every state, shape (steps + 1,)."""
        return np.linalg.norm(self.states - self.goal, axis=1)

    def tracking_errors(self):
        """|x_k - r(t_k)| for every state (angles modulo 2 pi), shape (steps + 1,)."""
        if self.reference is None:
            raise ValueError('tracking_errors: this run had no reference')
        return np.linalg.norm(wrap_angles(self.states - self.reference, self.angular_states),
                              axis=1)

    def converged_tick(self, tolerance=1e-3):
        """First k from which |x_j - x_d| < tolerance for every j >= k, or None."""
        outside = np.flatnonzero(self.errors() >= tolerance)
        if outside.size == 0:
            return 0
        k = int(outside[-1]) + 1
        return k if k < len(self.times) else None


_TICK_FIELDS = ('predicted_error', 'predicted_error_before', 'state_error', 'step_size',
                'halvings', 'sigma_min', 'open_loop', 'skipped', 'compute_time')


def closed_loop(model, controller, x0, steps, process_noise=0.0, seed=0, integrator='euler',
                substeps=1, delay=0, compensate=True, reference=None):
    """
    Run the plant and the controller together for ``steps`` ticks.

    Tick k reads x_k, computes u_k = controller.step(x_k) and applies it:
    x_{k+1} = plant(x_k, u_k) (+ noise). Deterministic for a seed (the noise's; the controller's
    random initial sequence has its own seed).

    With an actuation ``delay`` of d ticks the command of tick k acts at step k + d (u_d
    before the first one arrives), as when a command reaches the plant late. With
    ``compensate`` the controller is told the d commands still in flight
    (``controller.step(x_k, pending)``), so it plans from the state its command will act on.

    With a ``reference`` the loop tracks it: the controller's reference is set to it and tick
    k plans at t_k = t_0 + k ts, t_0 the reference's start time
    (``controller.step(x_k, pending, t=t_k)``, the predicted error against r(t_k + M ts)).

    Parameters
    ----------
    model : Model
        The plant's model (usually the controller's).
    controller : GradientNMPC
        The controller; its state (plan, seed stream) advances with the run.
    x0 : array_like, shape (n,)
        Initial state.
    steps : int
        Number of ticks.
    process_noise : float
        See :class:`Plant`.
    seed : int
        Seed of the process noise.
    integrator, substeps :
        See :class:`Plant`.
    delay : int
        Actuation delay d in ticks (0: the command acts at once).
    compensate : bool
        Pass the commands in flight to the controller (ignored for d = 0).
    reference : None or Reference
        What to track (:mod:`~gradnmpc_ros.core.reference`); None keeps the controller's
        goal (or a reference it already has, on its own clock).

    Returns
    -------
    Trajectory

    """
    if isinstance(steps, bool) or int(steps) != steps or steps < 0:
        raise ValueError(f'steps must be an integer >= 0 (got {steps!r})')
    steps = int(steps)
    if isinstance(delay, bool) or int(delay) != delay or delay < 0:
        raise ValueError(f'delay must be an integer >= 0 (got {delay!r})')
    delay = int(delay)
    start = None
    if reference is not None:
        controller.reference = reference
        start = reference.start_time
    plant = Plant(model, x0, integrator, substeps, process_noise, seed)
    states = np.empty((steps + 1, model.state_dim))
    inputs = np.empty((steps, model.input_dim))
    commands = np.empty((steps, model.input_dim))
    in_flight = [np.array(model.equilibrium_input, dtype=float)] * delay
    ticks = {name: [] for name in _TICK_FIELDS + ('reseeded',)}
    states[0] = plant.state
    for k in range(steps):
        pending = np.array(in_flight) if delay and compensate else None
        if start is not None:
            commands[k] = controller.step(states[k], pending, t=start + k * model.ts)
        elif pending is not None:
            commands[k] = controller.step(states[k], pending)
        else:  # any object with step(x) and last will do (e.g. a baseline controller)
            commands[k] = controller.step(states[k])
        for name in _TICK_FIELDS:
            ticks[name].append(getattr(controller.last, name))
        ticks['reseeded'].append(getattr(controller.last, 'reseeded', ''))
        in_flight.append(commands[k])
        inputs[k] = in_flight.pop(0)
        states[k + 1] = plant.step(inputs[k])
    kinds = {'halvings': int, 'open_loop': bool, 'skipped': bool, 'reseeded': str}
    arrays = {name: np.array(values, dtype=kinds.get(name, float)).reshape(steps)
              for name, values in ticks.items()}
    times = np.arange(steps + 1) * model.ts
    tracked = None
    if start is not None:
        times = times + start
        tracked = np.array([reference.state(t) for t in times])
    return Trajectory(times=times, states=states, inputs=inputs, goal=controller.goal,
                      commands=commands, reference=tracked,
                      angular_states=tuple(getattr(model, 'angular_states', ())), **arrays)
