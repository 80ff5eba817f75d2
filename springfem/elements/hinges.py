"""Hinges: bending energies of pairs of triangles sharing an edge.

A hinge is four nodes ``x[h] = (a, b, c, d)``, shape (n, 4, 3) for a batch. The shared
edge is b-c; triangle 1 is (a, b, c) with normal n1 ∝ (b - a) × (c - a), triangle 2 is
(d, c, b) with normal n2 ∝ (c - d) × (b - d), so n1 = n2 for a flat, consistently oriented
sheet. Gradients and Hessians use the ordering of ``x.reshape(n, 12)``.

The signed dihedral angle is theta = atan2((n1 × n2) · ê, n1 · n2), ê = (c - b) / |c - b|,
in (-pi, pi]: the angle by which n2 is turned from n1 about ê. It is 0 when flat,
**negative for a valley** and **positive for a mountain** as seen from the side n1 points
to: theta < 0 when d lies on the n1 side of the plane of triangle 1 (the wings fold
towards n1), theta > 0 when d lies on the other side. |theta| -> pi as the hinge closes.

Two energies, both functions of theta alone, share one derivative engine (the private
``_Geometry`` and ``_evaluate``): the closed-form gradient of theta (Bridson, Marino and
Fedkiw 2003) and its exact Jacobian, assembled per triangle; each energy only supplies
E(theta), E'(theta) and E''(theta). The paper hinge's d(n1 · n2) = -sin(theta) d theta
and d2(n1 · n2) come out of the same chain rule. Everything stays finite for every hinge
with non-degenerate triangles, flat (theta = 0) and nearly closed (|theta| -> pi)
included.

- :func:`paper_evaluate`: E = C / (offset + n1 · n2), the reference study's bending
  (n1 · n2 = cos theta).
- :func:`dihedral_evaluate`: E = 1/2 k_theta (theta - theta0)^2, theta - theta0 wrapped
  into (-pi, pi].

Units: lengths in a; C and the energies in energy units (k a^2); k_theta in energy per
radian^2; gradients in energy / length, Hessians in energy / length^2.
"""

import functools

import numpy as np

from springfem.elements._batch import _as_batch, _check_order, _per_element, _raise_if_any

__all__ = [
    "normals",
    "dihedral_angle",
    "paper_evaluate",
    "paper_energy",
    "paper_gradient",
    "paper_hessian",
    "dihedral_evaluate",
    "dihedral_energy",
    "dihedral_gradient",
    "dihedral_hessian",
]

#: A triangle is degenerate when |N| <= ZERO_AREA * (its longest edge)^2, N = twice its
#: vector area. A zero-length shared edge implies a zero-area triangle.
ZERO_AREA = 1e-12

# Each hinge is handled as two triangles t (apex p, shared edge q -> r), with
# N = (q - p) × (r - p): triangle 1 = (a, b, c), triangle 2 = (d, c, b).
_APEX, _FROM, _TO = [0, 3], [1, 2], [2, 1]
# Hinge nodes of the local nodes (p, q, r) of each triangle.
_NODES = (slice(0, 3), slice(3, 0, -1))

#: Hinges per block of work: small enough for the temporaries (<= 1.2 KB per hinge each) to
#: stay in cache, large enough to amortise numpy's per-call overhead. Avoid powers of two:
#: the final (144, m) -> (m, 144) transpose slows down 10x on power-of-two strides.
_BLOCK = 4000

# Internally arrays are "component-major": vector components on axis -2 and the batch on
# the last axis, so that every numpy operation runs over long contiguous rows instead of
# length-3 trailing axes (about 2x faster than (m, ..., 3) arrays here).


def _cross(u, v):
    """Cross product over axis -2 (components), broadcasting the other axes."""
    u0, u1, u2 = u[..., 0, :], u[..., 1, :], u[..., 2, :]
    v0, v1, v2 = v[..., 0, :], v[..., 1, :], v[..., 2, :]
    return np.stack([u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0], axis=-2)


def _dot(u, v):
    """Dot product over axis -2 (components)."""
    return u[..., 0, :] * v[..., 0, :] + u[..., 1, :] * v[..., 1, :] + u[..., 2, :] * v[..., 2, :]


