"""Goal surfaces of the shaping protocol: a sheet placed on a cylinder, a sphere cap, a saddle.

Placement convention (docs/model.md), the same for every goal: the goal opens towards +z and
the middle of the sheet's (x, y) bounding box goes to the goal's symmetry point.

- Cylinder: its axis is the x axis and the arc of the (y, z) profile is
  ``R (sin phi, -cos phi)`` for ``|phi| <= angle / 2``, i.e. symmetric about the z axis,
  lowest point at ``(0, -R)``. The sheet is wrapped isometrically (:func:`wrap_on_cylinder`);
  :func:`goal_profile` gives the placed rows.
- Sphere: centre at the origin, lowest point ``(0, 0, -R)`` (:func:`wrap_on_sphere`).
- Saddle: ``z = c (x^2 - y^2)``, saddle point at the origin (:func:`wrap_on_saddle`).

The sphere and saddle maps are geodesic polar maps: a node at planar distance r from the
middle in direction u ends at geodesic distance r from the symmetry point, along the geodesic
that leaves it in direction u. Distances from the middle are kept exactly; lengths across the
rays shrink on the sphere (by sin(r / R) / (r / R)) and grow on the saddle (negative Gaussian
curvature -4 c^2 at the saddle point). Each goal is bounded by the placed sheet, and
:func:`sphere_cap_foot` and :func:`saddle_foot` give the nearest points of the bounded goal
(the distance to the cylinder's arc is :func:`springfem.protocols.eta.arc_distance`).

Shapes: ``points2d`` (N, 2) or (N, 3) flat positions (a third column is ignored); ``x``
(N, 3) positions, units of length.
"""

import numpy as np

from springfem.analysis.geometry import as_points

__all__ = [
    "wrap_on_cylinder",
    "goal_profile",
    "wrap_on_sphere",
    "wrap_on_saddle",
    "sphere_cap_foot",
    "saddle_foot",
    "goal_mesh",
]


def wrap_on_cylinder(points2d, angle):
    """Wrap flat positions isometrically onto a cylinder whose axis is the x axis.

    Parameters
    ----------
    points2d : ndarray, shape (N, 2) or (N, 3)
        Flat positions ``(x, y)``; a third column (z) is ignored.
    angle : float
        Angle (radians, ``0 < angle``) subtended by the wrapped sheet; the y extent ``W``
        of the points maps onto an arc of that angle, so ``R = W / angle``.

    Returns
    -------
    x3d : ndarray, shape (N, 3)
        ``(x, R sin phi, -R cos phi)`` with ``phi = (y - y_mid) / R`` and ``y_mid`` the middle
        of the y range: x is unchanged, arc length along y is preserved, every node is at
        distance R from the x axis, and the arc is symmetric about the z axis with its lowest
        point at ``z = -R`` (the placement of :func:`goal_profile`).
    R : float
        Cylinder radius (units of length).

    Examples
    --------
    >>> x3d, R = wrap_on_cylinder(np.array([[0.0, 0.0], [0.0, np.pi]]), np.pi)
    >>> float(R), (np.round(x3d, 12) + 0.0).tolist()
    (1.0, [[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    """
    p = np.asarray(points2d, dtype=float)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"points2d must have shape (N, 2) or (N, 3), got {p.shape}")
    if not angle > 0:
        raise ValueError("angle must be positive")
    y = p[:, 1]
    width = y.max() - y.min()
    if not width > 0:
        raise ValueError("the points have no extent along y")
    R = width / angle
    phi = (y - 0.5 * (y.max() + y.min())) / R
    return np.stack([p[:, 0], R * np.sin(phi), -R * np.cos(phi)], axis=1), float(R)


def goal_profile(n_rows, R, angle):
    """Equally spaced points along the goal arc, in the placement of :func:`wrap_on_cylinder`.

    Returns
    -------
    ndarray, shape (n_rows, 2)
        ``R (sin phi_k, -cos phi_k)`` in the (y, z) plane, ``phi_k`` from ``-angle / 2`` to
        ``angle / 2``; these are exactly the row positions of a wrapped lattice whose rows are
        equally spaced in y.
    """
    phi = np.linspace(-angle / 2.0, angle / 2.0, n_rows)
    return R * np.stack([np.sin(phi), -np.cos(phi)], axis=1)


def _middle(points2d):
    p = np.asarray(points2d, dtype=float)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"points2d must have shape (N, 2) or (N, 3), got {p.shape}")
    xy = p[:, :2]
    mid = 0.5 * (xy.max(axis=0) + xy.min(axis=0))
    return xy - mid


