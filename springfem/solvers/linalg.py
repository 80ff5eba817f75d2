"""Sparse symmetric factorisations behind the Newton and flow solvers.

Every backend factorises ``A + shift I`` for a symmetric CSR matrix ``A`` whose pattern is
fixed, reports an indefinite matrix by raising :class:`NotPositiveDefinite`, and solves with
the factor. The symbolic analysis (fill-reducing ordering) is done once per pattern.

- ``cholmod``: CHOLMOD through scikit-sparse, forced into supernodal mode. Only the
  supernodal factorisation reports a non-positive pivot; CHOLMOD's simplicial LDL^T silently
  accepts negative pivots, so it is never used here.
- without scikit-sparse (or with the environment variable ``SPRINGFEM_NO_CHOLMOD`` set) the
  default backend falls back to ``scipy`` (up to 2e5 unknowns) or ``krylov``, with one
  warning.
- ``scipy``: dense Cholesky (LAPACK) for small matrices, SuperLU with diagonal pivoting in
  symmetric mode otherwise (positive definite iff no off-diagonal pivot was taken and every
  pivot is positive).
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["ORDERINGS", "rigid_modes", "node_blocksize", "block_diagonal", "min_block_eigenvalue",
           "NotPositiveDefinite", "CholmodFactor", "ScipyFactor", "have_cholmod",
           "default_backend", "direct_backend", "make_factor", "BACKENDS"]

BACKENDS = ("cholmod", "krylov", "scipy")

_cholmod = None
if not os.environ.get("SPRINGFEM_NO_CHOLMOD"):  # set it to test the fallback path
    try:  # pragma: no cover - depends on the machine
        from sksparse import cholmod as _cholmod
    except ImportError:  # pragma: no cover
        _cholmod = None

_warned = False


def rigid_modes(x):
    """The rigid motions of a set of nodes, orthonormal, built analytically.

    Parameters
    ----------
    x : array_like, shape (N, 3) or (3N,)
        Node positions (units of length).

    Returns
    -------
    ndarray, shape (3N, 6)
        Orthonormal columns: translations along x, y and z, then infinitesimal rotations
        about the principal axes of inertia through the centroid, in ascending order of the
        principal moment. Rotations about principal axes are mutually orthogonal (their
        inner product is the inertia tensor), so dividing each by the square root of its
        moment makes the set orthonormal without any numerical orthogonalisation. A rotation
        with a vanishing moment (collinear nodes: the rotation about their line) is not a
        motion and is left out, so the result then has fewer than six columns.

    Examples
    --------
    >>> x = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float)
    >>> R = rigid_modes(x)
    >>> R.shape, bool(np.allclose(R.T @ R, np.eye(6)))
    ((9, 6), True)
    >>> rigid_modes([[0, 0, 0], [1, 0, 0], [2, 0, 0]]).shape  # collinear: 5 motions
    (9, 5)
    """
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    n = len(x)
    c = x - x.mean(axis=0)
    inertia = np.sum(c * c) * np.eye(3) - c.T @ c  # sum_i |c_i|^2 I - c_i c_i^T
    moments, axes = np.linalg.eigh(inertia)
    keep = moments > 1e-12 * max(moments[-1], np.finfo(float).tiny)
    trans = np.zeros((n, 3, 3))
    trans[:, [0, 1, 2], [0, 1, 2]] = 1.0 / np.sqrt(n)
    # rotation about unit axis w: displacement w x c_i, squared norm summed = w^T inertia w
    rot = np.cross(axes.T[keep][None, :, :], c[:, None, :]) / np.sqrt(moments[keep])[:, None]
    return np.concatenate([trans, np.swapaxes(rot, 1, 2)], axis=2).reshape(3 * n, -1)


class NotPositiveDefinite(np.linalg.LinAlgError):
    """The shifted matrix is not positive definite."""


def have_cholmod():
    """Whether scikit-sparse's CHOLMOD is importable."""
    return _cholmod is not None


def default_backend(n=None):
    """The backend used when none is asked for: ``cholmod`` if available, else a fallback.

    Without CHOLMOD, problems of up to 2e5 unknowns use ``scipy`` and larger ones
    ``krylov``; one warning says so the first time.
    """
    global _warned
    if have_cholmod():
        return "cholmod"
    if not _warned:
        warnings.warn("scikit-sparse (CHOLMOD) is not available (not installed, or "
                      "SPRINGFEM_NO_CHOLMOD is set): springfem falls back to scipy "
                      "factorisations (small problems) and AMG-preconditioned Krylov (large "
                      "ones), which are slower", RuntimeWarning, stacklevel=3)
        _warned = True
    return "scipy" if n is None or n <= 200_000 else "krylov"


def direct_backend(backend=None, n=None):
    """A direct factorisation backend name: the default (``cholmod`` or its ``scipy``
    fallback) when None, ``krylov`` mapped to ``scipy``; ValueError for unknown names."""
    backend = default_backend(n) if backend is None else backend
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    return "scipy" if backend == "krylov" else backend


def _as_csc(A):
    """The CSC view of a symmetric CSR matrix (same arrays, no copy)."""
    A = A.tocsr() if not sp.isspmatrix_csr(A) else A
    return sp.csc_matrix((A.data, A.indices, A.indptr), shape=A.shape, copy=False)


