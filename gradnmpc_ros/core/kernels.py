"""
Compiled fast path (numba) for the built-in models' rollouts, Jacobians and D_k.

The numpy code in :mod:`~gradnmpc_ros.core.systems` and :mod:`~gradnmpc_ros.core.nmpc` is the
reference; these kernels compute the same quantities with loops that numba compiles, so a tick
of Algorithm 1 costs a few numpy calls instead of a few dozen. They agree with the reference to
rounding (the tests compare them). Without numba, :func:`kernels_for` returns None and the
controller uses the numpy path. Compiled code is cached on disk (``cache=True``), so only the
first run on a machine pays the compilation, about a second per model: ``scripts/bootstrap``
pays it at install time (:func:`main`), and the controller node
calls :func:`warm_up` before its first tick, so compilation never happens inside the control
loop.

The environment variable ``GRADNMPC_BACKEND=numpy`` makes every ``backend='auto'`` controller
take the numpy path (an explicit ``backend='numba'`` still compiles): the test suite runs once
that way to check that no claim depends on which path did the rounding.
"""

import importlib.util
import math
import os
import time

import numpy as np

__all__ = ['FORCE_VARIABLE', 'available', 'backend_label', 'forced_numpy', 'fallback_reason',
           'kernels_for', 'warm_up']

FORCE_VARIABLE = 'GRADNMPC_BACKEND'


def available():
    """Whether numba is installed (it is imported only when a controller first needs it)."""
    return importlib.util.find_spec('numba') is not None


def forced_numpy():
    """Whether ``GRADNMPC_BACKEND=numpy`` asks every ``backend='auto'`` to take the numpy path."""
    return os.environ.get(FORCE_VARIABLE, '').strip().lower() == 'numpy'


def fallback_reason(model):
    """
    Say why ``backend='auto'`` computes ``model`` with numpy, or return None if it uses numba.

    Returns
    -------
    str or None
        ``'GRADNMPC_BACKEND=numpy'``, ``'numba not installed'`` or ``'not a built-in model'``.

    """
    from .systems import DoubleChain, Grimm, Satellite, Unicycle
    if forced_numpy():
        return f'{FORCE_VARIABLE}=numpy'
    if not available():
        return 'numba not installed'
    if type(model) not in (Unicycle, DoubleChain, Satellite, Grimm):
        return 'not a built-in model'
    return None


def backend_label(backend, model):
    """
    Say which backend computed ``model``: ``'numba'``, or ``'numpy (why)'`` when auto fell back.

    ``backend`` is a controller's resolved :attr:`GradientNMPC.backend` (``'numba'`` or
    ``'numpy'``); the reason is :func:`fallback_reason`'s, absent for a numpy path asked for
    by name while numba could have run.
    """
    why = fallback_reason(model) if backend == 'numpy' else None
    return backend if why is None else f'{backend} ({why})'