def _rows_of_W(alpha, D, out, scratch=None):
    """out[I] = sum_t W[t, I] D[t] for the hinge nodes I = (a, b, c, d).

    W holds the gradient weights of the two triangles (class :class:`_Geometry`):
    (1, alpha_1 - 1, -alpha_1, 0) and (0, -alpha_2, alpha_2 - 1, 1). The batch is the last
    axis of ``alpha`` (2, m), ``D`` (2, ..., m) and ``out`` (4, ..., m). Works in place,
    through ``scratch`` (shaped like ``D[0]``) if given: large temporaries cost more than
    the arithmetic here.
    """
    a1, a2 = alpha
    D1, D2 = D
    tmp = np.empty_like(D1) if scratch is None else scratch
    out[0] = D1
    np.multiply(D1, a1 - 1.0, out=out[1])
    out[1] -= np.multiply(D2, a2, out=tmp)
    np.multiply(D2, a2 - 1.0, out=out[2])
    out[2] -= np.multiply(D1, a1, out=tmp)
    out[3] = D2


class _Geometry:
    """Per-triangle quantities of a batch of hinges, checked for degeneracy.

    Arrays are component-major: (2 triangles, [3 components,] m hinges).

    Derivatives of theta, per triangle (apex p, edge q -> r, e = r - q, l = |e|).
    Moving the apex along n turns the triangle about the edge, so
    d theta / dp = v = -(l / |N|^2) N = -n / h (h = |N| / l, the height over the edge);
    the edge nodes take the shares alpha - 1 and -alpha of it that leave translations
    and rotations free (alpha = (p - q) · e / l^2 locates the apex's foot on the edge):
    grad theta = w ⊗ v with weights w = (1, alpha - 1, -alpha) on (p, q, r) (Bridson,
    Marino and Fedkiw 2003, in our orientation). Over the hinge nodes,
    grad theta = W^T v, W (2 x 4) stacking both triangles' weights.

    Differentiating once more, with s = (0, 1, -1) = dw / dalpha,
        hess theta = sum_t W_t ⊗ dv_t + s_1 ⊗ (v_1 ⊗ dalpha_1 - v_2 ⊗ dalpha_2)
    (s_2 = -s_1 over the hinge nodes), where dN/dx_j = [E_j]_x, E = (e, p - r, q - p),
    dl/dx_j = (0, -ê, ê) give
        dv/dx_j = n ⊗ (2 l (n × E_j) - |N| dl_j) / |N|^2 - (l / |N|^2) [E_j]_x,
        dalpha/dp = e / l^2, dalpha/dr = -((q - p) + 2 alpha e) / l^2,
        dalpha/dq = -(dalpha/dp + dalpha/dr).
    Nothing here depends on theta itself: flat and nearly closed hinges are regular
    points, only zero-area triangles are singular.
    """

    def __init__(self, x):
        """Geometry of the hinges ``x``, shape (m, 4, 3), float64.

        Degenerate hinges are flagged in ``self.bad`` (shape (m,)) and replaced by a
        harmless flat hinge, so that the arithmetic stays quiet; the caller raises.
        """
        x = np.ascontiguousarray(x.transpose(1, 2, 0))  # (4, 3, m)
        finite = np.isfinite(x).all(axis=(0, 1))
        if not finite.all():
            x = np.where(finite, x, _SPARE)
        longest2 = self._triangles(x)
        # Written as ~(|N| > ...) so that all-coincident nodes (0 > 0 is False) fail too.
        self.bad = ~(self.area > ZERO_AREA * longest2).all(axis=0) | ~finite
        if self.bad.any():
            self._triangles(np.where(self.bad, _SPARE, x))
        self.ell = np.sqrt(self.ell2)
        self.n = self.N / self.area[:, None]  # unit normals n1, n2
        self.cos = _dot(self.n[0], self.n[1])
        self.sin = _dot(_cross(self.n[0], self.n[1]), self.edge[0]) / self.ell[0]
        self.alpha = -_dot(self.qp, self.edge) / self.ell2
        self.v = -(self.ell / self.area)[:, None] * self.n  # d theta / d apex

    @functools.cached_property
    def theta(self):
        """Signed dihedral angles, shape (m,), in (-pi, pi]."""
        theta = np.arctan2(self.sin, self.cos)
        return np.where(theta <= -np.pi, np.pi, theta)  # atan2(-0., -1) = -pi

    def _triangles(self, x):
        """Edges and normals of both triangles; returns their longest edges squared."""
        p, q, r = x[_APEX], x[_FROM], x[_TO]
        self.edge = r - q  # (2, 3, m): c - b and b - c
        self.qp, self.rp = q - p, r - p
        self.N = _cross(self.qp, self.rp)
        self.area = np.sqrt(_dot(self.N, self.N))  # |N|, twice the triangle area
        self.ell2 = _dot(self.edge, self.edge)
        return np.maximum(np.maximum(_dot(self.qp, self.qp), _dot(self.rp, self.rp)), self.ell2)

    def theta_gradient(self):
        """Gradient of theta, component-major, shape (4, 3, m)."""
        gt = np.empty((4,) + self.v.shape[1:])
        _rows_of_W(self.alpha, self.v, gt)
        return gt

    def hessian(self, d1, d2, gt):
        """d1 hess(theta) + d2 grad(theta) grad(theta)^T.

        Parameters
        ----------
        d1, d2 : ndarray, shape (m,)
            dE/dtheta and d2E/dtheta2.
        gt : ndarray, shape (4, 3, m)
            Gradient of theta, component-major (:meth:`theta_gradient`).

        Returns
        -------
        H : ndarray, shape (4, 3, 4, 3, m)
            Component-major.

        Notes
        -----
        Both terms are W^T D + s_1 ⊗ M in the notation of the class docstring, with
        D_t = d1 dv_t + d2 v_t ⊗ grad(theta) and M = d1 (v_1 ⊗ dalpha_1 - v_2 ⊗ dalpha_2).
        """
        n, v, alpha, ell, ell2, area = self.n, self.v, self.alpha, self.ell, self.ell2, self.area
        edge, qp, rp = self.edge, self.qp, self.rp
        m = ell.shape[-1]
        E = np.empty((2, 3, 3, m))  # E_j of (p, q, r)
        E[:, 0], E[:, 2] = edge, qp
        np.negative(rp, out=E[:, 1])
        # a_j = d1 (2 l (n × E_j) - |N| dl_j) / |N|^2, shape (2, 3 j, 3, m)
        f = d1 / area**2
        a = _cross(n[:, None], E)
        a *= (2.0 * f * ell)[:, None, None]
        ehat = (f * area / ell)[:, None] * edge
        a[:, 1] += ehat
        a[:, 2] -= ehat
        K = np.multiply(E, (-f * ell)[:, None, None], out=E)  # d1 (-l / |N|^2) E_j
        D = np.multiply((d2 * v)[:, :, None, None], gt)  # (2, 3, 4, 3, m)
        dalpha = np.zeros((2, 4, 3, m))
        for t, nodes in enumerate(_NODES):
            Dt = D[t][:, nodes]  # (3, 3 j, 3, m)
            Dt += n[t][:, None, None] * a[t]
            Kx, Ky, Kz = K[t][:, 0], K[t][:, 1], K[t][:, 2]  # each (3 j, m): + [K_j]_x
            Dt[0, :, 1] -= Kz
            Dt[0, :, 2] += Ky
            Dt[1, :, 0] += Kz
            Dt[1, :, 2] -= Kx
            Dt[2, :, 0] -= Ky
            Dt[2, :, 1] += Kx
            da = dalpha[t][nodes]  # (3 j, 3, m)
            np.divide(edge[t], ell2[t], out=da[0])
            da[2] = -(qp[t] + 2.0 * alpha[t] * edge[t]) / ell2[t]
            da[1] = -(da[0] + da[2])
        sv = d1 * v
        M = np.multiply(sv[0][:, None, None], dalpha[0])  # (3, 4, 3, m)
        scratch = np.multiply(sv[1][:, None, None], dalpha[1])
        M -= scratch
        H = np.empty((4, 3, 4, 3, m))
        _rows_of_W(alpha, D, H, scratch)
        H[1] += M
        H[2] -= M
        return H