#: CHOLMOD's fill-reducing orderings (``ordering`` of :class:`CholmodFactor`).
ORDERINGS = ("default", "amd", "metis", "nesdis", "colamd", "natural", "best")


class CholmodFactor:
    """Supernodal CHOLMOD Cholesky with the symbolic analysis reused across calls.

    Parameters
    ----------
    ordering : str
        CHOLMOD ordering method: ``"default"``, ``"amd"``, ``"metis"``, ``"nesdis"``,
        ``"natural"``, ...
    """

    name = "cholmod"

    def __init__(self, ordering="default"):
        if _cholmod is None:
            raise ImportError("scikit-sparse (CHOLMOD) is not installed")
        self.ordering = ordering
        self._factor = None
        self._pattern = None
        self.nfactor = 0
        self.nanalyze = 0
        self.nsolve = 0

    def factor(self, A, shift=0.0):
        """Factorise ``A + shift I``; raise NotPositiveDefinite if it is not SPD."""
        C = _as_csc(A)
        if self._factor is None or self._pattern is None or not self._same_pattern(C):
            self._factor = _cholmod.analyze(C, mode="supernodal", ordering_method=self.ordering)
            self._pattern = (C.indptr.copy(), C.indices.copy())
            self.nanalyze += 1
        self.nfactor += 1
        try:
            self._factor.cholesky_inplace(C, beta=float(shift))
        except _cholmod.CholmodNotPositiveDefiniteError as err:
            raise NotPositiveDefinite(str(err)) from None

    def _same_pattern(self, C):
        ip, ix = self._pattern
        return (len(ip) == len(C.indptr) and len(ix) == len(C.indices)
                and np.array_equal(ip, C.indptr) and np.array_equal(ix, C.indices))

    def solve(self, b):
        """Solve ``(A + shift I) x = b`` with the current factor."""
        self.nsolve += 1
        return self._factor.solve_A(b)

    def nnz_factor(self):
        """Entries of the Cholesky factor L."""
        return self._factor.L().nnz


class ScipyFactor:
    """Scipy factorisation: dense Cholesky up to ``dense_max`` unknowns, SuperLU above."""

    name = "scipy"

    def __init__(self, dense_max=1500):
        self.dense_max = dense_max
        self.nfactor = 0
        self.nanalyze = 0
        self.nsolve = 0
        self._solve = None

    def factor(self, A, shift=0.0):
        """Factorise ``A + shift I``; raise NotPositiveDefinite if it is not SPD."""
        n = A.shape[0]
        self.nfactor += 1
        if n <= self.dense_max:
            M = A.toarray()
            M[np.diag_indices(n)] += shift
            try:
                c = la.cho_factor(M, lower=True, check_finite=False)
            except la.LinAlgError as err:
                raise NotPositiveDefinite(str(err)) from None
            self._solve = lambda b: la.cho_solve(c, b, check_finite=False)
            return
        M = (A + shift * sp.identity(n, format="csr")).tocsc()
        try:
            lu = spla.splu(M, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                           options={"SymmetricMode": True})
        except RuntimeError as err:  # exactly singular
            raise NotPositiveDefinite(str(err)) from None
        if not np.array_equal(lu.perm_r, lu.perm_c) or np.any(lu.U.diagonal() <= 0):
            raise NotPositiveDefinite("SuperLU found a non-positive pivot")
        self._solve = lu.solve

    def solve(self, b):
        """Solve with the current factor."""
        self.nsolve += 1
        return self._solve(b)


def make_factor(backend, **options):
    """A factor object for a direct backend name (``cholmod`` or ``scipy``)."""
    if backend == "cholmod":
        return CholmodFactor(**options)
    if backend == "scipy":
        return ScipyFactor(**options)
    raise ValueError(f"no direct factorisation for backend {backend!r}")


# --------------------------------------------------------------------------------------
# 3 x 3 node blocks of a sparse matrix
# --------------------------------------------------------------------------------------


def node_blocksize(n):
    """3 (node blocks) when n is a multiple of 3, else 1."""
    return 3 if n % 3 == 0 and n > 0 else 1


def block_diagonal(A, bs):
    """Diagonal blocks (n / bs, bs, bs) of a sparse matrix (zero where not stored).

    Examples
    --------
    >>> block_diagonal(sp.diags([1.0, 2.0, 3.0, 4.0]), 2)[1]
    array([[3., 0.],
           [0., 4.]])
    """
    m = A.shape[0] // bs
    D = np.empty((m, bs, bs))
    idx = bs * np.arange(m)
    diagonals = {k: A.diagonal(k) for k in range(1 - bs, bs)}
    for a in range(bs):
        for b in range(bs):  # entry (bs i + a, bs i + b) is on diagonal b - a
            D[:, a, b] = diagonals[b - a][idx + min(a, b)]
    return D


def min_block_eigenvalue(D):
    """Smallest eigenvalue over a stack of symmetric diagonal blocks (m, b, b)."""
    if D.shape[0] == 0:
        return np.inf
    return float(np.min(np.linalg.eigvalsh(D)))