def wrap_on_sphere(points2d, R):
    """Place flat positions on a sphere by the azimuthal equidistant (geodesic polar) map.

    Parameters
    ----------
    points2d : ndarray, shape (N, 2) or (N, 3)
        Flat positions ``(x, y)``; a third column (z) is ignored.
    R : float
        Sphere radius (units of length), ``R > 0``.

    Returns
    -------
    x3d : ndarray, shape (N, 3)
        ``(R sin(theta) u, -R cos(theta))`` with ``d = (x, y) - middle`` (the middle of the
        bounding box), ``theta = |d| / R`` and ``u = d / |d|``: every node is at distance R
        from the origin and its great-circle distance from the lowest point ``(0, 0, -R)``
        is ``|d|``.
    theta_max : float
        Largest polar angle (rad, measured from the -z axis): the goal is the spherical cap
        of that angular radius (see :func:`sphere_cap_foot`).

    Raises
    ------
    ValueError
        If ``theta_max > pi / 2``: the sheet would reach beyond a hemisphere, where the map
        folds the sheet back over itself.

    Examples
    --------
    >>> x3d, tm = wrap_on_sphere(np.array([[-np.pi / 2, 0.0], [np.pi / 2, 0.0]]), 1.0)
    >>> (np.round(x3d, 12) + 0.0).tolist(), round(tm, 12)
    ([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]], 1.570796326795)
    """
    if not (np.isfinite(R) and R > 0):
        raise ValueError(f"R must be finite and positive, got {R!r}")
    d = _middle(points2d)
    r = np.hypot(d[:, 0], d[:, 1])
    theta = r / R
    theta_max = float(theta.max())
    if theta_max > np.pi / 2 * (1 + 1e-12):
        raise ValueError(f"the sheet reaches {r.max():.6g} from its middle, beyond a hemisphere "
                         f"of radius R = {R:.6g} (theta_max = {theta_max:.4g} > pi / 2): the "
                         f"curvature 1 / R must be <= pi / (2 * {r.max():.6g}) = "
                         f"{np.pi / (2 * r.max()):.6g}")
    u = np.divide(d, r[:, None], out=np.zeros_like(d), where=r[:, None] > 0)
    x3d = np.column_stack([R * np.sin(theta)[:, None] * u, -R * np.cos(theta)])
    return x3d, theta_max


def _saddle_rhs(q, w, c):
    """Geodesic acceleration on z = c (u^2 - v^2) in the (u, v) chart, arrays (N, 2)."""
    grad = 2.0 * c * np.column_stack([q[:, 0], -q[:, 1]])
    second = 2.0 * c * (w[:, 0] ** 2 - w[:, 1] ** 2)  # w . Hess f . w
    return -grad * (second / (1.0 + np.einsum("ni,ni->n", grad, grad)))[:, None]


def wrap_on_saddle(points2d, c, steps=256):
    """Place flat positions on the saddle z = c (x^2 - y^2) by the geodesic polar map.

    Parameters
    ----------
    points2d : ndarray, shape (N, 2) or (N, 3)
        Flat positions ``(x, y)``; a third column (z) is ignored.
    c : float
        Saddle coefficient (units of 1 / length), ``c > 0``: principal curvatures ``+-2 c``
        and Gaussian curvature ``-4 c^2`` at the saddle point.
    steps : int
        Fixed RK4 steps of the geodesic integration (the error is ~ (r c)^5 / steps^4).

    Returns
    -------
    x3d : ndarray, shape (N, 3)
        ``exp_0(d)``: the end of the geodesic of length ``|d|`` that leaves the saddle point
        in direction ``d = (x, y) - middle`` (the middle of the bounding box), integrated in
        the Monge chart ``(u, v, c (u^2 - v^2))`` (the tangent plane at the saddle point is
        z = 0, so ``d`` is the initial chart velocity). The exponential map of a surface of
        negative curvature never folds (Cartan-Hadamard), so any ``c > 0`` is valid.
    half_widths : ndarray, shape (2,)
        ``(max |u|, max |v|)`` of the placed nodes: the goal is the part of the saddle above
        the rectangle ``|x| <= U, |y| <= V`` (see :func:`saddle_foot`).

    Examples
    --------
    The diagonals are straight lines of the saddle; the x axis is a geodesic, the parabola
    z = c x^2 (c = 1 / 2 here), so the node at distance s along x lands where the parabola's
    arc length from 0 is s:

    >>> u = 1.5
    >>> s = (u * np.hypot(1.0, u) + np.arcsinh(u)) / 2.0
    >>> x3d, hw = wrap_on_saddle(np.array([[-s, 0.0], [s, 0.0], [1.0, 1.0], [-1, -1]]), 0.5)
    >>> np.round(x3d[1:3], 9).tolist()
    [[1.5, 0.0, 1.125], [1.0, 1.0, 0.0]]
    """
    if not (np.isfinite(c) and c > 0):
        raise ValueError(f"c must be finite and positive, got {c!r}")
    w = _middle(points2d)  # chart velocity over t in [0, 1]: the geodesic has length |d|
    q = np.zeros_like(w)
    h = 1.0 / int(steps)
    for _ in range(int(steps)):  # classical RK4 on (q, w), vectorised over the nodes
        k1q, k1w = w, _saddle_rhs(q, w, c)
        k2q, k2w = w + 0.5 * h * k1w, _saddle_rhs(q + 0.5 * h * k1q, w + 0.5 * h * k1w, c)
        k3q, k3w = w + 0.5 * h * k2w, _saddle_rhs(q + 0.5 * h * k2q, w + 0.5 * h * k2w, c)
        k4q, k4w = w + h * k3w, _saddle_rhs(q + h * k3q, w + h * k3w, c)
        q = q + h / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q)
        w = w + h / 6.0 * (k1w + 2 * k2w + 2 * k3w + k4w)
    x3d = np.column_stack([q, c * (q[:, 0] ** 2 - q[:, 1] ** 2)])
    return x3d, np.abs(q).max(axis=0)


