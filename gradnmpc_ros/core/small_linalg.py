"""
``eigh`` and ``lstsq`` for the small systems of a tick, without numpy's per-call wrapper.

A tick solves one n x n symmetric eigenproblem (D D^T, eq. (12)) and, when it is ill
conditioned, one n x Mm least-squares problem. For n = 5 numpy's Python wrappers cost about as
much as LAPACK itself (lstsq 22 us of which 10 us are argument checks and conversions, eigh 8
of which 4). These call the same LAPACK kernels (numpy's ``_umath_linalg`` gufuncs), with the
same error handling, so the results are the same bits; the wrappers are used instead when that
module is missing or gives any other result on a check problem at import.
"""

import numpy as np

__all__ = ['eigh', 'lstsq']


def _raise_nonconvergence(err, flag):
    raise np.linalg.LinAlgError('the eigen- or least-squares solver did not converge')


def _public_eigh(gram):
    return np.linalg.eigh(gram)


def _public_lstsq(matrix, rhs):
    return np.linalg.lstsq(matrix, rhs, rcond=None)[0]


def _fast():
    """Return the gufunc versions of (eigh, lstsq), or None if they are unavailable."""
    try:
        from numpy.linalg import _umath_linalg
        eigh_gufunc, lstsq_gufunc = _umath_linalg.eigh_lo, _umath_linalg.lstsq
    except (ImportError, AttributeError):
        return None
    eps = np.finfo(float).eps

    def fast_eigh(gram):
        """(eigenvalues, eigenvectors) of a real symmetric matrix, as np.linalg.eigh."""
        with np.errstate(call=_raise_nonconvergence, invalid='call', over='ignore',
                         divide='ignore', under='ignore'):
            return eigh_gufunc(gram, signature='d->dd')

    def fast_lstsq(matrix, rhs):
        """Solve matrix x = rhs (a vector) for the minimum-norm least-squares x, rcond=None."""
        rows, cols = matrix.shape
        with np.errstate(call=_raise_nonconvergence, invalid='call', over='ignore',
                         divide='ignore', under='ignore'):
            solution = lstsq_gufunc(matrix, rhs[:, None], eps * max(rows, cols),
                                    signature='ddd->ddid')[0]
        return solution[:, 0]

    try:
        rng = np.random.default_rng(0)
        for rows, cols in ((5, 30), (3, 2), (4, 4)):
            matrix = rng.standard_normal((rows, cols))
            matrix[-1] = matrix[0]  # rank deficient, as deep in saturation
            # and a singular value between eps min(rows, cols) and eps max(rows, cols), which
            # numpy's default cut-off drops
            matrix[-2] = matrix[1] + 0.5 * (rows + cols) * eps * np.linalg.norm(matrix[1]) \
                * np.eye(rows, cols)[0]
            rhs = rng.standard_normal(rows)
            gram = matrix @ matrix.T
            values, vectors = fast_eigh(gram)
            reference = _public_eigh(gram)
            if not (np.array_equal(values, reference[0]) and np.array_equal(vectors, reference[1])
                    and np.array_equal(fast_lstsq(matrix, rhs), _public_lstsq(matrix, rhs))):
                return None
    except Exception:  # a numpy whose private gufuncs take other arguments
        return None
    return fast_eigh, fast_lstsq


_FAST = _fast()

#: eigh(gram) -> (eigenvalues ascending, eigenvectors), as ``np.linalg.eigh``.
eigh = _public_eigh if _FAST is None else _FAST[0]
#: lstsq(matrix, rhs) -> x, as ``np.linalg.lstsq(matrix, rhs, rcond=None)[0]`` for a vector.
lstsq = _public_lstsq if _FAST is None else _FAST[1]
