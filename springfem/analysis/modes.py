"""Floppy modes: the lowest Hessian eigenpairs, rigid motions, floppiness and self-stress.

As in docs/model.md: at a minimum x, the floppy modes are the zero modes of the Hessian H
other than the six rigid motions. This module computes

- :func:`rigid_modes`: the six rigid motions, orthonormal, built analytically;
- :func:`lowest_modes` and :func:`largest_eigenvalue` (from :mod:`springfem.solvers.spectrum`,
  re-exported here): the lowest eigenpairs of a symmetric sparse matrix, by dense
  ``scipy.linalg.eigh`` for small matrices and by sparse shift-invert Lanczos for large ones;
- :func:`floppy_modes`: counts of zero, rigid and floppy modes, the floppy subspace and
  the floppiness ``F_i`` of every coordinate in both readings: the norm of the projection
  of the unit vector ``e_i`` onto the floppy subspace (rigid motions removed), and onto the
  whole null space (rigid motions included), both in [0, 1];
- :func:`floppiness_by_class`: mean floppiness per node class (acute corners, obtuse
  corners, other boundary nodes, interior; :mod:`springfem.analysis.perimeter`) and every corner
  alone;
- :func:`eigenmodes` (from :mod:`springfem.analysis.eigenmodes`, re-exported here): the k
  lowest modes of a state, free or constrained, with the rigid motions projected out or
  kept, optional node masses, eigenvalues, frequencies, counts and gap;
- :func:`compatibility_matrix` and :func:`self_stress_count`: the rigidity matrix of the
  springs and its number of states of self-stress, for the Maxwell-Calladine count
  ``n_floppy = 3N - S - 6 + n_self_stress`` (springs only, a generic non-planar sheet at
  zero energy).

Coordinates are ordered node by node: unknown ``3 i + c`` is coordinate ``c`` (x, y, z) of
node ``i``, as in :meth:`springfem.Model.hessian`. Eigenvalues of the Hessian are in units of
k (energy per length squared).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from springfem.analysis.eigenmodes import ModesResult, eigenmodes, node_masses
from springfem.analysis.perimeter import NODE_CLASSES, node_classes
from springfem.progress import stage
from springfem.solvers.linalg import rigid_modes
from springfem.solvers.spectrum import DENSE_MAX, largest_eigenvalue, lowest_modes

__all__ = ["rigid_modes", "lowest_modes", "largest_eigenvalue", "FloppyResult",
           "floppy_modes", "floppiness_by_class", "compatibility_matrix", "self_stress_count",
           "DENSE_MAX", "RIGID_READINGS", "eigenmodes", "ModesResult", "node_masses"]

#: Readings of the floppiness: onto the floppy subspace (rigid motions removed) or onto the
#: whole null space (rigid motions included).
RIGID_READINGS = ("remove", "include")

#: A rigid motion counts as lying in the zero-mode space when the norm of its projection
#: onto that space exceeds this (it is 1 - O(round-off) at a free minimum).
_RIGID_IN = 0.9



# --------------------------------------------------------------------------------------
# rigid motions
# --------------------------------------------------------------------------------------


# --------------------------------------------------------------------------------------
# floppy modes
# --------------------------------------------------------------------------------------


@dataclass
class FloppyResult:
    """Zero, rigid and floppy modes of a Hessian (plain data: counts and arrays).

    Attributes
    ----------
    n_zero : int
        Eigenvalues with ``|lambda| <= threshold``.
    n_negative : int
        Eigenvalues ``< -threshold`` (0 at a minimum; a saddle has some).
    n_rigid : int
        Rigid motions lying in the zero-mode space (6 for a free sheet at a minimum; fewer
        when external potentials pin it).
    n_floppy : int
        ``n_zero - n_rigid``.
    threshold : float
        ``rel_tol * lambda_max`` (units of k).
    lambda_max : float
        Largest eigenvalue of the Hessian.
    gap : float or None
        Ratio ``lambda_first / max(|lambda_zero|, eps lambda_max)`` of the first eigenvalue
        above the threshold to the largest magnitude among the zero eigenvalues (floored at
        round-off, ``eps lambda_max``): how many times larger the first non-zero eigenvalue
        is than the last zero one. A clean count has ``gap`` >> 1 (often 1e10 and more);
        ``gap`` near 1 means the threshold cuts through a continuous spectrum. None when
        every eigenvalue is zero.
    eigenvalues : ndarray, shape (n_negative + n_zero + n_above,)
        The lowest eigenvalues of the Hessian, ascending: the negative ones, the zero ones and
        the next ``n_above`` ones.
    modes : ndarray, shape (3N, n_floppy)
        Orthonormal basis of the floppy subspace: the zero-mode space with the rigid
        motions projected out (any basis of it; within it all eigenvalues are ~0).
    floppiness : ndarray, shape (N, 3)
        ``F_i`` = norm of the projection of the unit displacement ``e_i`` (coordinate c of
        node j, ``i = 3 j + c``) onto the floppy subspace, in [0, 1] (rigid motions removed).
    floppiness_null : ndarray, shape (N, 3)
        The same onto the whole zero-mode space (rigid motions included), in [0, 1]. The
        floppy subspace lies in it, so ``floppiness_null >= floppiness`` coordinate by
        coordinate: ``floppiness_null**2 = floppiness**2 + |P_rigid e_i|**2``, P_rigid the
        projector onto the ``n_rigid`` directions of the zero-mode space split off as rigid
        motions (at a free minimum: the six rigid motions themselves).
    method : str
        ``"dense"`` or ``"sparse"``: how the eigenpairs were computed.
    """

    n_zero: int
    n_negative: int
    n_rigid: int
    n_floppy: int
    threshold: float
    lambda_max: float
    gap: float | None
    eigenvalues: np.ndarray
    modes: np.ndarray
    floppiness: np.ndarray
    floppiness_null: np.ndarray
    method: str

    def __repr__(self):
        gap = "none" if self.gap is None else f"{self.gap:.3g}"
        return (f"FloppyResult({self.n_zero} zero modes ({self.n_rigid} rigid, "
                f"{self.n_floppy} floppy), {self.n_negative} negative; gap {gap}, threshold "
                f"{self.threshold:.3g} k, lambda_max {self.lambda_max:.3g} k; modes "
                f"{self.modes.shape}, floppiness {self.floppiness.shape}; {self.method})")

    def reading(self, rigid="remove"):
        """The floppiness of one reading.

        Parameters
        ----------
        rigid : {"remove", "include"}
            ``"remove"``: onto the floppy subspace (``floppiness``); ``"include"``: onto the
            whole null space (``floppiness_null``).

        Returns
        -------
        ndarray, shape (N, 3)
        """
        if rigid not in RIGID_READINGS:
            raise ValueError(f"rigid must be one of {RIGID_READINGS}, got {rigid!r}")
        return self.floppiness if rigid == "remove" else self.floppiness_null


def _split_rigid(Z, R):
    """Split span(Z) into rigid motions and their complement; return (n_rigid, floppy basis).

    With ``Z^T R = U diag(sigma) W^T`` (Z and R orthonormal), the columns ``Z U`` are an
    orthonormal basis of span(Z) whose first ones are the rigid motions inside it
    (``sigma`` ~ 1) and whose others are orthogonal to every rigid motion.
    """
    if Z.shape[1] == 0:
        return 0, Z
    U, sigma, _ = np.linalg.svd(Z.T @ R, full_matrices=True)
    n_rigid = int(np.sum(sigma > _RIGID_IN))
    return n_rigid, Z @ U[:, n_rigid:]


def _gap(w, zero, lam_max):
    """First eigenvalue above the zero ones over the largest zero one (floored)."""
    if zero.stop >= len(w):
        return None
    floor = np.finfo(float).eps * lam_max
    last = max(float(np.max(np.abs(w[zero]))) if zero.stop > zero.start else 0.0, floor)
    return float(w[zero.stop] / last)


def floppy_modes(model, x, *, rel_tol=1e-8, n_above=1, dense_max=DENSE_MAX, backend=None,
                 progress=None):
    """Zero, rigid and floppy modes of the Hessian at x, and the floppiness of every coordinate.

    Parameters
    ----------
    model : springfem.Model
        Its Hessian at ``x`` is analysed (every term of the model: bars, hinges, loads).
    x : array_like, shape (N, 3) or (3N,)
        A minimum of the energy (elsewhere the counts still follow the definitions, but a
        gradient makes the rotations non-zero modes).
    rel_tol : float
        An eigenvalue is zero when ``|lambda| <= rel_tol * lambda_max``.
    n_above : int
        Eigenvalues above the threshold to report in ``eigenvalues`` (at least 1, for the gap).
    dense_max : int
        Dense ``eigh`` for ``3N <= dense_max``, sparse shift-invert above
        (see :func:`lowest_modes`).
    backend : {"cholmod", "scipy"}, optional
        Factorisation of the sparse path.
    progress : None, bool or file-like
        Show the stage ``floppy modes`` with its two phases (largest eigenvalue, zero
        modes) as each starts (:mod:`springfem.progress`). None (default): as the code
        around it, off unless turned on; True: on ``sys.stderr``; a stream: there.

    Returns
    -------
    FloppyResult
        ``n_zero``, ``n_negative``, ``n_rigid``, ``n_floppy``, ``threshold``,
        ``lambda_max``, ``gap``, ``eigenvalues``, ``modes`` (3N, n_floppy),
        ``floppiness`` and ``floppiness_null`` (N, 3), ``method``.

    Examples
    --------
    A free flat equilateral sheet: all N out-of-plane displacements and the 3 in-plane
    rigid motions are zero modes, 6 of which are rigid.

    >>> import springfem
    >>> lat = springfem.lattices.equilateral(4, 4)
    >>> r = floppy_modes(springfem.Model(lat), lat.points)
    >>> r.n_zero, r.n_rigid, r.n_floppy
    (19, 6, 13)
    >>> bool(np.all(r.floppiness[:, :2] < 1e-6))  # in plane the sheet is rigid
    True
    >>> bool(np.all(r.floppiness_null[:, 2] > 0.999))  # every z displacement is a zero mode
    True
    """
    if not (np.isfinite(rel_tol) and 0 < rel_tol < 1):
        raise ValueError(f"rel_tol must lie in (0, 1), got {rel_tol!r}")
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    with stage("floppy modes", total=2, progress=progress, unit="phase") as shown:
        shown.phase("largest eigenvalue")
        H = model.hessian(x)
        n = H.shape[0]
        lam_max = largest_eigenvalue(H)
        threshold = rel_tol * max(lam_max, 0.0)
        shown.update()
        shown.phase(f"zero modes of {n} unknowns ({'dense' if n <= dense_max else 'sparse'})")
        w, V = lowest_modes(H, tol=threshold, n_above=max(int(n_above), 1),
                            dense_max=dense_max, backend=backend)
        shown.update()
    zero = slice(int(np.searchsorted(w, -threshold, side="left")),
                 int(np.searchsorted(w, threshold, side="right")))
    n_zero = zero.stop - zero.start
    Z = V[:, zero]
    n_rigid, Q = _split_rigid(Z, rigid_modes(x))
    F = np.sqrt(np.sum(Q * Q, axis=1)).reshape(-1, 3)
    F_null = np.sqrt(np.sum(Z * Z, axis=1)).reshape(-1, 3)
    return FloppyResult(n_zero=n_zero, n_negative=zero.start, n_rigid=n_rigid,
                        n_floppy=n_zero - n_rigid, threshold=float(threshold),
                        lambda_max=lam_max, gap=_gap(w, zero, lam_max), eigenvalues=w, modes=Q,
                        floppiness=np.minimum(F, 1.0), floppiness_null=np.minimum(F_null, 1.0),
                        method="dense" if n <= dense_max else "sparse")


def floppiness_by_class(F, lattice, x=None):
    """Mean floppiness per node class, and every corner alone.

    Parameters
    ----------
    F : array_like, shape (N, 3)
        Floppiness of each coordinate (either reading of :func:`floppy_modes`).
    lattice : springfem.lattices.Lattice
        Its classes come from :func:`springfem.analysis.perimeter.node_classes` (reference
        geometry).
    x : array_like, shape (N, 3), optional
        Positions that define the classes (default the reference ``lattice.points``).

    Returns
    -------
    dict
        ``classes``: class name (:data:`springfem.analysis.perimeter.NODE_CLASSES`) -> ``{"nodes":
        count, "F": [mean F_x, mean F_y, mean F_z] or None when the class is empty}``; ``corners``:
        one ``{"node", "class", "col", "row", "F": [F_x, F_y, F_z]}`` per corner (``col`` / ``row``
        None without builder point data).

    Examples
    --------
    >>> import springfem
    >>> lat = springfem.lattices.equilateral(4, 4)
    >>> s = floppiness_by_class(np.ones((16, 3)), lat)
    >>> {k: v["nodes"] for k, v in s["classes"].items()}
    {'acute_corner': 2, 'obtuse_corner': 2, 'boundary': 8, 'interior': 4}
    >>> [(c["node"], c["class"]) for c in s["corners"]][:2]
    [(0, 'acute_corner'), (3, 'obtuse_corner')]
    """
    F = np.asarray(F, dtype=float).reshape(-1, 3)
    cls = node_classes(lattice, x)
    classes = {}
    for k, name in enumerate(NODE_CLASSES):
        members = cls == k
        mean = F[members].mean(axis=0).tolist() if members.any() else None
        classes[name] = {"nodes": int(members.sum()), "F": mean}
    pd = lattice.point_data
    corners = [{"node": int(i), "class": NODE_CLASSES[cls[i]],
                "col": int(pd["col"][i]) if "col" in pd else None,
                "row": int(pd["row"][i]) if "row" in pd else None, "F": F[i].tolist()}
               for i in np.flatnonzero(cls <= 1)]
    return {"classes": classes, "corners": corners}


# --------------------------------------------------------------------------------------
# states of self-stress
# --------------------------------------------------------------------------------------


def compatibility_matrix(lattice, x):
    """The compatibility (rigidity) matrix of the springs at x.

    Parameters
    ----------
    lattice : springfem.lattices.Lattice
        Its springs ``(a, b)`` (mesh edges and extra springs alike).
    x : array_like, shape (N, 3) or (3N,)
        Node positions.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (S, 3N)
        Row s maps displacements to the first-order extension of spring s = (a, b):
        ``u_ab . (dx_a - dx_b)`` with ``u_ab = (x_a - x_b) / |x_a - x_b|``. Dimensionless.
        At zero energy the bar Hessian is ``C^T diag(k) C``.

    Examples
    --------
    >>> import springfem
    >>> lat = springfem.lattices.equilateral(2, 2)
    >>> compatibility_matrix(lat, lat.points).shape
    (5, 12)
    """
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    a, b = lattice.springs[:, 0], lattice.springs[:, 1]
    d = x[a] - x[b]
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    n_s = len(a)
    rows = np.repeat(np.arange(n_s), 6)
    cols = (3 * np.stack([a, b], axis=1)[:, :, None] + np.arange(3)).reshape(-1)
    vals = np.concatenate([u, -u], axis=1).reshape(-1)
    return sp.csr_matrix((vals, (rows, cols)), shape=(n_s, 3 * len(x)))


def self_stress_count(lattice, x, *, rel_tol=1e-8, dense_max=DENSE_MAX, backend=None):
    """Number of states of self-stress of the springs at x: ``S - rank(C)``.

    Parameters
    ----------
    lattice : springfem.lattices.Lattice
    x : array_like, shape (N, 3) or (3N,)
    rel_tol : float
        A singular value sigma of C counts as zero when ``sigma^2 <= rel_tol sigma_max^2``
        (the same relative threshold as :func:`floppy_modes` applies to the eigenvalues of
        ``H = C^T diag(k) C``).
    dense_max : int
        Dense SVD of C when ``max(S, 3N) <= dense_max``; otherwise the zero eigenvalues of
        the smaller Gram matrix (``C C^T``, S x S, or ``C^T C``, 3N x 3N) are counted with
        :func:`lowest_modes` (sparse shift-invert).
    backend : {"cholmod", "scipy"}, optional
        Factorisation of the sparse path.

    Returns
    -------
    int
        States of self-stress: tensions ``t`` (S,) with ``C^T t = 0``.

    Notes
    -----
    Maxwell-Calladine: ``dim null(C) = 3N - rank(C) = 3N - S + n_self_stress``, and null(C)
    holds the six rigid motions, so ``n_floppy = 3N - S - 6 + n_self_stress`` for the
    springs at any state where they carry no stress (the bar Hessian is then
    ``C^T diag(k) C``, whose null space is null(C)). A generic non-planar sheet has no
    self-stress, hence ``3N - S - 6`` floppy modes; a flat sheet is not generic: its
    ``S - (2N - 3)`` in-plane self-stresses go with its N - 3 first-order out-of-plane
    floppy modes. Under stress (a frustrated sheet that cannot relax to zero energy) the
    stress term of the Hessian can stiffen mechanisms and the count no longer holds.

    Examples
    --------
    >>> import springfem
    >>> lat = springfem.lattices.equilateral(4, 4)
    >>> self_stress_count(lat, lat.points)  # flat: S - (2N - 3) in-plane self-stresses
    4
    """
    C = compatibility_matrix(lattice, x)
    n_s, n = C.shape
    if max(n_s, n) <= dense_max:
        sigma = np.linalg.svd(C.toarray(), compute_uv=False)
        rank = int(np.sum(sigma**2 > rel_tol * sigma[0] ** 2)) if len(sigma) else 0
        return n_s - rank
    G = (C @ C.T if n_s <= n else C.T @ C).tocsr()
    tol = rel_tol * largest_eigenvalue(G)
    w, _ = lowest_modes(G, tol=tol, dense_max=dense_max, backend=backend)
    n_null = int(np.sum(w <= tol))
    return n_null if n_s <= n else n_s - (n - n_null)