def sphere_cap_foot(x, R, theta_max):
    """Nearest points of the spherical cap of :func:`wrap_on_sphere`.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Points.
    R : float
        Sphere radius (centre at the origin).
    theta_max : float
        Angular radius of the cap about the -z axis (rad, at most pi).

    Returns
    -------
    ndarray, shape (N, 3)
        For a point whose polar angle (from -z) is ``<= theta_max``, its radial projection
        ``R x / |x|``; otherwise the nearest point of the cap's rim circle, the rim point at
        the point's azimuth. Exact.

    Examples
    --------
    >>> sphere_cap_foot(np.array([[0.0, 0.0, -3.0], [0.0, 2.0, 0.0]]), 1.0, np.pi / 2).tolist()
    [[0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]
    """
    x = as_points(x)
    rho = np.hypot(x[:, 0], x[:, 1])
    theta = np.arctan2(rho, -x[:, 2])
    r = np.linalg.norm(x, axis=1)
    radial = R * np.divide(x, r[:, None], out=np.tile([0.0, 0.0, -1.0], (len(x), 1)),
                           where=r[:, None] > 0)
    az = np.divide(x[:, :2], rho[:, None], out=np.tile([1.0, 0.0], (len(x), 1)),
                   where=rho[:, None] > 0)
    rim = np.column_stack([R * np.sin(theta_max) * az, np.full(len(x), -R * np.cos(theta_max))])
    return np.where((theta <= theta_max)[:, None], radial, rim)


def saddle_foot(x, c, half_widths, iters=60):
    """Nearest points of the saddle patch z = c (u^2 - v^2), ``|u| <= U``, ``|v| <= V``.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Points.
    c : float
        Saddle coefficient.
    half_widths : (float, float)
        ``(U, V)``, the patch's half extents in x and y.
    iters : int
        Largest number of Newton iterations.

    Returns
    -------
    ndarray, shape (N, 3)
        The minimiser of ``|x - S(u, v)|`` over the patch. Start: the nearest point of a
        17 x 17 grid of the patch (this picks the right basin when a point has several local
        nearest points); then projected Newton in (u, v) (Gauss-Newton where the Hessian is
        not positive definite; a coordinate at its bound with the gradient pushing outwards
        is held), steps capped at the grid spacing, until the step is below 1e-14 of the
        patch size.

    Examples
    --------
    >>> p = saddle_foot(np.array([[0.3, -0.2, 1.0], [5.0, 0.0, 0.0]]), 0.1, (1.0, 1.0))
    >>> d = np.array([[0.3, -0.2, 1.0]]) - p[:1]   # along the normal (-2 c u, 2 c v, 1)
    >>> bool(np.linalg.norm(np.cross(d[0], [-0.2 * p[0, 0], 0.2 * p[0, 1], 1.0])) < 1e-12)
    True
    >>> np.round(p[1], 12).tolist()
    [1.0, 0.0, 0.1]
    """
    x = as_points(x)
    U, V = (float(h) for h in half_widths)
    n = 17
    gu, gv = np.meshgrid(np.linspace(-U, U, n), np.linspace(-V, V, n), indexing="ij")
    grid = np.column_stack([gu.ravel(), gv.ravel(), c * (gu.ravel() ** 2 - gv.ravel() ** 2)])
    d2 = (np.einsum("ni,ni->n", x, x)[:, None] - 2.0 * x @ grid.T
          + np.einsum("gi,gi->g", grid, grid)[None, :])
    q = grid[np.argmin(d2, axis=1), :2].copy()
    lo, hi = np.array([-U, -V]), np.array([U, V])
    cap = 2.0 * np.array([U, V]) / (n - 1)
    for _ in range(int(iters)):
        u, v = q[:, 0], q[:, 1]
        fu, fv = 2.0 * c * u, -2.0 * c * v
        h = x[:, 2] - c * (u * u - v * v)
        g = -np.column_stack([x[:, 0] - u + fu * h, x[:, 1] - v + fv * h])  # grad 1/2 |x - S|^2
        Huu, Hvv, Huv = 1.0 + fu * fu - 2.0 * c * h, 1.0 + fv * fv + 2.0 * c * h, fu * fv
        gn = (Huu <= 0) | (Huu * Hvv - Huv * Huv <= 0)
        Huu, Hvv = np.where(gn, 1.0 + fu * fu, Huu), np.where(gn, 1.0 + fv * fv, Hvv)
        held = ((q <= lo) & (g > 0)) | ((q >= hi) & (g < 0))
        g = np.where(held, 0.0, g)
        Huv = np.where(held.any(axis=1), 0.0, Huv)
        Huu, Hvv = np.where(held[:, 0], 1.0, Huu), np.where(held[:, 1], 1.0, Hvv)
        det = Huu * Hvv - Huv * Huv
        step = -np.column_stack([Hvv * g[:, 0] - Huv * g[:, 1], Huu * g[:, 1] - Huv * g[:, 0]])
        step /= det[:, None]
        step = np.clip(step, -cap, cap)
        q_new = np.clip(q + step, lo, hi)
        moved = np.abs(q_new - q).max()
        q = q_new
        if moved <= 1e-14 * max(U, V):
            break
    return np.column_stack([q, c * (q[:, 0] ** 2 - q[:, 1] ** 2)])


