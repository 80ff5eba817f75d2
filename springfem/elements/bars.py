"""Bars: Hookean springs between two nodes, E = 1/2 k (|x_a - x_b| - l)^2.

Every function takes a batch ``x`` of shape (n, 2, 3), the two end nodes (a, b) of n
bars, and per-bar stiffness ``k`` and rest length ``l`` (shape (n,) or scalars). Gradients
and Hessians use the coordinate ordering of ``x.reshape(n, 6)``, i.e.
``[x_a, y_a, z_a, x_b, y_b, z_b]``. Units: lengths in a, k in energy / a^2, so energies
are in k a^2, gradients in k a and Hessians in k.
"""

import numpy as np

from springfem.elements._batch import _as_batch, _check_order, _per_element, _raise_if_any

__all__ = ["evaluate", "energy", "gradient", "hessian"]

#: A bar is degenerate when its length is at most this fraction of its rest length.
ZERO_LENGTH = 1e-12

# Maps the 3 x 3 stiffness K of a bar to its 6 x 6 Hessian [[K, -K], [-K, K]].
_SIGNS = np.array([[1.0, -1.0], [-1.0, 1.0]])[:, None, :, None]


def evaluate(x, k, l, order=2, psd=False):
    """Energy of a batch of bars and, up to ``order``, its gradient and Hessian.

    Parameters
    ----------
    x : array_like, shape (n, 2, 3)
        End nodes (a, b) of each bar, in units of length.
    k : float or array_like, shape (n,)
        Spring constants (energy / length^2).
    l : float or array_like, shape (n,)
        Rest lengths (length).
    order : {0, 1, 2}, optional
        Highest derivative to compute.
    psd : bool, optional
        Return, in place of the Hessian, its projection onto the positive semidefinite
        cone (:mod:`springfem.elements.projection`), in closed form: the transverse
        stiffness ``k (1 - l/L)`` of a compressed bar is clipped at zero, the axial ``k``
        kept.

    Returns
    -------
    e : ndarray, shape (n,)
        Energies 1/2 k (L - l)^2, L = |x_a - x_b|.
    g : ndarray, shape (n, 6) or None
        Gradients with respect to ``x.reshape(n, 6)``; None if ``order < 1``.
    H : ndarray, shape (n, 6, 6) or None
        Hessians, exact: with u = (x_a - x_b) / L the a-a block is
        k [u u^T + (1 - l/L)(I - u u^T)], indefinite for compressed bars (L < l).
        None if ``order < 2``.

    Raises
    ------
    DegenerateElementError
        If some bar has non-finite coordinates or L <= 1e-12 max(l, tiny), where the
        direction u is undefined; ``indices`` lists them.

    Examples
    --------
    >>> e, g, H = evaluate([[[0, 0, 0], [1.5, 0, 0]]], k=2.0, l=1.0)
    >>> e
    array([0.25])
    >>> g[0, [0, 3]]  # the x components: a is pulled towards b, b towards a
    array([-1.,  1.])
    >>> np.diag(H[0])  # axial k, transverse k (1 - l/L), for both nodes
    array([2.        , 0.66666667, 0.66666667, 2.        , 0.66666667,
           0.66666667])
    """
    _check_order(order)
    x = _as_batch(x, 2)
    n = x.shape[0]
    k = _per_element(k, n, "k")
    l = _per_element(l, n, "l")
    with np.errstate(invalid="ignore", over="ignore"):  # inf - inf: flagged just below
        d = x[:, 0] - x[:, 1]
        L = np.sqrt(np.einsum("ij,ij->i", d, d))
    # Written so that NaN fails the test: ~(NaN > t) is True.
    valid = (L > ZERO_LENGTH * np.maximum(l, np.finfo(np.float64).tiny)) & np.isfinite(L)
    _raise_if_any(~valid, "zero-length bar or non-finite coordinates")
    stretch = L - l
    e = 0.5 * k * stretch**2
    if order < 1:
        return e, None, None
    u = d / L[:, None]
    f = (k * stretch)[:, None] * u  # force on b, = dE/dx_a
    g = np.concatenate([f, -f], axis=1)
    if order < 2:
        return e, g, None
    # K = k [(1 - l/L) I + (l/L) u u^T]: the same matrix as in the docstring, fewer flops.
    ratio = np.minimum(l / L, 1.0) if psd else l / L
    K = (k * ratio)[:, None, None] * u[:, :, None] * u[:, None, :]
    diagonal = k * (1.0 - ratio)
    for i in range(3):
        K[:, i, i] += diagonal
    H = (_SIGNS * K[:, None, :, None, :]).reshape(n, 6, 6)
    return e, g, H


def energy(x, k, l):
    """Energies, shape (n,), of a batch of bars; see :func:`evaluate`."""
    return evaluate(x, k, l, order=0)[0]


def gradient(x, k, l):
    """Gradients, shape (n, 6), of a batch of bars; see :func:`evaluate`."""
    return evaluate(x, k, l, order=1)[1]


def hessian(x, k, l):
    """Hessians, shape (n, 6, 6), of a batch of bars; see :func:`evaluate`."""
    return evaluate(x, k, l, order=2)[2]