# A valid flat hinge standing in for degenerate ones while a block is computed.
_SPARE = np.array([[0.5, -1.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 1.0, 0.0]])[..., None]


def _blocks(x):
    """Yield (rows, _Geometry) over blocks of the batch x (n, 4, 3).

    Raises DegenerateElementError, naming every degenerate hinge of the batch, once all
    blocks have been seen. Blocking keeps all temporaries in cache.
    """
    bad = np.zeros(len(x), dtype=bool)
    for start in range(0, len(x), _BLOCK):
        rows = slice(start, start + _BLOCK)
        geo = _Geometry(x[rows])
        bad[rows] = geo.bad
        yield rows, geo
    _raise_if_any(bad, "zero-area triangle, zero-length edge or non-finite coordinates")


def _evaluate(x, order, energy_of_theta):
    """Shared driver: E(theta) and its theta-derivatives -> energies, gradients, Hessians.

    ``energy_of_theta(geometry, rows)`` returns (E, dE/dtheta, d2E/dtheta2) of the hinges
    ``rows`` of the batch (each shape (m,) or broadcastable); then g = E' grad(theta) and
    H = E'' grad(theta) grad(theta)^T + E' hess(theta).
    """
    _check_order(order)
    n = len(x)
    e = np.empty(n)
    g = np.empty((n, 12)) if order >= 1 else None
    H = np.empty((n, 12, 12)) if order >= 2 else None
    for rows, geo in _blocks(x):
        e[rows], d1, d2 = energy_of_theta(geo, rows)
        if order >= 1:
            gt = geo.theta_gradient()
            g[rows] = (d1 * gt).reshape(12, -1).T
        if order >= 2:
            d2 = np.broadcast_to(d2, d1.shape)
            H[rows] = geo.hessian(d1, d2, gt).reshape(144, -1).T.reshape(-1, 12, 12)
    return e, g, H


