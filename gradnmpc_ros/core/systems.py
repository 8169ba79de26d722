"""
The four example systems of Wen & Jung, Section III, eqs. (29)-(32), with analytic Jacobians.

The unicycle, the double chain and the satellite are driftless, xdot = g(x) u, discretized by the
finite difference (2) with the sampling period ``ts``; the example of Grimm et al. (32) is a
discrete-time system. All methods broadcast over leading batch dimensions.
"""

from dataclasses import dataclass

import numpy as np

from .models import Model, register_model

__all__ = ['DoubleChain', 'Example', 'Grimm', 'PAPER_EXAMPLES', 'Satellite', 'Unicycle']


def _start(x0, inputs, n):
    """
    Allocate the states (..., M + 1, n) of a rollout with x0 in the first row.

    The closed-form rollouts then fill rows 1.. with the Euler increments ts g(x_j) u_j and sum
    them cumulatively, in the same order as a step-by-step loop, so they equal it bit for bit.
    """
    out = np.empty(inputs.shape[:-2] + (inputs.shape[-2] + 1, n))
    out[..., 0, :] = x0
    return out


class Unicycle(Model):
    """
    Kinematic unicycle, eq. (29): xdot = cos(theta) v, ydot = sin(theta) v, thetadot = omega.

    State (x, y, theta) in metres and radians; input (v, omega), the driving and steering
    velocities. The only singular control is v = omega = 0 over the whole horizon (Section III-A),
    so the controller needs a random initial sequence.
    """

    name = 'unicycle'
    state_labels = ('x', 'y', 'theta')
    input_labels = ('v', 'omega')
    angular_states = (2,)

    def continuous(self, x, u):
        """g(x) u of eq. (29)."""
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        theta, v = x[..., 2], u[..., 0]
        return np.stack(np.broadcast_arrays(np.cos(theta) * v, np.sin(theta) * v, u[..., 1]),
                        axis=-1)

    def continuous_jacobians(self, x, u):
        """d(g(x)u)/dx and g(x) of eq. (29)."""
        jac_a, jac_b = self.jacobians(x, u)
        jac_a -= np.eye(3)
        return jac_a / self.ts, jac_b / self.ts

    def jacobians(self, x, u):
        """Return A = I + ts d(g(x)u)/dx and B = ts g(x) of eq. (29) discretized by (2)."""
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        batch = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        ts_cos, ts_sin = self.ts * np.cos(x[..., 2]), self.ts * np.sin(x[..., 2])
        jac_a = np.zeros(batch + (3, 3))
        jac_a[..., 0, 0] = jac_a[..., 1, 1] = jac_a[..., 2, 2] = 1.0
        jac_a[..., 0, 2] = -ts_sin * u[..., 0]
        jac_a[..., 1, 2] = ts_cos * u[..., 0]
        jac_b = np.zeros(batch + (3, 2))
        jac_b[..., 0, 0] = ts_cos
        jac_b[..., 1, 0] = ts_sin
        jac_b[..., 2, 1] = self.ts
        return jac_a, jac_b

    def rollout(self, x0, inputs):
        """Euler rollout in closed form: theta is a cumulative sum, then x and y are too."""
        inputs = np.asarray(inputs, dtype=float)
        out = _start(x0, inputs, 3)
        ts, v = self.ts, inputs[..., 0]
        out[..., 1:, 2] = ts * inputs[..., 1]
        np.cumsum(out[..., 2], axis=-1, out=out[..., 2])
        heading = out[..., :-1, 2]
        out[..., 1:, 0] = ts * (np.cos(heading) * v)
        out[..., 1:, 1] = ts * (np.sin(heading) * v)
        np.cumsum(out[..., :2], axis=-2, out=out[..., :2])
        return out


class DoubleChain(Model):
    """
    Double chain of depth 2, eq. (30): x1' = u1, x2' = u2, x3' = x2 u1, x4' = u3, x5' = x4 u1.

    Singular only when u1 is zero over the whole horizon (Section III-B).
    """

    name = 'double_chain'
    state_labels = ('x1', 'x2', 'x3', 'x4', 'x5')
    input_labels = ('u1', 'u2', 'u3')

    def continuous(self, x, u):
        """g(x) u of eq. (30)."""
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        u1 = u[..., 0]
        return np.stack(np.broadcast_arrays(u1, u[..., 1], x[..., 1] * u1, u[..., 2],
                                            x[..., 3] * u1), axis=-1)

    def continuous_jacobians(self, x, u):
        """d(g(x)u)/dx and g(x) of eq. (30)."""
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        batch = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        jx = np.zeros(batch + (5, 5))
        jx[..., 2, 1] = u[..., 0]
        jx[..., 4, 3] = u[..., 0]
        ju = np.zeros(batch + (5, 3))
        ju[..., 0, 0] = 1.0
        ju[..., 1, 1] = 1.0
        ju[..., 2, 0] = x[..., 1]
        ju[..., 3, 2] = 1.0
        ju[..., 4, 0] = x[..., 3]
        return jx, ju

    def rollout(self, x0, inputs):
        """Euler rollout in closed form: x1, x2, x4 are cumulative sums, then x3 and x5 are too."""
        inputs = np.asarray(inputs, dtype=float)
        out = _start(x0, inputs, 5)
        ts, u1 = self.ts, inputs[..., 0]
        out[..., 1:, 0] = ts * u1
        out[..., 1:, 1] = ts * inputs[..., 1]
        out[..., 1:, 3] = ts * inputs[..., 2]
        np.cumsum(out[..., :2], axis=-2, out=out[..., :2])
        np.cumsum(out[..., 3], axis=-1, out=out[..., 3])
        out[..., 1:, 2] = ts * (out[..., :-1, 1] * u1)
        out[..., 1:, 4] = ts * (out[..., :-1, 3] * u1)
        np.cumsum(out[..., 2::2], axis=-2, out=out[..., 2::2])
        return out


