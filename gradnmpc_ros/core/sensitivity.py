"""
The sensitivity D_k of the M-step prediction, eqs. (13)-(14), and the minimum-norm step of (12).

D_k = d phi_M / d u_{k,M} maps a change of the input sequence to the change of the predicted
state x_{k+M}; Algorithm 1 solves D_k Delta u = -e_{k,M} for the smallest Delta u each tick.
"""

import math

import numpy as np

from . import small_linalg

__all__ = ['sensitivity_matrix', 'solve_min_norm']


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


def solve_min_norm(jac, error, gram, rcond):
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


def refinement_step(jac, error, refinement, rcond, lm_damping):
    """
    Return Delta u for h = 1 (flat, length mM) and sigma_min(D_k), by the refinement chosen.

    ``'newton'``: the minimum-norm solution of D_k Delta u = -e_{k,M}, eqs. (10)-(12);
    ``'steepest_descent'``: -s D_k^T e_{k,M} at the minimum s along it; otherwise
    Levenberg-Marquardt, damped by ``lm_damping`` times the largest eigenvalue of D_k D_k^T.
    """
    gram = jac @ jac.T
    if refinement == 'newton':
        return solve_min_norm(jac, error, gram, rcond)
    eigvals = np.linalg.eigvalsh(gram)
    sigma_min = math.sqrt(max(eigvals[0], 0.0)) if jac.shape[0] <= jac.shape[1] else 0.0
    if refinement == 'steepest_descent':
        gradient = jac.T @ error
        curvature = _norm(jac @ gradient) ** 2
        scale = _norm(gradient) ** 2 / curvature if curvature > 0.0 else 0.0
        return -scale * gradient, sigma_min
    damping = lm_damping * max(eigvals[-1], np.finfo(float).tiny)
    return -(jac.T @ np.linalg.solve(gram + damping * np.eye(len(error)), error)), sigma_min


def _norm(vector):
    return float(np.sqrt(np.dot(vector, vector)))
