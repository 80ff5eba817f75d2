"""The ends of the spectrum of a symmetric sparse matrix: lowest eigenpairs, largest eigenvalue.

- :func:`lowest_modes`: the lowest eigenpairs, by dense ``scipy.linalg.eigh`` for small
  matrices and by sparse shift-invert Lanczos (``scipy.sparse.linalg.eigsh``, the shifted
  matrix factorised by :mod:`springfem.solvers.linalg`) for large ones;
- :func:`largest_eigenvalue`: the largest eigenvalue (Lanczos from a seeded start; dense
  for tiny matrices).

Used by the floppy-mode analysis (:mod:`springfem.analysis.modes`, which re-exports both), by the
Newton solver's saddle test and by the continuation protocol. Eigenvalues of a Hessian are
in units of k (energy per length squared).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from springfem.solvers import linalg

__all__ = ["lowest_modes", "largest_eigenvalue", "DENSE_MAX"]

#: Matrices with at most this many rows are diagonalised densely (``scipy.linalg.eigh``).
DENSE_MAX = 3000

_SHIFT0 = 1e-8  # first shift of the shift-invert factorisation, relative to the Gershgorin bound
_SHIFT_GROWTH = 100.0
_K0 = 16  # first number of eigenpairs of the sparse search "all below tol"
_N_CHECK = 4  # eigenpairs of each deflated search for copies Lanczos missed


def _seeded_vector(n, seed=0):
    return np.random.default_rng(seed).standard_normal(n)


def _gershgorin(H):
    """An upper bound on the spectral radius of H: its largest absolute row sum."""
    return float(abs(H).sum(axis=1).max()) if H.nnz else 0.0


def largest_eigenvalue(H, rtol=1e-8):
    """Largest eigenvalue of a symmetric sparse matrix (Lanczos, seeded start).

    Parameters
    ----------
    H : scipy.sparse matrix, shape (n, n)
    rtol : float
        Relative accuracy asked of ARPACK.

    Returns
    -------
    float

    Examples
    --------
    >>> largest_eigenvalue(sp.diags([1.0, 2.0, 5.0, 3.0]))
    5.0
    """
    n = H.shape[0]
    if n <= 16:
        return float(la.eigvalsh(_dense(H))[-1]) if n else 0.0
    w = spla.eigsh(sp.csr_matrix(H), k=1, which="LA", tol=rtol, v0=_seeded_vector(n, 1),
                   return_eigenvectors=False)
    return float(w[0])


def _dense(H):
    return H.toarray() if sp.issparse(H) else np.asarray(H, dtype=float)


def _shift_invert(H, backend):
    """Factorise ``H + s I`` for the smallest positive shift s of the sequence that works.

    Returns ``(s, LinearOperator applying (H + s I)^-1)``. The shifts run from 1e-8 times
    the Gershgorin bound ``g`` upwards by factors of 100; ``H + 2 g I`` is diagonally dominant,
    hence positive definite, which ends the sequence.
    """
    n = H.shape[0]
    g = max(_gershgorin(H), np.finfo(float).tiny)
    factor = linalg.make_factor(linalg.direct_backend(backend, n))
    s = _SHIFT0 * g
    while True:
        try:
            factor.factor(H, s)
            break
        except linalg.NotPositiveDefinite:
            if s >= 2 * g:
                raise
            s = min(s * _SHIFT_GROWTH, 2 * g)
    solve = lambda b: np.reshape(factor.solve(b), np.shape(b))  # noqa: E731
    return s, spla.LinearOperator((n, n), matvec=solve, matmat=solve, dtype=float)


def _eigsh_lowest(H, k, sigma, op):
    """The k eigenpairs of H nearest ``sigma`` (below the spectrum): ascending order."""
    n = H.shape[0]
    ncv = min(n, max(2 * k + 1, k + 32))
    try:
        w, V = spla.eigsh(H, k=k, sigma=sigma, which="LM", OPinv=op, ncv=ncv,
                          v0=_seeded_vector(n), maxiter=50 * n)
    except spla.ArpackNoConvergence:  # a wider Krylov space, once
        w, V = spla.eigsh(H, k=k, sigma=sigma, which="LM", OPinv=op, ncv=min(n, 2 * ncv),
                          v0=_seeded_vector(n), maxiter=100 * n)
    order = np.argsort(w)
    return w[order], V[:, order]


def _missed_copies(H, w, V, s, op, upto):
    """Add the eigenpairs ``<= upto`` that Lanczos missed; return the enlarged (w, V).

    Lanczos finds one vector per eigenvalue in exact arithmetic, and in floating point it
    can miss copies of a repeated one (a cluster of zero modes). Explicit deflation finds
    them: the missed copies are the dominant eigenvectors of ``P (H + s I)^-1 P``, P the
    projector onto the complement of the vectors found. New vectors (those with small
    residuals) are added and the pairs recomputed by Rayleigh-Ritz, until none is left.
    """
    n = H.shape[0]
    g = max(_gershgorin(H), np.finfo(float).tiny)
    while n - V.shape[1] > _N_CHECK + 1:
        def deflated(b, V=V):
            b = b - V @ (V.T @ b)
            b = op @ b
            return b - V @ (V.T @ b)

        op_d = spla.LinearOperator((n, n), matvec=deflated, dtype=float)
        nu, U = spla.eigsh(op_d, k=_N_CHECK, which="LA", v0=deflated(_seeded_vector(n, 2)),
                           maxiter=50 * n)
        lam = 1.0 / nu - s
        residual = np.linalg.norm(H @ U - U * lam, axis=0)
        new = (lam <= upto) & (residual <= 1e-6 * g)
        if not new.any():
            break
        W, _ = np.linalg.qr(np.concatenate([V, U[:, new]], axis=1))
        w, Y = np.linalg.eigh(W.T @ (H @ W))
        V = W @ Y
    return w, V


def _dense_lowest(H, k, tol, n_above):
    M = _dense(H)
    n = M.shape[0]
    if k is not None:
        return la.eigh(M, subset_by_index=[0, k - 1], driver="evx")
    w, V = la.eigh(M)  # all of them: the count below tol is not known in advance
    m = min(n, int(np.searchsorted(w, tol, side="right")) + n_above)
    return w[:m], V[:, :m]


def lowest_modes(H, k=None, tol=None, *, n_above=0, dense_max=DENSE_MAX, backend=None):
    """Lowest eigenpairs of a symmetric (sparse) matrix: k of them, or all below ``tol``.

    Parameters
    ----------
    H : scipy.sparse matrix or ndarray, shape (n, n)
        Symmetric, e.g. :meth:`springfem.Model.hessian`. It need not be positive definite.
    k : int, optional
        Number of eigenpairs wanted (``1 <= k <= n``).
    tol : float, optional
        Instead of ``k``: every eigenpair with eigenvalue ``<= tol``, followed by the next
        ``n_above`` ones (fewer when the spectrum ends).
    n_above : int
        With ``tol``: how many eigenpairs above ``tol`` to add (e.g. 1 to see the gap).
    dense_max : int
        Matrices with ``n <= dense_max`` are diagonalised by dense ``scipy.linalg.eigh``
        (all eigenpairs with ``tol``, a subset with ``k``); larger ones (or all with
        ``dense_max=0``) by shift-invert Lanczos: ``eigsh(H, k, sigma=-s, which="LM",
        OPinv=(H + s I)^-1)`` with ``H + s I`` factorised by :mod:`springfem.solvers.linalg`, s the
        smallest of ``1e-8 g, 1e-6 g, ...`` (g the largest absolute row sum of H) for which
        the factorisation succeeds, so that every eigenvalue exceeds ``-s`` and the ones
        nearest ``-s`` are the lowest. With ``tol`` the sparse search asks for 16, 32, 64,
        ... pairs until one more than ``n_above`` lies above ``tol``.
    backend : {"cholmod", "scipy"}, optional
        Factorisation of the sparse path (default: CHOLMOD when installed).

    Returns
    -------
    eigenvalues : ndarray, shape (m,)
        Ascending (units of H).
    vectors : ndarray, shape (n, m)
        Orthonormal eigenvectors, column j belonging to ``eigenvalues[j]``.

    Notes
    -----
    Lanczos can miss copies of a repeated eigenvalue (a cluster of zero modes, above all
    when the shift had to grow). The sparse path therefore ends with explicit deflation:
    Lanczos on ``P (H + s I)^-1 P``, P projecting out the vectors found, looks for further
    eigenpairs up to the last one returned, and adds them (Rayleigh-Ritz) until it finds
    none. The tests compare both paths on clusters of 23 and 67 equal eigenvalues.

    The rigid motions are not told apart here: at a loosely relaxed state, or under stress,
    they need not be the first eigenpairs. To leave them out, project them out with
    :func:`springfem.solvers.modal.deflated_lowest` (or
    :func:`springfem.analysis.eigenmodes.eigenmodes` for a model and a state).

    Examples
    --------
    >>> H = sp.diags([3.0, 0.0, 1.0, 0.0, 2.0]).tocsr()
    >>> w, V = lowest_modes(H, tol=1e-12, n_above=1)
    >>> w.tolist(), V.shape
    ([0.0, 0.0, 1.0], (5, 3))
    >>> w, V = lowest_modes(H, k=2, dense_max=0)  # sparse shift-invert
    >>> bool(np.allclose(w, 0.0))
    True
    """
    n = H.shape[0]
    if (k is None) == (tol is None):
        raise ValueError("give exactly one of k and tol")
    if k is not None and not 1 <= k <= n:
        raise ValueError(f"k must lie in [1, {n}], got {k!r}")
    if n_above < 0:
        raise ValueError(f"n_above must be >= 0, got {n_above!r}")
    if n <= dense_max or (k is not None and k >= n - 1) or n < 3:
        return _dense_lowest(H, k, tol, n_above)
    H = sp.csr_matrix(H)
    s, op = _shift_invert(H, backend)
    if k is not None:
        w, V = _eigsh_lowest(H, k, -s, op)
        w, V = _missed_copies(H, w, V, s, op, w[-1])
        return w[:k], V[:, :k]
    m = min(_K0, n - 2)
    while True:
        w, V = _eigsh_lowest(H, m, -s, op)
        below = int(np.searchsorted(w, tol, side="right"))
        if m - below > n_above:
            upto = w[below + n_above - 1] if below + n_above else tol
            w, V = _missed_copies(H, w, V, s, op, max(upto, tol))
            below = int(np.searchsorted(w, tol, side="right"))
            return w[:below + n_above], V[:, :below + n_above]
        if m >= n - 2:  # eigsh needs k < n - 1 here: finish densely
            return _dense_lowest(H, None, tol, n_above)
        m = min(2 * m, n - 2)