def _normals_and_angles(x):
    """Unit normals n1, n2 (n, 3) and dihedral angles (n,) of a batch."""
    x = _as_batch(x, 4)
    n1, n2, theta = np.empty((len(x), 3)), np.empty((len(x), 3)), np.empty(len(x))
    for rows, geo in _blocks(x):
        n1[rows], n2[rows], theta[rows] = geo.n[0].T, geo.n[1].T, geo.theta
    return n1, n2, theta


def normals(x):
    """Unit normals of the two triangles of each hinge.

    Parameters
    ----------
    x : array_like, shape (n, 4, 3)
        Hinge nodes (a, b, c, d).

    Returns
    -------
    n1, n2 : ndarray, shape (n, 3)
        Unit normals of (a, b, c) and (d, c, b), along (b - a) × (c - a) and
        (c - d) × (b - d).

    Raises
    ------
    DegenerateElementError
        For zero-area triangles or non-finite coordinates.
    """
    n1, n2, _ = _normals_and_angles(x)
    return n1, n2


def dihedral_angle(x):
    """Signed dihedral angle of each hinge, in (-pi, pi].

    theta = atan2((n1 × n2) · ê, n1 · n2), ê = (c - b) / |c - b|: 0 when flat, negative
    for a valley and positive for a mountain seen from the side n1 points to (see the
    module docstring).

    Parameters
    ----------
    x : array_like, shape (n, 4, 3)
        Hinge nodes (a, b, c, d).

    Returns
    -------
    theta : ndarray, shape (n,)
        Radians.

    Examples
    --------
    A unit hinge along the x axis, n1 = -z; lifting d towards -z (the n1 side) is a valley:

    >>> a, b, c = [0.5, -1, 0], [0, 0, 0], [1, 0, 0]
    >>> float(dihedral_angle([[a, b, c, [0.5, 0, -1]]])[0])  # right-angle valley
    -1.5707963267948966
    """
    return _normals_and_angles(x)[2]


def paper_evaluate(x, C, order=2, offset=1.1):
    """Reference-study bending E = C / (offset + n1 · n2) of a batch of hinges.

    Parameters
    ----------
    x : array_like, shape (n, 4, 3)
        Hinge nodes (a, b, c, d), in units of length.
    C : float or array_like, shape (n,)
        Bending constant (energy; k a^2 / 3000 in the reference study).
    order : {0, 1, 2}, optional
        Highest derivative to compute.
    offset : float, optional
        Must exceed 1 so that the energy stays finite when the hinge closes.

    Returns
    -------
    e : ndarray, shape (n,)
        Energies; C / (offset + 1) when flat, C / offset at a right angle.
    g : ndarray, shape (n, 12) or None
        Gradients with respect to ``x.reshape(n, 12)``; None if ``order < 1``.
    H : ndarray, shape (n, 12, 12) or None
        Hessians; None if ``order < 2``.

    Raises
    ------
    DegenerateElementError
        For hinges with a zero-area triangle or non-finite coordinates.

    Examples
    --------
    >>> flat = [[[0.5, -1, 0], [0, 0, 0], [1, 0, 0], [0.5, 1, 0]]]
    >>> e, g, H = paper_evaluate(flat, C=2.1, offset=1.1)
    >>> e
    array([1.])
    >>> bool(abs(g).max() == 0.0)
    True
    """
    if not offset > 1.0:
        raise ValueError(f"offset must exceed 1, got {offset!r}")

    x = _as_batch(x, 4)
    C = _per_element(C, len(x), "C")

    def energy_of_theta(geo, rows):
        inv = 1.0 / (offset + geo.cos)
        e = C[rows] * inv
        d1 = e * inv * geo.sin
        d2 = e * inv * (geo.cos + 2.0 * geo.sin**2 * inv)
        return e, d1, d2

    return _evaluate(x, order, energy_of_theta)


