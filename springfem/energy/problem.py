"""The reduced problem the solvers minimise: a model restricted by its constraints.

The positions are written ``x = x_base + T u`` with ``T`` a sparse (3N, n) matrix with
orthonormal columns (one 3 x d block per node, d = 3, 2, 1 or 0), so the constraints hold to
round-off, the reduced gradient is ``T^T g`` and the reduced Hessian ``T^T H T``. When every
constrained node is fully held, ``T`` is a selection of coordinates and the reduced Hessian is
read from the full one's data through a cached index map.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from springfem.energy.constraints import Constraints

__all__ = ["Problem"]


def _complement_basis(normal):
    """Two unit vectors orthogonal to ``normal`` and to each other, shape (3, 2)."""
    q, _ = np.linalg.qr(np.column_stack([normal, np.eye(3)]))
    return q[:, 1:3]


class Problem:
    """A model restricted by constraints: what the solvers minimise.

    Parameters
    ----------
    model : springfem.Model
    x0 : array_like, shape (N, 3) or (3N,)
        Start positions; constrained nodes keep theirs (or take their prescribed ones).
    constraints : Constraints, optional

    Attributes
    ----------
    n : int
        Number of unknowns.
    x_base : ndarray, shape (N, 3)
        Positions at ``u = 0``.
    """

    def __init__(self, model, x0, constraints=None):
        self.model = model
        N = model.n_nodes
        self.x_base = model._x(x0).copy()
        self.constraints = constraints or Constraints()
        c = self.constraints
        bad = [i for i in c.nodes if not 0 <= i < N]
        if bad:
            raise ValueError(f"constrained nodes {bad[:10]} out of range [0, {N})")
        for i, p in c.prescribed.items():
            self.x_base[i] = p
        self._T = None
        self._free = None
        self._gradient_at = None  # (u, full gradient) of the last evaluation with one
        if c.empty:
            self.n = 3 * N
        elif c.selection_only:
            held = np.zeros((N, 3), dtype=bool)
            held[c.fixed + list(c.prescribed)] = True
            self._free = np.flatnonzero(~held.ravel())
            self.n = len(self._free)
            self._hmap = self._selection_map()
        else:
            self._T = self._basis()
            self.n = self._T.shape[1]
        self.scale = float(np.median(model.lattice.rest_length)) if model.lattice.n_springs else 1.0

    def _basis(self):
        N = self.model.n_nodes
        c = self.constraints
        local = {i: v[:, None] for i, v in c.lines.items()}
        local.update({i: _complement_basis(v) for i, v in c.planes.items()})
        ncols = np.full(N, 3)
        ncols[c.fixed + list(c.prescribed)] = 0
        for i, b in local.items():
            ncols[i] = b.shape[1]
        start = np.concatenate([[0], np.cumsum(ncols)[:-1]])
        free = np.flatnonzero(ncols == 3)
        rows = [(3 * free[:, None] + np.arange(3)).ravel()]
        cols = [(start[free][:, None] + np.arange(3)).ravel()]
        vals = [np.ones(3 * len(free))]
        for i, b in local.items():  # constrained nodes only
            r, k = np.indices(b.shape)
            rows.append(3 * i + r.ravel())
            cols.append(start[i] + k.ravel())
            vals.append(b.ravel())
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(3 * N, int(ncols.sum())))

    def _selection_map(self):
        """Positions in the full Hessian's data of the reduced Hessian's entries."""
        a = self.model.assembler
        self._hmap_for = a
        probe = sp.csr_matrix((np.arange(1, a.nnz + 1, dtype=float), a.indices, a.indptr),
                              shape=a.shape)
        sub = probe[self._free][:, self._free].tocsr()
        sub.sort_indices()
        self._sub_indices, self._sub_indptr = sub.indices, sub.indptr
        return sub.data.astype(np.int64) - 1

    def full(self, u):
        """Positions (N, 3) of all nodes for unknowns ``u`` (n,)."""
        u = np.asarray(u, dtype=float)
        if self._free is None and self._T is None:
            return self.x_base + u.reshape(-1, 3)
        x = self.x_base.copy().ravel()
        if self._free is not None:
            x[self._free] += u
        else:
            x += self._T @ u
        return x.reshape(-1, 3)

    @property
    def free_dofs(self):
        """Coordinates ``3 i + c`` that are unknowns when constraints only hold whole nodes
        (None when nothing is constrained, or lines / planes mix coordinates)."""
        return self._free

    def basis(self):
        """The matrix T of ``x = x_base + T u``: sparse CSR (3N, n), orthonormal columns.

        A coordinate selection when constraints only hold whole nodes, the identity when
        nothing is constrained; a full-length vector ``v`` (3N,) of an allowed motion is
        ``T (T^T v)``.
        """
        if self._T is not None:
            return self._T
        N3 = 3 * self.model.n_nodes
        if self._free is None:
            return sp.identity(N3, format="csr")
        return sp.csr_matrix((np.ones(self.n), (self._free, np.arange(self.n))),
                             shape=(N3, self.n))

    def reduce(self, v):
        """Reduced form ``T^T v`` (n,) of a full-length vector v (3N,), e.g. a force."""
        v = np.asarray(v, dtype=float).ravel()
        if self._free is not None:
            return v[self._free]
        return self._T.T @ v if self._T is not None else v.copy()

    def full_gradient(self, u):
        """Gradient dE/dx (N, 3) over all node coordinates at unknowns ``u`` (units of k a).

        Held coordinates included (there it is the force the constraint takes up). The one
        of the last evaluation when that was at ``u``, else computed.
        """
        last = self._gradient_at
        if last is not None and np.array_equal(last[0], u):
            g = last[1]
        else:
            g = self.model.evaluate(self.full(u), 1)[1]
        return np.array(g, dtype=float).reshape(-1, 3)

    def evaluate(self, u, order=2):
        """Energy, reduced gradient (n,) and reduced Hessian (CSR n x n) at unknowns ``u``."""
        E, g, H = self.model.evaluate(self.full(u), order)
        if g is not None:
            self._gradient_at = (np.array(u, dtype=float), g)
            g = self.reduce(g)
        return E, g, self._reduce_matrix(H)

    def projected_hessian(self, u, which="all"):
        """The reduced ``T^T P T`` of the model's projected Hessian ``P`` at unknowns ``u``
        (:meth:`springfem.Model.projected_hessian`, with its ``which``): CSR (n, n)."""
        return self._reduce_matrix(self.model.projected_hessian(self.full(u), which))

    def _reduce_matrix(self, H):
        """``T^T H T`` of a matrix on the model's Hessian pattern (None stays None)."""
        if H is None:
            return None
        if self._free is not None:
            if self._hmap_for is not self.model.assembler:  # the pattern grew (contact)
                self._hmap = self._selection_map()
            return sp.csr_matrix((H.data[self._hmap], self._sub_indices, self._sub_indptr),
                                 shape=(self.n, self.n))
        if self._T is not None:
            H = (self._T.T @ H @ self._T).tocsr()
            H.sort_indices()
        return H
