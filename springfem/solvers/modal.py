"""The k lowest eigenpairs of a symmetric sparse matrix in the complement of a deflation basis.

:func:`deflated_lowest` solves ``H v = lambda v`` for ``v`` orthogonal to the columns of a
basis ``R`` (the rigid motions, say): the eigenpairs of ``P H P`` on ``range(P)``,
``P = I - R R^T``, without forming ``P H P``. Three methods:

- ``"shift-invert"``: Lanczos (``scipy.sparse.linalg.eigsh``) on the deflated inverse
  ``G_R = G - G R (R^T G R)^-1 R^T G`` with ``G = (H - sigma I)^-1`` factorised once
  (:mod:`springfem.solvers.linalg`: CHOLMOD, or scipy without it). ``G_R`` maps ``span(R)`` to
  zero and ``range(P)`` into itself, where its eigenvalues are ``1 / (lambda - sigma)``: the
  deflated directions are sent to infinity instead of being skipped by count;
- ``"lobpcg"``: ``scipy.sparse.linalg.lobpcg`` with ``Y = R`` (it iterates in the complement of
  ``R``), preconditioned by smoothed-aggregation AMG (pyamg) of ``H + s I``: no factorisation,
  for matrices whose factor does not fit in memory;
- ``"dense"``: ``scipy.linalg.eigh`` of ``Q^T H Q``, Q an orthonormal basis of ``range(P)``
  (small matrices; the reference of the tests).

Eigenvalues are in the units of H.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from springfem.solvers import linalg

__all__ = ["deflated_lowest", "ModalSolve", "MODAL_METHODS", "ITERATIVE_ABOVE"]

#: Values of ``method``.
MODAL_METHODS = ("auto", "shift-invert", "lobpcg", "dense")

#: ``method="auto"`` takes LOBPCG above this many unknowns (a sheet of 1e6 nodes), where a
#: Cholesky factor of a sheet Hessian needs about 9 GB; shift-invert below.
ITERATIVE_ABOVE = 3_000_000

_SHIFT0 = 1e-8  # first automatic shift, relative to the Gershgorin bound
_SHIFT_GROWTH = 100.0
_N_CHECK = 4  # eigenpairs of each search for copies Lanczos missed
_AMG_SHIFT = 1e-8  # shift of the matrix AMG preconditions, relative to the Gershgorin bound


@dataclass
class ModalSolve:
    """What :func:`deflated_lowest` computed (plain data).

    Attributes
    ----------
    eigenvalues : ndarray, shape (k,)
        Ascending (units of H).
    vectors : ndarray, shape (n, k)
        Orthonormal, orthogonal to the deflation basis.
    method : str
        ``"shift-invert"``, ``"lobpcg"`` or ``"dense"``.
    backend : str or None
        The factorisation of shift-invert (``"cholmod"``, ``"scipy"``, or ``"superlu"`` for
        an indefinite ``H - sigma I``), the preconditioner of LOBPCG (``"pyamg"`` or
        ``"none"``), None for dense.
    sigma : float or None
        The shift of shift-invert.
    iterations : int
        LOBPCG iterations; Lanczos restarts are not counted (0).
    """

    eigenvalues: np.ndarray
    vectors: np.ndarray
    method: str
    backend: str | None = None
    sigma: float | None = None
    iterations: int = 0


def _gershgorin(H):
    """An upper bound on the spectral radius of H: its largest absolute row sum."""
    return max(float(abs(H).sum(axis=1).max()) if H.nnz else 0.0, np.finfo(float).tiny)


def _seeded(n, m=None, seed=0):
    rng = np.random.default_rng(seed)
    return rng.standard_normal(n) if m is None else rng.standard_normal((n, m))


def _project(R, X):
    """``X - R R^T X`` (R orthonormal columns, possibly none)."""
    return X if R.shape[1] == 0 else X - R @ (R.T @ X)


def _factor(H, sigma, backend):
    """A solver of ``(H - sigma I) x = b``: returns (sigma, solve, backend name).

    With ``sigma`` None the shift is ``-s``, s the first of ``1e-8 g, 1e-6 g, ...`` (g the
    Gershgorin bound) for which ``H + s I`` has a Cholesky factor: then every eigenvalue
    exceeds ``sigma`` and those nearest it are the lowest. A given ``sigma`` inside the
    spectrum makes ``H - sigma I`` indefinite: it is factorised by SuperLU instead.
    """
    n = H.shape[0]
    name = linalg.direct_backend(backend, n)
    factor = linalg.make_factor(name)
    if sigma is not None:
        try:
            factor.factor(H, -sigma)
        except linalg.NotPositiveDefinite:
            lu = spla.splu((H - sigma * sp.identity(n, format="csr")).tocsc())
            return float(sigma), lu.solve, "superlu"
        return float(sigma), factor.solve, name
    g = _gershgorin(H)
    s = _SHIFT0 * g
    while True:
        try:
            factor.factor(H, s)
            return -s, factor.solve, name
        except linalg.NotPositiveDefinite:
            if s >= 2 * g:  # H + 2 g I is diagonally dominant: cannot fail
                raise
            s = min(s * _SHIFT_GROWTH, 2 * g)


def _deflated_inverse(solve, R):
    """``G_R = G - G R (R^T G R)^-1 R^T G`` as a LinearOperator, G applied by ``solve``."""
    n = R.shape[0]
    GR = np.reshape(solve(R), R.shape) if R.shape[1] else R
    S = R.T @ GR

    def apply(b):
        y = np.reshape(solve(b), np.shape(b))
        if R.shape[1] == 0:
            return y
        return y - GR @ np.linalg.solve(S, GR.T @ b)

    return spla.LinearOperator((n, n), matvec=apply, matmat=apply, dtype=float)


def _eigsh_nearest(H, k, sigma, op, R, ncv=None):
    """The k eigenpairs of the deflated problem nearest ``sigma``, ascending."""
    n = H.shape[0]
    ncv = min(n, ncv or max(2 * k + 1, k + 32))
    v0 = _project(R, _seeded(n))
    try:
        w, V = spla.eigsh(H, k=k, sigma=sigma, which="LM", OPinv=op, ncv=ncv, v0=v0,
                          maxiter=50 * n)
    except spla.ArpackNoConvergence:  # a wider Krylov space, once
        w, V = spla.eigsh(H, k=k, sigma=sigma, which="LM", OPinv=op, ncv=min(n, 2 * ncv),
                          v0=v0, maxiter=100 * n)
    order = np.argsort(w)
    return w[order], V[:, order]


def _ritz(H, R, W):
    """Rayleigh-Ritz of H on span(W) (projected off R): ascending (w, V)."""
    Q, _ = np.linalg.qr(_project(R, W))
    w, Y = np.linalg.eigh(Q.T @ (H @ Q))
    return w, Q @ Y


def _shift_invert(H, k, R, sigma, backend):
    """Deflated shift-invert Lanczos, then searches for the eigenpairs it missed.

    Lanczos finds one vector per eigenvalue in exact arithmetic and can miss copies of a
    repeated one (a cluster of floppy modes). Each check deflates the vectors found as well
    (``G_[R, V]``) and asks for the eigenpairs nearest ``sigma`` there: any that lies below the
    last one found was missed, and the pairs are recomputed by Rayleigh-Ritz.
    """
    sigma, solve, name = _factor(H, sigma, backend)
    n, r = R.shape
    w, V = _eigsh_nearest(H, k, sigma, _deflated_inverse(solve, R), R)
    g = _gershgorin(H)
    for _ in range(n):
        free = n - r - V.shape[1]
        if free <= _N_CHECK + 1 or sigma > w[0]:  # a sigma inside: "nearest", not "lowest"
            break
        RV = np.concatenate([R, V], axis=1)
        nu, U = _eigsh_nearest(H, _N_CHECK, sigma, _deflated_inverse(solve, RV), RV)
        residual = np.linalg.norm(H @ U - U * nu, axis=0)
        new = (nu < w[-1]) & (residual <= 1e-6 * g)
        if not new.any():
            break
        w, V = _ritz(H, R, np.concatenate([V, U[:, new]], axis=1))
        w, V = w[:k], V[:, :k]
    return ModalSolve(w, V, "shift-invert", name, float(sigma))


def _amg(H, R):
    """Smoothed-aggregation AMG of ``H + 1e-8 g I`` as a preconditioner."""
    import pyamg  # an optional speed-up of LOBPCG only

    n = H.shape[0]
    A = (H + _AMG_SHIFT * _gershgorin(H) * sp.identity(n, format="csr")).tocsr()
    B = np.ones((n, 1)) if R.shape[1] == 0 else np.concatenate([R, np.ones((n, 1))], axis=1)
    ml = pyamg.smoothed_aggregation_solver(A, B=np.linalg.qr(B)[0], max_coarse=500)
    return ml.aspreconditioner(cycle="V")


def _lobpcg(H, k, R, tol, maxiter, preconditioner):
    """LOBPCG in the complement of R, a block of k + min(k, 8) vectors for convergence."""
    n = H.shape[0]
    m = min(k + min(k, 8), n - R.shape[1])
    if preconditioner == "amg":
        M, name = _amg(H, R), "pyamg"
    elif preconditioner in (None, "none"):
        M, name = None, "none"
    else:
        M, name = preconditioner, "given"
    X = _project(R, _seeded(n, m))
    tol = 1e-9 * _gershgorin(H) if tol is None else tol
    Y = R if R.shape[1] else None
    w, V, hist = spla.lobpcg(H, X, M=M, Y=Y, tol=tol, maxiter=maxiter or 2000, largest=False,
                             retResidualNormsHistory=True)
    order = np.argsort(w)[:k]
    w, V = _ritz(H, R, V[:, order])  # clean round-off off R, re-orthonormalise
    return ModalSolve(w, V, "lobpcg", name, None, len(hist))


def _dense(H, k, R):
    """``eigh`` of H on an orthonormal basis of the complement of R."""
    Hd = H.toarray() if sp.issparse(H) else np.asarray(H, dtype=float)
    n, r = R.shape
    Q = la.qr(R, mode="full")[0][:, r:] if r else np.eye(n)
    w, Y = la.eigh(Q.T @ Hd @ Q, subset_by_index=[0, k - 1])
    return ModalSolve(w, Q @ Y, "dense")


def deflated_lowest(H, k, R=None, *, method="auto", sigma=None, backend=None, tol=None,
                    maxiter=None, preconditioner="amg"):
    """The k lowest eigenpairs of a symmetric matrix orthogonal to a deflation basis R.

    Parameters
    ----------
    H : scipy.sparse matrix or ndarray, shape (n, n)
        Symmetric (need not be definite).
    k : int
        Number of eigenpairs, ``1 <= k <= n - r``.
    R : ndarray, shape (n, r), optional
        Orthonormal columns to project out (none by default): the eigenpairs are those of
        ``P H P`` on ``range(P)``, ``P = I - R R^T``, and the vectors are orthogonal to R.
    method : {"auto", "shift-invert", "lobpcg", "dense"}
        ``"auto"``: dense when ``n - r < k + 2`` (too few for Lanczos), LOBPCG above
        :data:`ITERATIVE_ABOVE` unknowns, shift-invert otherwise.
    sigma : float, optional
        Shift-invert only: the shift. Default: just below the spectrum (the lowest
        eigenpairs). A sigma inside the spectrum returns the k eigenpairs nearest it.
    backend : {"cholmod", "scipy"}, optional
        Shift-invert only: the factorisation (default CHOLMOD when installed).
    tol : float, optional
        LOBPCG only: residual norm to stop at (default ``1e-9`` times the Gershgorin bound).
    maxiter : int, optional
        LOBPCG only: iteration cap (default 2000).
    preconditioner : {"amg", "none"} or LinearOperator
        LOBPCG only: smoothed-aggregation AMG of ``H + 1e-8 g I`` (pyamg), none, or an
        approximate inverse of H given by the caller (a lagged factor, say).

    Returns
    -------
    ModalSolve
        ``eigenvalues`` (k,), ``vectors`` (n, k), ``method``, ``backend``, ``sigma``,
        ``iterations``.

    Examples
    --------
    >>> H = sp.diags([0.0, 3.0, 1.0, 0.0, 2.0, 5.0, 4.0]).tocsr()
    >>> R = np.eye(7)[:, [0]]  # deflate the first coordinate
    >>> r = deflated_lowest(H, 3, R, method="shift-invert", backend="scipy")
    >>> (np.round(r.eigenvalues, 12) + 0.0).tolist(), bool(np.allclose(r.vectors[0], 0))
    ([0.0, 1.0, 2.0], True)
    """
    n = H.shape[0]
    R = np.zeros((n, 0)) if R is None else np.asarray(R, dtype=float).reshape(n, -1)
    r = R.shape[1]
    if method not in MODAL_METHODS:
        raise ValueError(f"method must be one of {MODAL_METHODS}, got {method!r}")
    if not 1 <= k <= n - r:
        raise ValueError(f"k must lie in [1, {n - r}] ({n} unknowns, {r} deflated), got {k!r}")
    if method == "auto":
        method = ("dense" if n - r < k + 2 else "lobpcg" if n > ITERATIVE_ABOVE
                  else "shift-invert")
    if method == "dense":
        return _dense(H, k, R)
    if n - r < k + 2:
        raise ValueError(f"method {method!r} needs k <= n - r - 2 = {n - r - 2}; use "
                         "method='dense' for so small a problem")
    H = sp.csr_matrix(H)
    if method == "lobpcg":
        return _lobpcg(H, k, R, tol, maxiter, preconditioner)
    return _shift_invert(H, k, R, sigma, backend)
