"""Element Hessians projected onto the positive semidefinite cone, in batches.

The projection of a symmetric matrix ``A = V diag(w) V^T`` is ``V diag(max(w, 0)) V^T``:
the nearest positive semidefinite matrix in the Frobenius norm (Higham, *Computing a nearest
symmetric positive semidefinite matrix*, 1988). Summed over elements it gives a positive
semidefinite stiffness that keeps each element's own curvature where that is positive, the
preconditioner of projected Newton methods (Teran, Sifakis, Irving & Fedkiw, *Robust
quasistatic finite elements and flesh simulation*, 2005). Every matrix pays for an
eigendecomposition: a paper hinge's Hessian ``f'(c) grad^2 c + f''(c) grad c grad c^T`` is
indefinite at flat and at relaxed states alike, so a semidefiniteness test first (a batched
Cholesky costs about what ``eigvalsh`` does) would only add to the cost. Bars have a closed
form (:func:`springfem.elements.bars.evaluate` with ``psd=True``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["project_psd"]


def project_psd(A):
    """The nearest positive semidefinite matrix of each matrix of a batch.

    Parameters
    ----------
    A : ndarray, shape (n, m, m)
        Symmetric matrices (element Hessians).

    Returns
    -------
    ndarray, shape (n, m, m)
        ``V diag(max(w, 0)) V^T`` for each ``A = V diag(w) V^T``; a new array.

    Examples
    --------
    >>> P = project_psd(np.array([[[1.0, 2.0], [2.0, 1.0]]]))  # eigenvalues 3 and -1
    >>> np.round(P, 12)
    array([[[1.5, 1.5],
            [1.5, 1.5]]])
    """
    A = np.asarray(A, dtype=float)
    if not len(A):
        return A.copy()
    w, V = np.linalg.eigh(A)
    return (V * np.maximum(w, 0.0)[:, None, :]) @ V.transpose(0, 2, 1)
