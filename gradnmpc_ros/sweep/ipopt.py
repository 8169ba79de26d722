"""
The baseline a user would pick instead: the standard NMPC of the field, CasADi + IPOPT.

Each tick solves, from the measured x_k, the finite-horizon optimal control problem

    min_{u_0..u_{M-1}}  sum_{i<M} q |x_i - x_d|^2 + r |u_i - u_d|^2  +  p |x_M - x_d|^2
    s.t.  x_0 = x_k,  x_{i+1} = f(x_i, u_i)  (the same discrete model as Algorithm 1),
          -u_max <= u_i <= u_max  (the input bound as a box constraint)

by single shooting (the inputs are the decision variables, so the bound is a plain variable bound)
with IPOPT and exact Hessians, warm-started from the previous solution shifted by one step (its
multipliers too). It applies u_0. A tick whose solve did not succeed (iteration limit, restoration
failure) still applies the returned, box-feasible iterate and counts as ``open_loop`` in the
diagnostics. The dynamics are written out in CasADi for the built-in models only.

casadi is optional: without it :class:`IpoptNMPC` raises
:class:`BaselineUnavailable` with one line.
"""

import time

import numpy as np

from ..core import TickDiagnostics

__all__ = ['available', 'BaselineUnavailable', 'IpoptNMPC']


class BaselineUnavailable(RuntimeError):
    """The case needs an optional part (casadi) this process does not have."""


def available():
    """Whether casadi can be imported."""
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


def _dynamics(ca, model, x, u):
    """f(x, u) of the built-in models in CasADi symbols (eqs. (29)-(32), Euler (2))."""
    ts = model.ts
    if model.name == 'unicycle':
        rate = ca.vertcat(ca.cos(x[2]) * u[0], ca.sin(x[2]) * u[0], u[1])
    elif model.name == 'double_chain':
        rate = ca.vertcat(u[0], u[1], x[1] * u[0], u[2], x[3] * u[0])
    elif model.name == 'satellite':
        w = ca.vertcat(u[0], u[1], 0)
        rate = 0.5 * (ca.cross(w, x) + ca.sqrt(ca.fmax(0, 1 - ca.sumsqr(x))) * w)
    elif model.name == 'grimm':
        return ca.vertcat(x[0] * (1 - u[0]), ca.sqrt(x[0] ** 2 + x[1] ** 2) * u[0])
    else:
        raise BaselineUnavailable(f"ipopt baseline: no CasADi dynamics for model '{model.name}' "
                                  '(built-in models only)')
    return x + ts * rate


class IpoptNMPC:
    """
    Quadratic-cost NMPC solved by IPOPT, with :class:`~gradnmpc_ros.GradientNMPC`'s interface.

    Parameters
    ----------
    model : Model
        A built-in model.
    horizon : int
        M, the same horizon as Algorithm 1's.
    u_max : None, float or list of float
        Box bound on every input (None: unbounded).
    goal : None or array_like, shape (n,)
    state_weight, input_weight, terminal_weight : float
        q, r and p of the cost.
    max_iter : int
        IPOPT's iteration limit per tick.
    initial_sequence, seed, initial_scale :
        The first guess, as :class:`~gradnmpc_ros.GradientNMPC` picks u_{0,M}.

    """

    backend = 'casadi'

    def __init__(self, model, horizon, u_max=None, goal=None, state_weight=1.0,
                 input_weight=1e-4, terminal_weight=1000.0, max_iter=100,
                 initial_sequence='zeros', seed=0, initial_scale=0.1):
        try:
            import casadi as ca
        except ImportError:
            raise BaselineUnavailable('ipopt baseline: casadi is not installed '
                                      '(pip install casadi)') from None
        self.model, self.horizon = model, int(horizon)
        n, m = model.state_dim, model.input_dim
        self.goal = model.default_goal if goal is None else np.asarray(goal, dtype=float)
        self._u_d = model.equilibrium_input
        bound = np.full(m, np.inf) if u_max is None else np.broadcast_to(
            np.asarray(u_max, dtype=float), (m,))
        self._lower = np.tile(-bound, self.horizon)
        self._upper = np.tile(bound, self.horizon)
        x0 = ca.SX.sym('x0', n)
        inputs = ca.SX.sym('u', m * self.horizon)
        goal_sx, u_d = ca.DM(self.goal), ca.DM(self._u_d)
        x, cost = x0, 0
        for i in range(self.horizon):
            u = inputs[i * m:(i + 1) * m]
            cost += state_weight * ca.sumsqr(x - goal_sx) + input_weight * ca.sumsqr(u - u_d)
            x = _dynamics(ca, model, x, u)
        cost += terminal_weight * ca.sumsqr(x - goal_sx)
        self._terminal = ca.Function('terminal', [x0, inputs], [ca.norm_2(x - goal_sx)])
        options = {'ipopt.print_level': 0, 'print_time': False, 'ipopt.sb': 'yes',
                   'ipopt.max_iter': int(max_iter), 'ipopt.warm_start_init_point': 'yes'}
        self._solver = ca.nlpsol('ipopt_nmpc', 'ipopt', {'x': inputs, 'p': x0, 'f': cost},
                                 options)
        self._initial_sequence, self._scale = initial_sequence, float(initial_scale)
        self._rng = np.random.default_rng(int(seed))
        self._guess = None
        self._multipliers = np.zeros(m * self.horizon)
        self.last = None

    def _first_guess(self, x):
        """u_d everywhere, or u_d + a n_j with |n_j| <= 1 (as GradientNMPC picks u_{0,M})."""
        m = self.model.input_dim
        inputs = np.tile(self._u_d, (self.horizon, 1))
        if self._initial_sequence == 'random':
            directions = self._rng.standard_normal((self.horizon, m))
            directions /= np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-300)
            radii = self._rng.uniform(0.0, 1.0, (self.horizon, 1))
            inputs = inputs + self._scale * np.linalg.norm(x - self.goal) * radii * directions
        return np.clip(inputs.ravel(), self._lower, self._upper)

    def step(self, x, pending=None):
        """
        Solve the problem from the measured state ``x`` and return u_0; diagnostics in last.

        ``pending`` (shape (d, m)): inputs already sent that act before this one, applied to
        ``x`` through the model first, as :meth:`GradientNMPC.step` does.
        """
        start = time.perf_counter()
        x = self.model.check_state(x)
        delay = 0 if pending is None else len(pending)
        for u in ([] if pending is None else pending):
            x = np.asarray(self.model.f(x, self.model.check_input(u)), dtype=float)
        if self._guess is None:
            self._guess = self._first_guess(x)
        before = float(self._terminal(x, self._guess))
        solution = self._solver(x0=self._guess, p=x, lbx=self._lower, ubx=self._upper,
                                lam_x0=self._multipliers)
        success = bool(self._solver.stats()['success'])
        plan = np.clip(np.asarray(solution['x']).ravel(), self._lower, self._upper)
        m = self.model.input_dim
        self._guess = np.concatenate([plan[m:], np.clip(self._u_d, self._lower[:m],
                                                        self._upper[:m])])
        lam = np.asarray(solution['lam_x']).ravel()
        self._multipliers = np.concatenate([lam[m:], np.zeros(m)])
        self.last = TickDiagnostics(
            predicted_error_before=before, predicted_error=float(self._terminal(x, plan)),
            state_error=float(np.linalg.norm(x - self.goal)), step_size=float('nan'),
            halvings=0, sigma_min=float('nan'), open_loop=not success, skipped=False,
            compute_time=time.perf_counter() - start, delay_steps=delay)
        return plan[:m].copy()