def _build():
    import numba
    njit = numba.njit(cache=True, nogil=True)

    @njit
    def unicycle_rollout(x0, inputs, ts):
        count, horizon = inputs.shape[0], inputs.shape[1]
        out = np.empty((count, horizon + 1, 3))
        for b in range(count):
            px, py, th = x0[0], x0[1], x0[2]
            out[b, 0, 0], out[b, 0, 1], out[b, 0, 2] = px, py, th
            for j in range(horizon):
                v = inputs[b, j, 0]
                px += ts * (math.cos(th) * v)
                py += ts * (math.sin(th) * v)
                th += ts * inputs[b, j, 1]
                out[b, j + 1, 0], out[b, j + 1, 1], out[b, j + 1, 2] = px, py, th
        return out

    @njit
    def unicycle_jacobians(states, inputs, ts):
        horizon = inputs.shape[0]
        jac_a = np.zeros((horizon, 3, 3))
        jac_b = np.zeros((horizon, 3, 2))
        for i in range(horizon):
            tc, tsn = ts * math.cos(states[i, 2]), ts * math.sin(states[i, 2])
            jac_a[i, 0, 0] = jac_a[i, 1, 1] = jac_a[i, 2, 2] = 1.0
            jac_a[i, 0, 2] = -tsn * inputs[i, 0]
            jac_a[i, 1, 2] = tc * inputs[i, 0]
            jac_b[i, 0, 0], jac_b[i, 1, 0], jac_b[i, 2, 1] = tc, tsn, ts
        return jac_a, jac_b

    @njit
    def chain_rollout(x0, inputs, ts):
        count, horizon = inputs.shape[0], inputs.shape[1]
        out = np.empty((count, horizon + 1, 5))
        for b in range(count):
            x = x0.copy()
            out[b, 0] = x
            for j in range(horizon):
                u1 = inputs[b, j, 0]
                x3 = x[2] + ts * (x[1] * u1)
                x5 = x[4] + ts * (x[3] * u1)
                x[0] += ts * u1
                x[1] += ts * inputs[b, j, 1]
                x[3] += ts * inputs[b, j, 2]
                x[2], x[4] = x3, x5
                out[b, j + 1] = x
        return out

    @njit
    def chain_jacobians(states, inputs, ts):
        horizon = inputs.shape[0]
        jac_a = np.zeros((horizon, 5, 5))
        jac_b = np.zeros((horizon, 5, 3))
        for i in range(horizon):
            for r in range(5):
                jac_a[i, r, r] = 1.0
            jac_a[i, 2, 1] = ts * inputs[i, 0]
            jac_a[i, 4, 3] = ts * inputs[i, 0]
            jac_b[i, 0, 0] = ts
            jac_b[i, 1, 1] = ts
            jac_b[i, 2, 0] = ts * states[i, 1]
            jac_b[i, 3, 2] = ts
            jac_b[i, 4, 0] = ts * states[i, 3]
        return jac_a, jac_b

    @njit
    def satellite_rollout(x0, inputs, ts):
        count, horizon = inputs.shape[0], inputs.shape[1]
        out = np.empty((count, horizon + 1, 3))
        for b in range(count):
            q1, q2, q3 = x0[0], x0[1], x0[2]
            out[b, 0, 0], out[b, 0, 1], out[b, 0, 2] = q1, q2, q3
            for j in range(horizon):
                w1, w2 = inputs[b, j, 0], inputs[b, j, 1]
                c = math.sqrt(max(0.0, 1.0 - (q1 * q1 + q2 * q2 + q3 * q3)))
                d1 = 0.5 * ((w2 * q3 - 0.0 * q2) + c * w1)
                d2 = 0.5 * ((0.0 * q1 - w1 * q3) + c * w2)
                d3 = 0.5 * ((w1 * q2 - w2 * q1) + c * 0.0)
                q1, q2, q3 = q1 + ts * d1, q2 + ts * d2, q3 + ts * d3
                out[b, j + 1, 0], out[b, j + 1, 1], out[b, j + 1, 2] = q1, q2, q3
        return out

    @njit
    def satellite_jacobians(states, inputs, ts):
        horizon = inputs.shape[0]
        jac_a = np.zeros((horizon, 3, 3))
        jac_b = np.zeros((horizon, 3, 2))
        for i in range(horizon):
            q = states[i]
            w = np.array([inputs[i, 0], inputs[i, 1], 0.0])
            c = math.sqrt(max(0.0, 1.0 - (q[0] * q[0] + q[1] * q[1] + q[2] * q[2])))
            wx = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
            qx = np.array([[0.0, -q[2], q[1]], [q[2], 0.0, -q[0]], [-q[1], q[0], 0.0]])
            for r in range(3):
                for k in range(3):
                    dc = -q[k] / c if c > 0.0 else 0.0
                    jac_a[i, r, k] = (1.0 if r == k else 0.0) + ts * 0.5 * (wx[r, k] + w[r] * dc)
                for k in range(2):
                    jac_b[i, r, k] = ts * 0.5 * (-qx[r, k] + (c if r == k else 0.0))
        return jac_a, jac_b

    @njit
    def grimm_rollout(x0, inputs, ts):
        count, horizon = inputs.shape[0], inputs.shape[1]
        out = np.empty((count, horizon + 1, 2))
        for b in range(count):
            x1, x2 = x0[0], x0[1]
            out[b, 0, 0], out[b, 0, 1] = x1, x2
            for j in range(horizon):
                u = inputs[b, j, 0]
                x1, x2 = x1 * (1.0 - u), math.hypot(x1, x2) * u
                out[b, j + 1, 0], out[b, j + 1, 1] = x1, x2
        return out

    @njit
    def grimm_jacobians(states, inputs, ts):
        horizon = inputs.shape[0]
        jac_a = np.zeros((horizon, 2, 2))
        jac_b = np.zeros((horizon, 2, 1))
        for i in range(horizon):
            x1, x2, u = states[i, 0], states[i, 1], inputs[i, 0]
            r = math.hypot(x1, x2)
            jac_a[i, 0, 0] = 1.0 - u
            if r > 0.0:
                jac_a[i, 1, 0], jac_a[i, 1, 1] = u * x1 / r, u * x2 / r
            jac_b[i, 0, 0], jac_b[i, 1, 0] = -x1, r
        return jac_a, jac_b

    @njit
    def sensitivity(jac_a, jac_b):
        horizon, n, m = jac_b.shape
        jac = np.empty((n, horizon * m))
        product = np.eye(n)
        scratch = np.empty((n, n))
        for i in range(horizon - 1, -1, -1):
            for r in range(n):
                for c in range(m):
                    acc = 0.0
                    for k in range(n):
                        acc += product[r, k] * jac_b[i, k, c]
                    jac[r, i * m + c] = acc
                for c in range(n):
                    acc = 0.0
                    for k in range(n):
                        acc += product[r, k] * jac_a[i, k, c]
                    scratch[r, c] = acc
            product, scratch = scratch, product
        return jac

    return {
        'unicycle': (unicycle_rollout, unicycle_jacobians),
        'double_chain': (chain_rollout, chain_jacobians),
        'satellite': (satellite_rollout, satellite_jacobians),
        'grimm': (grimm_rollout, grimm_jacobians),
        'sensitivity': sensitivity,
    }


