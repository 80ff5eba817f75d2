"""Extra edge springs: :func:`with_edge_springs` joins boundary nodes to their second shell.

Boundary nodes have floppy modes that interior nodes do not; the extra springs (kind
:data:`~springfem.lattices.EDGE_SPRING`) remove them. The node pairs are found from the
square of the sparse adjacency matrix of the mesh edges.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .lattice import EDGE_SPRING, MESH_EDGE, Lattice
from .topology import _edge_keys
from .validation import _as_points, _check_points, _positive, _validate_springs

__all__ = ["with_edge_springs"]


def with_edge_springs(lattice, ratio=0.1, reference=None, k=None, *, max_distance=1.9):
    """Join boundary nodes to their second shell by extra springs.

    A pair of nodes gets a spring of kind :data:`EDGE_SPRING` when

    - the two nodes are at graph distance 2 along the mesh edges (they share a neighbour
      and are not joined by an edge),
    - at least one of them is a boundary node (:meth:`Lattice.boundary_nodes`), and
    - they are closer than ``max_distance * a`` in the lattice's own geometry
      (``lattice.points``, its flat or reference state).

    On a triangular lattice these are exactly the pairs at distance sqrt(3) a that touch
    the boundary, whether or not the rhombus of two triangles between them lies in the
    sheet (along a zig-zag side, a node and the node two rows above it are joined too);
    the straight-line pairs at distance 2 a are left out. Their rest lengths are their
    lengths in ``reference``, so they add no frustration there.

    Parameters
    ----------
    lattice : Lattice
    ratio : float
        Stiffness of the new springs relative to ``k``.
    reference : Lattice or array_like, shape (N, 3), optional
        Positions that define the rest lengths (default: ``lattice.points``), e.g. the
        relaxed reference state.
    k : float, optional
        Reference stiffness; default the mean stiffness of the mesh-edge springs.
    max_distance : float
        Largest pair distance, in units of the lattice spacing ``a``, measured in
        ``lattice.points``.

    Returns
    -------
    Lattice
        A new lattice: the old springs followed by the new ones, sorted by node pair.

    Examples
    --------
    >>> from springfem.lattices import equilateral
    >>> lat = with_edge_springs(equilateral(4, 4))
    >>> lat
    Lattice(16 nodes, 55 springs (33 mesh edges, 22 extra), 18 triangles, a=1)
    """
    ratio = _positive(ratio, "ratio")
    if k is None:
        mesh = lattice.stiffness[lattice.spring_kind == MESH_EDGE]
        if len(mesh) == 0:
            raise ValueError("the lattice has no mesh-edge springs: pass k explicitly")
        k = float(mesh.mean())
    k = _positive(k, "k")
    if reference is None:
        ref = lattice.points
    else:
        ref = _as_points(reference.points if isinstance(reference, Lattice) else reference)
        if len(ref) != lattice.n_nodes:
            raise ValueError(f"reference must have shape ({lattice.n_nodes}, 3), got {ref.shape}")
        _check_points(ref)

    max_distance = _positive(max_distance, "max_distance")
    n = lattice.n_nodes
    key = _second_shell_keys(lattice, max_distance * lattice.a)
    key = key[~np.isin(key, _edge_keys(lattice.springs, n))]  # not joined already
    new = np.column_stack(np.divmod(key, np.int64(n)))
    rest = np.linalg.norm(ref[new[:, 0]] - ref[new[:, 1]], axis=1)
    out = lattice._derive(
        springs=np.concatenate([lattice.springs, new]),
        rest_length=np.r_[lattice.rest_length, rest],
        stiffness=np.r_[lattice.stiffness, np.full(len(new), ratio * k)],
        spring_kind=np.r_[lattice.spring_kind, np.full(len(new), EDGE_SPRING, dtype=np.int8)],
    )
    _validate_springs(n, new, rest, out.stiffness[lattice.n_springs:], lattice.n_springs)
    return out


def _second_shell_keys(lattice, max_length):
    """Sorted pair keys (:func:`_edge_keys`) of the rule of :func:`with_edge_springs`."""
    n = lattice.n_nodes
    e = lattice.edges()
    adj = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                        shape=(n, n)).tocsr()
    two = sp.triu(adj @ adj, k=1).tocoo()
    pairs = np.column_stack([two.row, two.col]).astype(np.int64)
    boundary = lattice.boundary_nodes()
    pairs = pairs[boundary[pairs].any(axis=1)]
    x = lattice.points
    pairs = pairs[np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1) < max_length]
    key = np.unique(_edge_keys(pairs, n))
    return key[~np.isin(key, _edge_keys(e, n))]
