"""What every element family shares: the degenerate-element error and the batch checks.

The families (:mod:`~springfem.elements.bars`, :mod:`~springfem.elements.hinges`) import
from here; :mod:`springfem.elements` re-exports :class:`DegenerateElementError`.
"""

import numpy as np

__all__ = ["DegenerateElementError"]


class DegenerateElementError(ValueError):
    """Some elements of a batch have no well-defined energy derivatives.

    Parameters
    ----------
    indices : array_like of int
        Positions, within the batch passed to the kernel, of the offending elements.
    reason : str, optional
        What is wrong with them, e.g. ``"zero-length bar"``.

    Attributes
    ----------
    indices : ndarray of int, shape (m,)
        Batch positions of the offending elements, sorted. A caller that evaluates a
        large set in chunks adds the chunk offset to map them back.
    reason : str
        The ``reason`` given.

    Examples
    --------
    >>> err = DegenerateElementError([4, 1], "zero-length bar")
    >>> err.indices
    array([1, 4])
    >>> str(err)
    '2 degenerate element(s) (zero-length bar) at batch indices [1, 4]'
    """

    max_listed = 10

    def __init__(self, indices, reason=""):
        self.indices = np.unique(np.asarray(indices, dtype=np.intp).ravel())
        self.reason = str(reason)
        shown = ", ".join(str(i) for i in self.indices[: self.max_listed])
        more = ", ..." if self.indices.size > self.max_listed else ""
        what = f" ({self.reason})" if self.reason else ""
        super().__init__(
            f"{self.indices.size} degenerate element(s){what} at batch indices [{shown}{more}]"
        )

    def __reduce__(self):
        # Exceptions pickle through self.args (the message); rebuild from the fields
        # instead so the error survives multiprocessing.
        return (type(self), (self.indices, self.reason))


def _as_batch(x, nodes):
    """Return ``x`` as a float64 array of shape (n, nodes, 3), or raise ValueError."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 3 or x.shape[1:] != (nodes, 3):
        raise ValueError(f"x must have shape (n, {nodes}, 3), got {x.shape}")
    return x


def _per_element(value, n, name):
    """Broadcast a scalar or (n,) parameter to a float64 array of shape (n,)."""
    value = np.asarray(value, dtype=np.float64)
    if value.shape == (n,):
        return value
    try:
        return np.broadcast_to(value, (n,))
    except ValueError:
        raise ValueError(
            f"{name} must be a scalar or have shape ({n},), got {value.shape}"
        ) from None


def _check_order(order):
    if order not in (0, 1, 2):
        raise ValueError(f"order must be 0, 1 or 2, got {order!r}")


def _raise_if_any(bad, reason):
    """Raise :class:`DegenerateElementError` for the True entries of the mask ``bad``."""
    if bad.any():
        raise DegenerateElementError(np.flatnonzero(bad), reason)