_KERNELS = {}


class Kernels:
    """The compiled rollout, Jacobians and D_k for one built-in model and its ts."""

    def __init__(self, rollout, jacobians, sensitivity, ts):
        self._rollout, self._jacobians, self.sensitivity = rollout, jacobians, sensitivity
        self._ts = ts

    def rollout(self, x0, inputs):
        """States (M + 1, n) for inputs (M, m), or (K, M + 1, n) for a batch (K, M, m)."""
        inputs = np.ascontiguousarray(inputs, dtype=float)
        if inputs.ndim == 2:
            return self._rollout(np.ascontiguousarray(x0, dtype=float), inputs[None],
                                 self._ts)[0]
        return self._rollout(np.ascontiguousarray(x0, dtype=float), inputs, self._ts)

    def jacobians(self, states, inputs):
        """Jacobians A (M, n, n) and B (M, n, m) along the states (M, n) and inputs (M, m)."""
        return self._jacobians(np.ascontiguousarray(states), np.ascontiguousarray(inputs),
                               self._ts)


def kernels_for(model):
    """Compiled kernels for a built-in model (exactly its class), or None."""
    if not available():
        return None
    from .systems import DoubleChain, Grimm, Satellite, Unicycle
    if type(model) not in (Unicycle, DoubleChain, Satellite, Grimm):
        return None
    if not _KERNELS:
        _KERNELS.update(_build())
    rollout, jacobians = _KERNELS[model.name]
    return Kernels(rollout, jacobians, _KERNELS['sensitivity'], model.ts)


def warm_up(model):
    """
    Compile or load from the disk cache the kernels of ``model`` now; return what happened.

    The kernels are called once with arguments of the types Algorithm 1 passes (C-contiguous
    float64: a batch of input sequences, the Jacobians along a horizon), so the first real
    tick finds them ready. Returns one line for the log: ``'numpy path (...)'``, ``'loaded
    from the cache in 0.2 s'`` or ``'compiled in 1.9 s (no cache yet)'``.
    """
    why = fallback_reason(model)
    if why is not None:
        return f'numpy path for {model.name} ({why}): nothing to compile'
    fast = kernels_for(model)
    started = time.perf_counter()
    n, m = model.state_dim, model.input_dim
    x0 = np.zeros(n)
    inputs = np.zeros((2, 2, m))
    states = fast.rollout(x0, inputs)[0]
    jac_a, jac_b = fast.jacobians(states[:-1], inputs[0])
    fast.sensitivity(jac_a, np.ascontiguousarray(jac_b * np.ones((2, 1, m))))
    seconds = time.perf_counter() - started
    dispatchers = (fast._rollout, fast._jacobians, fast.sensitivity)
    misses = sum(sum(d.stats.cache_misses.values()) for d in dispatchers)
    if misses:
        return (f'numba kernels for {model.name} compiled in {seconds:.1f} s (no disk cache '
                f'yet; scripts/bootstrap compiles them ahead)')
    return f'numba kernels for {model.name} loaded from the disk cache in {seconds:.2f} s'


def main(argv=None):
    """Compile (or check the cache of) the kernels of every built-in model; print each."""
    from .systems import DoubleChain, Grimm, Satellite, Unicycle
    if not available():
        print('numba is not installed: the numpy path is used, nothing to compile')
        return 0
    for cls in (Unicycle, DoubleChain, Satellite, Grimm):
        print(warm_up(cls()))
    return 0