class Satellite(Model):
    """
    Under-actuated satellite in vector quaternion form, eq. (31), with u3 = 0.

    xdot = 1/2 (-x^ + sqrt(1 - |x|^2) I) (u1, u2, 0), where x^ is the cross-product matrix. The
    domain is |x| <= 1; the Euler step (2) can leave it by O(ts^2), so the square root is taken of
    max(0, 1 - |x|^2).
    """

    name = 'satellite'
    state_labels = ('q1', 'q2', 'q3')
    input_labels = ('w1', 'w2')

    def in_domain(self, x):
        """|x| <= 1, the unit ball of vector quaternions."""
        x = np.asarray(x, dtype=float)
        return bool(np.all(np.isfinite(x)) and np.linalg.norm(x) <= 1.0)

    @staticmethod
    def _scalar_part(x):
        return np.sqrt(np.maximum(0.0, 1.0 - np.sum(x * x, axis=-1)))

    def continuous(self, x, u):
        """g(x) u of eq. (31): 1/2 (w x x + sqrt(1 - |x|^2) w) with w = (u1, u2, 0)."""
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        w = np.concatenate([u, np.zeros(u.shape[:-1] + (1,))], axis=-1)
        c = self._scalar_part(x)[..., None]
        return 0.5 * (np.cross(w, x) + c * w)

    def continuous_jacobians(self, x, u):
        """d(g(x)u)/dx = 1/2 ([w]x - w x^T / c) and g(x) = 1/2 (-[x]x + c I)[:, :2]."""
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        batch = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        x = np.broadcast_to(x, batch + (3,))
        w = np.concatenate([np.broadcast_to(u, batch + (2,)), np.zeros(batch + (1,))], axis=-1)
        c = self._scalar_part(x)
        with np.errstate(divide='ignore', invalid='ignore'):
            dc = np.where(c[..., None] > 0.0, -x / c[..., None], 0.0)
        jx = 0.5 * (_cross_matrix(w) + w[..., :, None] * dc[..., None, :])
        g = 0.5 * (-_cross_matrix(x) + c[..., None, None] * np.eye(3))
        return jx, g[..., :, :2]


def _cross_matrix(a):
    """Return the matrix a^ with a^ b = a x b, shape (..., 3, 3)."""
    out = np.zeros(a.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -a[..., 2], a[..., 1]
    out[..., 1, 0], out[..., 1, 2] = a[..., 2], -a[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -a[..., 1], a[..., 0]
    return out


class Grimm(Model):
    """
    The discrete-time example of Grimm et al., eq. (32).

    x1+ = x1 (1 - u), x2+ = sqrt(x1^2 + x2^2) u. Not a discretized driftless system: ``ts`` only
    sets the tick period. At the origin the square root is not differentiable; its Jacobian row is
    taken as zero there.
    """

    name = 'grimm'
    state_labels = ('x1', 'x2')
    input_labels = ('u',)
    has_continuous = False

    def f(self, x, u):
        """Eq. (32)."""
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        radius = np.hypot(x[..., 0], x[..., 1])
        return np.stack(np.broadcast_arrays(x[..., 0] * (1.0 - u[..., 0]), radius * u[..., 0]),
                        axis=-1)

    def jacobians(self, x, u):
        """Return A = [[1 - u, 0], [u x1 / r, u x2 / r]] and B = [[-x1], [r]], r = |x|."""
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        batch = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        x = np.broadcast_to(x, batch + (2,))
        uu = np.broadcast_to(u[..., 0], batch)
        radius = np.hypot(x[..., 0], x[..., 1])
        with np.errstate(divide='ignore', invalid='ignore'):
            unit = np.where(radius[..., None] > 0.0, x / radius[..., None], 0.0)
        jac_a = np.zeros(batch + (2, 2))
        jac_a[..., 0, 0] = 1.0 - uu
        jac_a[..., 1, :] = uu[..., None] * unit
        jac_b = np.stack([-x[..., 0], radius], axis=-1)[..., None]
        return jac_a, jac_b


for _cls in (Unicycle, DoubleChain, Satellite, Grimm):
    register_model(_cls.name, _cls)


@dataclass(frozen=True)
class Example:
    """One of the paper's Section III examples: model, initial state, horizon, constraint."""

    model: str
    x0: tuple
    horizon: int
    u_max: tuple
    initial_sequence: str = 'zeros'
    process_noise: float = 0.0
    figure: str = ''


PAPER_EXAMPLES = {
    'unicycle': Example('unicycle', (0.0, 5.0, 0.0), 10, (0.3, 0.3), 'random', figure='2, 3'),
    'double_chain': Example('double_chain', (-5.0, 5.0, 10.0, -20.0, 8.0), 10, (1.0, 1.0, 1.0),
                            figure='4'),
    'satellite': Example('satellite', (0.1, 0.1, 0.707), 10, (20.0, 20.0), figure='5'),
    'grimm': Example('grimm', (5.0, 10.0), 1, (), process_noise=0.01, figure='6'),
}
