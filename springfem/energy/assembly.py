"""Sparse global assembly of energy, gradient and Hessian from batched element kernels.

The sparsity pattern of the 3N x 3N Hessian and the map from every element's node-pair
blocks into it are computed once per topology (:class:`Assembler`); each evaluation then only
runs the kernels chunk by chunk and scatters their output into the ``data`` array of a CSR
matrix on that fixed pattern: by a sparse 0/1 matrix per chunk, made at the first Hessian
(up to :data:`SCATTER_CACHE_ENTRIES` entries), or with ``np.bincount`` on positions
recomputed at every evaluation (larger sheets).

Layout: coordinate ``3 * i + c`` is component ``c`` of node ``i``. The Hessian is stored as a
CSR matrix made of dense 3 x 3 node blocks; within block row ``I`` the blocks are sorted by
column node, so the CSR column indices are sorted and the matrix is symmetric in pattern and
values (a CSR of a symmetric matrix is also its CSC, which is what CHOLMOD reads).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from springfem.elements import DegenerateElementError
from springfem.elements.projection import project_psd

__all__ = ["Term", "Assembler"]

#: Target number of scattered Hessian entries per chunk (bounds temporary memory).
CHUNK_ENTRIES = 1 << 22
#: Element Hessian entries up to which the scatter of every chunk is kept as a sparse matrix
#: (12 bytes per entry: 1.2 GB at this bound, reached at about 2e5 nodes with edge springs
#: and hinges); above it the positions are recomputed at every evaluation. The cached
#: scatter is a sparse product, about 7 times faster than the recomputation with
#: ``np.bincount`` (``springfem bench assembly``, benchmarks/ASSEMBLY.md).
SCATTER_CACHE_ENTRIES = 10**8


@dataclass
class Term:
    """One energy term: a batch of elements of one family over fixed node tuples.

    Parameters
    ----------
    name : str
        Label used in error messages (e.g. ``"bars"``, ``"paper hinges"``).
    nodes : ndarray of int, shape (n_elem, m)
        Node indices of each element, in the order the kernel expects.
    kernel : callable
        ``kernel(xe, *args, order=order, **kwargs) -> (e, g, H)`` with ``xe`` of shape
        (n, m, 3); returns ``e`` (n,), ``g`` (n, 3m) or None, ``H`` (n, 3m, 3m) or None.
    args : tuple of ndarray or float
        Per-element parameter arrays (length n_elem) or scalars, sliced per chunk.
    kwargs : dict
        Constant keyword arguments for the kernel.
    hessian : bool
        False for terms whose Hessian is identically zero (linear loads); they then add
        nothing to the sparsity pattern.
    psd_kernel : callable, optional
        A kernel of the same signature whose Hessians are the projections of ``kernel``'s
        onto the positive semidefinite cone (a closed form); when None, the projection is
        computed from ``kernel``'s Hessians (:func:`springfem.elements.projection.project_psd`).
    """

    name: str
    nodes: np.ndarray
    kernel: Callable
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    hessian: bool = True
    psd_kernel: Callable | None = None

    def __post_init__(self):
        self.nodes = np.ascontiguousarray(self.nodes, dtype=np.int64)
        if self.nodes.ndim != 2:
            raise ValueError(f"{self.name}: nodes must be a 2-D array (n_elem, m)")
        n = len(self.nodes)
        args = []
        for a in self.args:
            a = np.asarray(a, dtype=float)
            if a.ndim > 0 and len(a) != n:
                raise ValueError(f"{self.name}: parameter of length {len(a)} for {n} elements")
            args.append(a)
        self.args = tuple(args)

    @property
    def n_elem(self):
        """Number of elements."""
        return len(self.nodes)

    @property
    def m(self):
        """Nodes per element."""
        return self.nodes.shape[1]

    def call(self, x, sel, order):
        """Run the kernel on the elements ``sel`` (a slice or index array) at positions x."""
        return self.call_gathered(x[self.nodes[sel]], self.chunk_args(sel), sel, order)

    def chunk_args(self, sel):
        """The per-element parameters of the elements ``sel``."""
        return [a if a.ndim == 0 else a[sel] for a in self.args]

    def call_gathered(self, xe, args, sel, order, psd=False):
        """Run the kernel on the node positions ``xe`` (n, m, 3) of the elements ``sel``,
        with their parameters ``args`` (:meth:`chunk_args`); with ``psd``, the Hessians
        are projected onto the positive semidefinite cone (``"closed-form"``: only where
        the term has a ``psd_kernel``)."""
        try:
            project = psd and order >= 2 and self.hessian
            if not project or (psd == "closed-form" and self.psd_kernel is None):
                return self.kernel(xe, *args, order=order, **self.kwargs)
            if self.psd_kernel is not None:
                return self.psd_kernel(xe, *args, order=order, **self.kwargs)
            e, g, H = self.kernel(xe, *args, order=order, **self.kwargs)
            return e, g, project_psd(H)
        except DegenerateElementError as err:
            glob = np.arange(self.n_elem)[sel][err.indices]
            shown = ", ".join(str(i) for i in glob[:10]) + (", ..." if len(glob) > 10 else "")
            new = DegenerateElementError(glob, err.reason)
            new.args = (f"{self.name}: {len(glob)} degenerate element(s) ({err.reason}) at "
                        f"element indices [{shown}]; nodes of the first: "
                        f"{self.nodes[glob[0]].tolist()}",)
            raise new from None


class Assembler:
    """Fixed sparsity pattern and scatter maps for a set of terms over N nodes.

    Parameters
    ----------
    n_nodes : int
        Number of nodes N; the unknowns are the 3N coordinates.
    terms : sequence of Term
        The energy terms. Their node tuples define the pattern; diagonal blocks of every
        node are always present so that shifted matrices ``H + lambda I`` fit the pattern.

    Attributes
    ----------
    shape : tuple
        ``(3N, 3N)``.
    indptr, indices : ndarray
        CSR structure of the Hessian (int64 / int32).
    nnz : int
        Stored entries of the Hessian.
    diagonal : ndarray, shape (3N,)
        Positions of the diagonal entries in ``data``.
    """

    def __init__(self, n_nodes, terms):
        self.n_nodes = int(n_nodes)
        self.terms = list(terms)
        for t in self.terms:
            if t.n_elem and (t.nodes.min() < 0 or t.nodes.max() >= self.n_nodes):
                raise ValueError(f"{t.name}: node index out of range [0, {self.n_nodes})")
        self.shape = (3 * self.n_nodes, 3 * self.n_nodes)
        self._build_pattern()

    # ------------------------------------------------------------------ pattern
    def _build_pattern(self):
        N = self.n_nodes
        rows = [np.arange(N, dtype=np.int64)]
        cols = [np.arange(N, dtype=np.int64)]
        for t in self.terms:
            if t.hessian and t.n_elem:
                rows.append(np.repeat(t.nodes, t.m, axis=1).ravel())
                cols.append(np.tile(t.nodes, (1, t.m)).ravel())
        keys = np.concatenate(rows) * N + np.concatenate(cols)
        keys.sort()  # sort-based unique: numpy's hash-based np.unique is slower here
        keys = keys[np.concatenate([[True], keys[1:] != keys[:-1]])]
        brow = keys // N
        bcol = keys - brow * N
        nb = np.bincount(brow, minlength=N)
        bptr = np.zeros(N + 1, dtype=np.int64)
        np.cumsum(nb, out=bptr[1:])
        self._keys = keys
        nblocks = len(keys)
        # Position of entry (3I + r, 3J + c) of block k (row I) is
        # off[k] + r * stride[k] + c with off = 9 bptr[I] + 3 (k - bptr[I]), stride = 3 nb[I].
        k = np.arange(nblocks, dtype=np.int64)
        self._off = 6 * bptr[brow] + 3 * k
        self._stride = 3 * nb[brow]
        self.nnz = 9 * nblocks
        indptr = np.empty(3 * N + 1, dtype=np.int64)
        indptr[:-1] = (9 * bptr[:-1, None] + 3 * np.arange(3)[None, :] * nb[:, None]).ravel()
        indptr[-1] = self.nnz
        self.indptr = indptr.astype(np.int32) if self.nnz < 2**31 else indptr
        # Column indices: for each block row I and each r, the columns 3J + c of its blocks.
        row_cols = 3 * bcol[:, None] + np.arange(3)[None, :]  # (nblocks, 3)
        idx_type = np.int32 if self.nnz < 2**31 else np.int64
        indices = np.empty(self.nnz, dtype=idx_type)
        # For block row I the CSR rows 3I, 3I+1, 3I+2 each hold row_cols of all its blocks.
        pos = (self._off[:, None, None] + np.arange(3)[None, :, None] * self._stride[:, None, None]
               + np.arange(3)[None, None, :])
        indices[pos.ravel()] = np.broadcast_to(row_cols[:, None, :], pos.shape).ravel()
        self.indices = indices
        dblock = np.searchsorted(keys, np.arange(N, dtype=np.int64) * (N + 1))
        self.diagonal = (self._off[dblock][:, None] + np.arange(3)[None, :]
                         * (self._stride[dblock][:, None] + 1)).ravel()
        # Per term: elements sorted by their first node (narrow scatter windows), and the
        # block index of every node pair of every element.
        self._maps = []
        for t in self.terms:
            perm = np.argsort(t.nodes.min(axis=1), kind="stable") if t.n_elem else None
            blocks = None
            if t.hessian and t.n_elem:
                nodes = t.nodes[perm]
                pair = nodes[:, :, None] * N + nodes[:, None, :]
                itype = np.int32 if nblocks < 2**31 else np.int64
                blocks = np.searchsorted(keys, pair).astype(itype)
            self._maps.append((perm, blocks))
        entries = sum(9 * t.m * t.m * t.n_elem for t in self.terms if t.hessian)
        self._cache_scatter = entries <= SCATTER_CACHE_ENTRIES
        self._scatter = {}  # (term, chunk start, size) -> (lo, CSR scatter), made on first use
        self._gathers = {}  # (term, chunk start, size) -> _Gather, made on first use

    def chunk_size(self, term):
        """Elements per chunk for ``term``."""
        return max(1, CHUNK_ENTRIES // (9 * term.m * term.m))

    # --------------------------------------------------------------- evaluation
    def evaluate(self, x, order=2, psd=False):
        """Energy, gradient and Hessian of all terms at positions x.

        Parameters
        ----------
        x : array_like, shape (N, 3) or (3N,)
            Node positions.
        order : {0, 1, 2}
            0: energy only; 1: energy and gradient; 2: energy, gradient and Hessian.
        psd : bool or "closed-form"
            True: sum, in place of the Hessian, every element's Hessian projected onto the
            positive semidefinite cone (:class:`Term` ``psd_kernel``): a positive
            semidefinite matrix on the same pattern, the projected-element preconditioner of
            :class:`springfem.solvers.lagged.LaggedNewtonCG`. ``"closed-form"``: project
            only the terms with a ``psd_kernel`` (the bars), keep the others' Hessians.

        Returns
        -------
        E : float
        g : ndarray, shape (3N,), or None when order < 1
        H : scipy.sparse.csr_matrix, shape (3N, 3N), or None when order < 2
        """
        x = np.asarray(x, dtype=float).reshape(self.n_nodes, 3)
        E = 0.0
        g = np.zeros(3 * self.n_nodes) if order >= 1 else None
        data = np.zeros(self.nnz) if order >= 2 else None
        jobs = [(i, s) for i, t in enumerate(self.terms)
                for s in range(0, t.n_elem, self.chunk_size(t))]

        def work(job):
            return self._chunk(x, order, *job, psd=psd)

        n_threads = min(threads(), len(jobs))
        if n_threads > 1 and sum(t.n_elem for t in self.terms) >= THREADED_MIN_ELEMENTS:
            # map returns results in job order, so the sums are those of a serial run.
            for e, gw, hw in _pool(n_threads).map(work, jobs):
                E = _accumulate(E, g, data, e, gw, hw)
        else:
            for job in jobs:
                E = _accumulate(E, g, data, *work(job))
        H = None
        if order >= 2:
            H = sp.csr_matrix((data, self.indices, self.indptr), shape=self.shape, copy=False)
        return E, g, H

    def _chunk(self, x, order, i, s, psd=False):
        """Evaluate chunk ``s`` of term ``i``: (energy, gradient window, Hessian window)."""
        t = self.terms[i]
        blocks = self._maps[i][1]
        step = self.chunk_size(t)
        gather = self._gathers.get((i, s, step))
        if gather is None:
            gather = self._gather(i, s, step)
            if self._cache_scatter:
                self._gathers[(i, s, step)] = gather
        e, ge, He = t.call_gathered(x[gather.nodes], gather.args, gather.sel, order, psd)
        gw = hw = None
        if order >= 1:
            gw = gather.lo, np.bincount(gather.dofs, weights=ge.ravel(), minlength=gather.width)
        if order >= 2 and t.hessian:
            scatter = self._scatter.get((i, s, step))
            if scatter is None:
                lo, pos, size = self._positions(blocks[s:s + step], t.m)
                if self._cache_scatter:
                    scatter = (lo, _scatter_matrix(pos, size))
                    self._scatter[(i, s, step)] = scatter
                else:
                    hw = lo, np.bincount(pos, weights=He.ravel(), minlength=size)
            if scatter is not None:
                hw = scatter[0], scatter[1] @ He.ravel()
        return float(np.sum(e)), gw, hw

    def _gather(self, i, s, step):
        """The elements of chunk ``s`` of term ``i``, their nodes, parameters and the
        gradient window their entries go to."""
        t = self.terms[i]
        sel = self._maps[i][0][s:s + step]
        nodes = t.nodes[sel]
        dofs = (3 * nodes[:, :, None] + np.arange(3)).ravel()
        lo = int(dofs.min()) if dofs.size else 0
        width = int(dofs.max()) + 1 - lo if dofs.size else 0
        itype = np.int32 if width < 2**31 else np.int64
        return _Gather(sel, nodes, t.chunk_args(sel), lo, (dofs - lo).astype(itype), width)

    def _positions(self, blocks, m):
        """``(lo, pos, size)``: the entries of element Hessians (n, 3m, 3m) of a chunk go to
        ``data[lo + pos]``, ``pos`` (n * 9 m^2,) in ``[0, size)``."""
        off = self._off[blocks]          # (n, m, m)
        stride = self._stride[blocks]    # (n, m, m)
        # The window of data this chunk touches, found on the small block arrays; positions
        # are then built relative to it, so no pass over the full index array is needed.
        lo = int(off.min())
        hi = int((off + 2 * stride).max()) + 3
        off -= lo
        r = np.arange(3)
        rows = off[:, :, None, :] + r[:, None] * stride[:, :, None, :]   # (n, m, 3, m)
        pos = rows[..., None] + r                                         # (n, m, 3, m, 3)
        return lo, pos.ravel(), hi - lo


#: Below this many elements the assembly runs serially (thread hand-off costs more).
THREADED_MIN_ELEMENTS = 20_000
_POOLS = {}


def _pool(n):
    """A process-wide thread pool of ``n`` workers, made once."""
    if n not in _POOLS:
        _POOLS[n] = ThreadPoolExecutor(n, thread_name_prefix="springfem-assembly")
    return _POOLS[n]


def threads():
    """Threads used by assembly: ``SPRINGFEM_THREADS`` or the number of cores (at most 4)."""
    env = os.environ.get("SPRINGFEM_THREADS")
    if env:
        return max(1, int(env))
    return max(1, min(4, _cpu_count()))


@functools.cache
def _cpu_count():
    return os.cpu_count() or 1


def _scatter_matrix(pos, size):
    """The 0/1 matrix ``S`` (size x len(pos), CSR) with ``S @ v = bincount(pos, v, size)``."""
    order = np.argsort(pos, kind="stable")
    indptr = np.zeros(size + 1, dtype=np.int64)
    np.cumsum(np.bincount(pos, minlength=size), out=indptr[1:])
    itype = np.int32 if len(pos) < 2**31 else np.int64
    return sp.csr_matrix((np.ones(len(pos)), order.astype(itype), indptr.astype(itype)),
                         shape=(size, len(pos)))


class _Gather(NamedTuple):
    """What a chunk of elements reads and where its gradient entries go: element ``k``'s
    entry ``j`` adds to the gradient at ``lo + dofs[k * 3m + j]``, all in ``[lo, lo + width)``."""

    sel: np.ndarray
    nodes: np.ndarray
    args: list
    lo: int
    dofs: np.ndarray
    width: int


def _accumulate(E, g, data, e, gw, hw):
    """Add one chunk's energy and windows into the totals; returns the new energy."""
    if gw is not None:
        g[gw[0]:gw[0] + len(gw[1])] += gw[1]
    if hw is not None:
        data[hw[0]:hw[0] + len(hw[1])] += hw[1]
    return E + e
