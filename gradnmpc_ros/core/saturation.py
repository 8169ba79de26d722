"""
Input saturation by a smooth transform, the bounded form of Wen & Jung eq. (28).

The paper writes u = (pi/2) u_max atan(2 v / (pi u_max)), whose limit is (pi^2/4) u_max, not
u_max, and whose slope at zero is 1: the constants are swapped. The map used here,

    u = s(v) = (2/pi) u_max atan(pi v / (2 u_max)),

keeps slope 1 at v = 0 and satisfies |u| < u_max for every finite v, which is what the paper
intends ("a hard constraint |u| <= u_max"). The controller plans in v and applies s(v); the chain
rule ds/dv = 1 / (1 + (pi v / (2 u_max))^2) enters the input Jacobian B.
"""

import numpy as np

__all__ = ['Saturation']


class Saturation:
    """
    The transform s(v) per input channel; a channel with u_max = inf is left unbounded.

    Parameters
    ----------
    u_max : float or array_like, shape (m,)
        Positive bounds; a scalar applies to every channel.
    input_dim : int
        m, the number of inputs.

    """

    def __init__(self, u_max, input_dim):
        arr = np.array(u_max, dtype=float)
        if arr.ndim == 0:
            arr = np.full(input_dim, arr)
        if arr.shape != (input_dim,):
            raise ValueError(f'u_max has {arr.size} values, the model has {input_dim} inputs')
        if np.any(np.isnan(arr)) or np.any(arr <= 0.0):
            raise ValueError(f'u_max must be positive in every channel (got {arr.tolist()})')
        self.u_max = arr
        self._bounded = np.isfinite(arr)
        self._scale = np.where(self._bounded, np.pi / (2.0 * np.where(self._bounded, arr, 1.0)),
                               0.0)
        self._all_bounded = bool(np.all(self._bounded))
        self._inverse_scale = 2.0 * arr / np.pi

    def __call__(self, v):
        """Map v to u = s(v), shape of ``v`` (..., m)."""
        v = np.asarray(v, dtype=float)
        if self._all_bounded:
            return np.arctan(self._scale * v) * self._inverse_scale
        with np.errstate(invalid='ignore'):
            bounded = np.arctan(self._scale * v) / np.where(self._bounded, self._scale, 1.0)
        return np.where(self._bounded, bounded, v)

    def derivative(self, v):
        """ds/dv = 1 / (1 + (pi v / (2 u_max))^2), shape of ``v``."""
        v = np.asarray(v, dtype=float)
        return 1.0 / (1.0 + (self._scale * v) ** 2)

    def inverse(self, u, margin=1e-9):
        """Map u back to v = s^-1(u), |u| clipped to (1 - margin) u_max so that v is finite."""
        u = np.asarray(u, dtype=float)
        limit = np.where(self._bounded, (1.0 - margin) * self.u_max, np.inf)
        clipped = np.clip(u, -limit, limit)
        with np.errstate(invalid='ignore'):
            bounded = np.tan(self._scale * clipped) / np.where(self._bounded, self._scale, 1.0)
        return np.where(self._bounded, bounded, u)

    def __repr__(self):
        """Show the bounds."""
        return f'Saturation(u_max={self.u_max.tolist()})'