def _grid(f, s, t):
    """Triangles over the parameter grid ``s`` x ``t`` of ``f(S, T) -> (..., 3)``."""
    S, T = np.meshgrid(s, t, indexing="ij")
    points = f(S, T).reshape(-1, 3)
    m, n = len(s), len(t)
    k = np.arange(m * n).reshape(m, n)
    a, b, c, d = k[:-1, :-1], k[1:, :-1], k[1:, 1:], k[:-1, 1:]
    triangles = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                                np.stack([a, c, d], -1).reshape(-1, 3)])
    return points, triangles


def goal_mesh(goal, x_start, n=32):
    """A triangulation of the bounded goal surface, in the placement of this module.

    Parameters
    ----------
    goal : dict
        ``surface`` (``"cylinder"``, ``"sphere"`` or ``"saddle"``) and its sizes, as
        :func:`springfem.protocols.shape.goal_start` gives them: ``R`` and ``angle``
        (cylinder), ``R`` and ``theta_max`` (sphere), ``curvature`` and ``half_widths``
        (saddle).
    x_start : ndarray, shape (N, 3)
        The sheet placed on the goal; the cylinder spans its x range.
    n : int
        Grid points along each parameter direction.

    Returns
    -------
    points : ndarray, shape (M, 3)
        On the goal (units of length).
    triangles : ndarray, shape (T, 3)
        Indices into ``points``.

    Examples
    --------
    >>> x = np.array([[0.0, 0.0, -1.0], [2.0, 0.0, -1.0]])
    >>> p, t = goal_mesh({"surface": "cylinder", "R": 1.0, "angle": np.pi}, x, n=5)
    >>> p.shape, t.shape, bool(np.allclose(np.hypot(p[:, 1], p[:, 2]), 1.0))
    ((25, 3), (32, 3), True)
    """
    surface = goal["surface"]
    if surface == "cylinder":
        R, half = goal["R"], goal["angle"] / 2.0
        x = np.asarray(x_start, dtype=float)[:, 0]
        return _grid(lambda u, phi: np.stack([u, R * np.sin(phi), -R * np.cos(phi)], -1),
                     np.linspace(x.min(), x.max(), n), np.linspace(-half, half, n))
    if surface == "sphere":
        R = goal["R"]
        return _grid(lambda th, ps: R * np.stack([np.sin(th) * np.cos(ps),
                                                  np.sin(th) * np.sin(ps), -np.cos(th)], -1),
                     np.linspace(0.0, goal["theta_max"], n), np.linspace(0.0, 2 * np.pi, n))
    if surface == "saddle":
        c, (U, V) = goal["curvature"], goal["half_widths"]
        return _grid(lambda u, v: np.stack([u, v, c * (u * u - v * v)], -1),
                     np.linspace(-U, U, n), np.linspace(-V, V, n))
    raise ValueError(f"unknown goal surface {surface!r}")
