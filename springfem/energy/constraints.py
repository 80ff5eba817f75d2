"""Constraints that remove coordinates from the unknowns: fixed, line, plane and prescribed nodes.

Nodes can be fixed, held on a line or on a plane through their start position, or held at a
prescribed position. :class:`Constraints` only declares them; the reduced problem that the
solvers see is :class:`springfem.energy.problem.Problem`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Constraints", "unit_vector"]


class Constraints:
    """Declarative node constraints.

    Parameters
    ----------
    fixed : iterable of int
        Nodes held at their start positions.
    lines : dict {int: array_like (3,)}, optional
        Nodes that move only along the given direction through their start position.
    planes : dict {int: array_like (3,)}, optional
        Nodes that move only in the plane with the given normal through their start position.
    prescribed : dict {int: array_like (3,)}, optional
        Nodes held at the given positions (units of length).

    Examples
    --------
    >>> Constraints(fixed=range(20), lines={20: [1, 0, 0]})
    Constraints(20 fixed [0, 1, 2, 3, 4, 5, 6, 7, ...]; 1 on lines [20]: 62 coordinates held)
    >>> Constraints()
    Constraints(none)
    """

    def __init__(self, fixed=(), lines=None, planes=None, prescribed=None):
        self.fixed = sorted({int(i) for i in np.atleast_1d(np.asarray(fixed, dtype=np.int64))})
        self.lines = {int(i): unit_vector(v, f"line direction of node {i}")
                      for i, v in (lines or {}).items()}
        self.planes = {int(i): unit_vector(v, f"plane normal of node {i}")
                       for i, v in (planes or {}).items()}
        self.prescribed = {int(i): np.asarray(v, dtype=float)
                           for i, v in (prescribed or {}).items()}
        groups = [set(self.fixed), set(self.lines), set(self.planes), set(self.prescribed)]
        seen = set()
        for g in groups:
            both = seen & g
            if both:
                raise ValueError(f"nodes {sorted(both)[:10]} carry more than one constraint")
            seen |= g
        for i, p in self.prescribed.items():
            if p.shape != (3,) or not np.all(np.isfinite(p)):
                raise ValueError(f"prescribed position of node {i} must be a finite 3-vector")

    def __repr__(self):
        groups = [(self.fixed, "fixed"), (sorted(self.lines), "on lines"),
                  (sorted(self.planes), "on planes"), (sorted(self.prescribed), "prescribed")]
        parts = [f"{len(nodes)} {what} {_first(nodes)}" for nodes, what in groups if nodes]
        if not parts:
            return "Constraints(none)"
        held = 3 * (len(self.fixed) + len(self.prescribed)) + 2 * len(self.lines) + \
            len(self.planes)
        return f"Constraints({'; '.join(parts)}: {held} coordinates held)"

    @property
    def nodes(self):
        """All constrained nodes, sorted."""
        return sorted(set(self.fixed) | set(self.lines) | set(self.planes) | set(self.prescribed))

    @property
    def empty(self):
        """True when nothing is constrained."""
        return not self.nodes

    @property
    def selection_only(self):
        """True when every constrained node is fully held (fixed or prescribed)."""
        return not self.lines and not self.planes


def _first(nodes, k=8):
    """``[0, 1, 2]``, or the first ``k`` nodes and an ellipsis."""
    shown = ", ".join(str(i) for i in nodes[:k])
    return f"[{shown}{', ...' if len(nodes) > k else ''}]"


def unit_vector(v, name):
    """``v`` normalised, or a ValueError naming ``name`` unless it is a finite non-zero 3-vector."""
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v)
    if v.shape != (3,) or not np.isfinite(n) or n == 0:
        raise ValueError(f"{name} must be a non-zero 3-vector, got {v.tolist()!r}")
    return v / n