def _wrap(angle):
    """Map angles into (-pi, pi], leaving values already there bit-for-bit unchanged."""
    out = (angle > np.pi) | (angle <= -np.pi)
    if out.any():
        angle = angle.copy()
        angle[out] = np.pi - np.mod(np.pi - angle[out], 2.0 * np.pi)
    return angle


def dihedral_evaluate(x, k_theta, theta0, order=2):
    """Dihedral hinge E = 1/2 k_theta (theta - theta0)^2 of a batch of hinges.

    Parameters
    ----------
    x : array_like, shape (n, 4, 3)
        Hinge nodes (a, b, c, d), in units of length.
    k_theta : float or array_like, shape (n,)
        Hinge stiffness (energy / radian^2).
    theta0 : float or array_like, shape (n,)
        Rest angles (radians, same convention as :func:`dihedral_angle`).
    order : {0, 1, 2}, optional
        Highest derivative to compute.

    Returns
    -------
    e : ndarray, shape (n,)
        Energies, with theta - theta0 wrapped into (-pi, pi] (so a hinge is never more
        than pi away from its rest angle; the energy jumps where the difference crosses pi).
    g : ndarray, shape (n, 12) or None
        Gradients with respect to ``x.reshape(n, 12)``; None if ``order < 1``.
    H : ndarray, shape (n, 12, 12) or None
        Hessians; None if ``order < 2``. Finite for flat and for nearly closed hinges.

    Raises
    ------
    DegenerateElementError
        For hinges with a zero-area triangle or non-finite coordinates.

    Examples
    --------
    >>> valley = [[[0.5, -1, 0], [0, 0, 0], [1, 0, 0], [0.5, 0, -1]]]
    >>> e, g, H = dihedral_evaluate(valley, k_theta=2.0, theta0=0.0)
    >>> bool(np.isclose(e[0], (np.pi / 2) ** 2))
    True
    """

    x = _as_batch(x, 4)
    k = _per_element(k_theta, len(x), "k_theta")
    theta0 = _per_element(theta0, len(x), "theta0")

    def energy_of_theta(geo, rows):
        delta = _wrap(geo.theta - theta0[rows])
        return 0.5 * k[rows] * delta**2, k[rows] * delta, k[rows]

    return _evaluate(x, order, energy_of_theta)


def paper_energy(x, C, offset=1.1):
    """Energies, shape (n,), of :func:`paper_evaluate`."""
    return paper_evaluate(x, C, order=0, offset=offset)[0]


def paper_gradient(x, C, offset=1.1):
    """Gradients, shape (n, 12), of :func:`paper_evaluate`."""
    return paper_evaluate(x, C, order=1, offset=offset)[1]


def paper_hessian(x, C, offset=1.1):
    """Hessians, shape (n, 12, 12), of :func:`paper_evaluate`."""
    return paper_evaluate(x, C, order=2, offset=offset)[2]


def dihedral_energy(x, k_theta, theta0):
    """Energies, shape (n,), of :func:`dihedral_evaluate`."""
    return dihedral_evaluate(x, k_theta, theta0, order=0)[0]


def dihedral_gradient(x, k_theta, theta0):
    """Gradients, shape (n, 12), of :func:`dihedral_evaluate`."""
    return dihedral_evaluate(x, k_theta, theta0, order=1)[1]


def dihedral_hessian(x, k_theta, theta0):
    """Hessians, shape (n, 12, 12), of :func:`dihedral_evaluate`."""
    return dihedral_evaluate(x, k_theta, theta0, order=2)[2]
