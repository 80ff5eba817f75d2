"""Geometry of triangulated sheets: curvature, rigid alignment, mid-planes and the shaping error.

Pure, vectorised functions over numpy arrays; nothing here knows about energies or solvers.
Shapes used throughout:

- ``x`` : (N, 3) float, node positions (units of length, the lattice spacing ``a`` unless
  said otherwise);
- ``triangles`` : (T, 3) int, node indices, consistently oriented;
- ``hinges`` : (H, 4) int, rows ``(a, b, c, d)`` with shared edge ``b-c``, triangle 1 =
  ``(a, b, c)`` and triangle 2 = ``(d, c, b)``, both consistently oriented.

The shaping protocol (docs/model.md) uses :func:`fit_midplane`, :func:`area_per_node`,
:func:`wrap_on_cylinder`, :func:`row_profile`, :func:`align_to_arc` and :func:`eta`. All of
them share one placement of the goal cylinder: its axis is the x axis and the arc of the
(y, z) profile is ``R (sin phi, -cos phi)`` for ``|phi| <= angle / 2``, i.e. symmetric about
the z axis, lowest point at ``(0, -R)``, opening towards +z.
"""

import numpy as np
from scipy.optimize import least_squares, minimize

from springfem.lattices import boundary_nodes

__all__ = [
    "angular_deficit",
    "boundary_nodes",
    "dihedral_angles",
    "mean_curvature",
    "kabsch",
    "align",
    "ipr",
    "dihedral_change_ipr",
    "fit_midplane",
    "projected_area",
    "area_per_node",
    "wrap_on_cylinder",
    "goal_profile",
    "row_profile",
    "arc_distance",
    "align_to_arc",
    "eta",
    "ETA_DISTANCES",
    "ETA_FITS",
    "wrap_on_sphere",
    "wrap_on_saddle",
    "sphere_cap_foot",
    "saddle_foot",
    "align_to_surface",
    "surface_eta",
    "quadric_curvatures",
]


# --------------------------------------------------------------------------- helpers


def _as_points(x, d=3):
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != d:
        raise ValueError(f"expected an array of shape (n, {d}), got {x.shape}")
    return x


def _as_triangles(triangles):
    t = np.asarray(triangles)
    if t.ndim != 2 or t.shape[1] != 3 or not np.issubdtype(t.dtype, np.integer):
        raise ValueError(f"triangles must be an int array of shape (T, 3), got {t.shape}")
    return t


def _corner_geometry(x, triangles):
    """Edge vectors and corner angles of every triangle.

    Returns ``e`` (T, 3, 3), where ``e[:, k]`` is the edge opposite corner k, running from
    corner k+1 to corner k+2, and ``angles`` (T, 3), the interior angle at each corner.
    """
    p = x[triangles]  # (T, 3, 3): corner, xyz
    e = np.roll(p, -2, axis=1) - np.roll(p, -1, axis=1)  # p[k+2] - p[k+1]
    u = np.roll(p, -1, axis=1) - p  # corner k -> k+1
    v = np.roll(p, -2, axis=1) - p  # corner k -> k+2
    cross = np.linalg.norm(np.cross(u, v), axis=-1)
    angles = np.arctan2(cross, np.einsum("tki,tki->tk", u, v))
    return e, angles


def _scatter(index, values, n):
    """Sum rows of ``values`` (m, d) into an (n, d) array at rows ``index`` (m,)."""
    return np.stack([np.bincount(index, values[:, i], minlength=n)
                     for i in range(values.shape[1])], axis=1)


# --------------------------------------------------------------------------- curvature


def angular_deficit(x, triangles):
    """Angular deficit (discrete Gaussian curvature times area) at every node.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Node positions.
    triangles : ndarray of int, shape (T, 3)
        Triangle node indices (orientation does not matter).

    Returns
    -------
    deficit : ndarray, shape (N,)
        ``2 pi - sum`` of the triangle angles at each interior node, in radians: positive at
        apexes (cone-like), negative at saddles, 0 where the sheet is locally flat. Boundary
        nodes get NaN: the interior deficit is meaningless there, and NaN keeps them out of
        any sum or plot by accident (use ``np.nansum`` or ``deficit[~boundary]``).
    boundary : ndarray of bool, shape (N,)
        Nodes on an edge with a single triangle (see :func:`boundary_nodes`).

    Notes
    -----
    On a closed surface the deficits sum to ``2 pi chi`` (Gauss-Bonnet, ``chi = 2`` for a
    sphere).

    Examples
    --------
    >>> x = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float)
    >>> d, b = angular_deficit(x, np.array([[0, 1, 2]]))
    >>> bool(np.isnan(d).all()), b.tolist()
    (True, [True, True, True])
    """
    x = _as_points(x)
    t = _as_triangles(triangles)
    _, angles = _corner_geometry(x, t)
    total = np.bincount(t.ravel(), weights=angles.ravel(), minlength=len(x))
    boundary = boundary_nodes(t, len(x))
    deficit = 2.0 * np.pi - total
    deficit[boundary] = np.nan
    return deficit, boundary


def dihedral_angles(x, hinges):
    """Signed dihedral angle of every hinge.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Node positions.
    hinges : ndarray of int, shape (H, 4)
        Hinge rows ``(a, b, c, d)``: shared edge ``b-c``, triangles ``(a, b, c)`` and
        ``(d, c, b)``.

    Returns
    -------
    theta : ndarray, shape (H,)
        ``atan2((n1 x n2) . e, n1 . n2)`` in radians, in (-pi, pi], with ``n1``, ``n2`` the
        triangle normals and ``e`` the unit vector along ``c - b``; 0 when flat. Computed by
        :func:`springfem.elements.hinges.dihedral_angle`, the same function the hinge energy
        uses.
    """
    from springfem.elements.hinges import dihedral_angle  # elements sit below geometry

    x = _as_points(x)
    h = np.asarray(hinges)
    if h.ndim != 2 or h.shape[1] != 4:
        raise ValueError(f"hinges must have shape (H, 4), got {h.shape}")
    return np.asarray(dihedral_angle(x[h]), dtype=float)


def _mixed_area(e, angles, cot, tri_area, triangles, n_nodes):
    """Mixed Voronoi/barycentric area per node (Meyer et al. 2003, figure 4)."""
    l2 = np.einsum("tki,tki->tk", e, e)  # squared length of the edge opposite corner k
    # Voronoi part at corner k: edges k-(k+1) (opposite k+2) and k-(k+2) (opposite k+1).
    voronoi = (np.roll(l2, -2, axis=1) * np.roll(cot, -2, axis=1)
               + np.roll(l2, -1, axis=1) * np.roll(cot, -1, axis=1)) / 8.0
    obtuse = angles > np.pi / 2
    any_obtuse = obtuse.any(axis=1, keepdims=True)
    area = np.where(any_obtuse, np.where(obtuse, 0.5, 0.25) * tri_area[:, None], voronoi)
    return np.bincount(triangles.ravel(), weights=area.ravel(), minlength=n_nodes)


def mean_curvature(x, triangles):
    """Discrete mean curvature at every node from the cotangent Laplacian.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Node positions.
    triangles : ndarray of int, shape (T, 3)
        Triangle node indices, consistently oriented (they define the normals).

    Returns
    -------
    H : ndarray, shape (N,)
        Mean curvature (units of 1 / length): ``|L x_i| / 2`` with
        ``L x_i = 1 / (2 A_i) sum_j (cot alpha_ij + cot beta_ij) (x_j - x_i)`` the cotangent
        Laplacian and ``A_i`` the mixed Voronoi/barycentric area (Meyer, Desbrun, Schroeder
        and Barr 2003). Sign: positive when the surface bends away from the node normal
        ``n_i`` (area-weighted average of the triangle normals), i.e. ``H_i`` has the sign of
        ``-(L x_i) . n_i``; a sphere with outward-oriented triangles has ``H = +1 / R``, a
        cylinder ``+-1 / (2 R)``. Boundary nodes get NaN (the cotangent formula needs a
        closed fan of triangles).

    Examples
    --------
    >>> x = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float)
    >>> t = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]])
    >>> float(mean_curvature(x, t)[0])
    0.0
    """
    x = _as_points(x)
    t = _as_triangles(triangles)
    n = len(x)
    e, angles = _corner_geometry(x, t)
    cot = 1.0 / np.tan(angles)
    # The edge opposite corner k runs p[k+1] -> p[k+2]: it pulls p[k+1] along +e, p[k+2] along -e.
    contrib = (cot[..., None] * e).reshape(-1, 3)
    lap = _scatter(np.roll(t, -1, axis=1).ravel(), contrib, n)
    lap -= _scatter(np.roll(t, -2, axis=1).ravel(), contrib, n)
    fn = np.cross(x[t[:, 1]] - x[t[:, 0]], x[t[:, 2]] - x[t[:, 0]])  # 2 * area * unit normal
    area = _mixed_area(e, angles, cot, 0.5 * np.linalg.norm(fn, axis=1), t, n)
    normal = _scatter(t.ravel(), np.repeat(fn, 3, axis=0), n)
    boundary = boundary_nodes(t, n)
    with np.errstate(invalid="ignore", divide="ignore"):
        lap /= 2.0 * area[:, None]
        H = -np.sign(np.einsum("ni,ni->n", lap, normal)) * np.linalg.norm(lap, axis=1) / 2.0 + 0.0
    H[boundary] = np.nan
    return H


# --------------------------------------------------------------------------- rigid motions


def kabsch(x, y, weights=None, reflection=False):
    """Best rigid motion ``R x + t`` onto ``y`` in the weighted least-squares sense.

    Parameters
    ----------
    x, y : ndarray, shape (n, d)
        Corresponding point sets, ``d`` = 2 or 3 (any ``d >= 1`` works).
    weights : ndarray, shape (n,), optional
        Non-negative weights, default all 1.
    reflection : bool, default False
        If False, ``R`` is a proper rotation (``det R = +1``). If True, ``R`` may also be an
        improper orthogonal matrix (``det R = -1``) when a reflection fits better.

    Returns
    -------
    R : ndarray, shape (d, d)
        Orthogonal matrix; the aligned points are ``x @ R.T + t``.
    t : ndarray, shape (d,)
        Translation.
    rmsd : float
        Weighted root-mean-square distance ``sqrt(sum w |R x + t - y|^2 / sum w)`` after
        alignment.

    Examples
    --------
    >>> x = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    >>> R, t, rmsd = kabsch(x, x[:, ::-1] * [-1, 1] + 3.0)
    >>> np.allclose(R, [[0, -1], [1, 0]]), np.allclose(t, 3.0), rmsd < 1e-12
    (True, True, True)
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.ndim != 2 or x.shape != y.shape:
        raise ValueError(f"x and y must have the same shape (n, d), got {x.shape}, {y.shape}")
    w = np.ones(len(x)) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (len(x),) or np.any(w < 0) or not w.sum() > 0:
        raise ValueError("weights must be non-negative, shape (n,), with a positive sum")
    xc = w @ x / w.sum()
    yc = w @ y / w.sum()
    cov = (x - xc).T @ (w[:, None] * (y - yc))
    U, _, Vt = np.linalg.svd(cov)
    D = np.ones(x.shape[1])
    if not reflection and np.linalg.det(Vt.T @ U.T) < 0:
        D[-1] = -1.0
    R = Vt.T @ (D[:, None] * U.T)
    t = yc - R @ xc
    res = x @ R.T + t - y
    rmsd = float(np.sqrt(w @ np.einsum("ni,ni->n", res, res) / w.sum()))
    return R, t, rmsd


def align(x, y, weights=None, reflection=False):
    """Move ``x`` rigidly onto ``y``; see :func:`kabsch`.

    Returns
    -------
    x_aligned : ndarray, shape (n, d)
        ``x @ R.T + t``.
    """
    R, t, _ = kabsch(x, y, weights=weights, reflection=reflection)
    return np.asarray(x, dtype=float) @ R.T + t


# --------------------------------------------------------------------------- localisation


def ipr(psi):
    """Inverse participation ratio ``1 / sum psi_i^4`` of ``psi`` normalised to unit norm.

    Parameters
    ----------
    psi : array_like, shape (H,)
        A change per element, e.g. of each hinge's dihedral angle (any scale).

    Returns
    -------
    float
        Between 1 (one element carries everything) and ``H`` (spread evenly).

    Raises
    ------
    ValueError
        If ``psi`` is all zero (no change) or not finite.

    Examples
    --------
    >>> ipr([0.0, 3.0, 0.0]), ipr([1.0, -1.0, 1.0, -1.0])
    (1.0, 4.0)
    """
    p = np.asarray(psi, dtype=float).ravel()
    if not np.all(np.isfinite(p)):
        raise ValueError("ipr: psi must be finite")
    s = p @ p
    if s == 0:
        raise ValueError("ipr: psi is all zero, the participation ratio is undefined")
    q = p * p / s
    return float(1.0 / (q @ q))


def dihedral_change_ipr(x0, x1, hinges, atol=1e-12):
    """IPR of the change of the hinges' dihedral angles between two configurations.

    Parameters
    ----------
    x0, x1 : ndarray, shape (N, 3)
        Node positions before and after.
    hinges : ndarray of int, shape (H, 4)
        Hinge rows, see :func:`dihedral_angles`.
    atol : float, default 1e-12
        Changes with ``|psi_i| <= atol`` (radians) are round-off and set to exactly 0, so a
        rigid motion counts as no change rather than as a random IPR of noise.

    Returns
    -------
    ipr : float
        :func:`ipr` of ``psi``.
    psi : ndarray, shape (H,)
        Raw (not normalised) change ``theta(x1) - theta(x0)`` in radians, wrapped to
        [-pi, pi), round-off zeroed; divide by ``np.linalg.norm(psi)`` for the normalised vector.

    Raises
    ------
    ValueError
        If no dihedral angle changed by more than ``atol``.
    """
    psi = dihedral_angles(x1, hinges) - dihedral_angles(x0, hinges)
    psi = (psi + np.pi) % (2.0 * np.pi) - np.pi
    psi[np.abs(psi) <= atol] = 0.0
    return ipr(psi), psi


# --------------------------------------------------------------------------- planes and areas


def fit_midplane(x):
    """Least-squares plane through a point cloud (SVD of the centred positions).

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Node positions.

    Returns
    -------
    centroid : ndarray, shape (3,)
        Mean position, a point of the plane.
    normal : ndarray, shape (3,)
        Unit normal: the direction of least variance. Oriented so that its z component is
        positive (if the z component is 0, its largest component is positive).
    basis : ndarray, shape (3, 2)
        Orthonormal in-plane directions (columns, largest variance first), with
        ``basis[:, 0] x basis[:, 1] = normal``.

    Examples
    --------
    >>> c, n, b = fit_midplane(np.array([[0, 0, 1], [2, 0, 1], [0, 1, 1], [2, 1, 1.0]]))
    >>> c.tolist(), n.tolist()
    ([1.0, 0.5, 1.0], [0.0, 0.0, 1.0])
    """
    x = _as_points(x)
    centroid = x.mean(axis=0)
    _, _, Vt = np.linalg.svd(x - centroid, full_matrices=True)
    normal = Vt[2]
    ref = normal[2] if abs(normal[2]) > 1e-12 else normal[np.argmax(np.abs(normal))]
    if ref < 0:
        normal = -normal
    b0 = Vt[0]
    b1 = np.cross(normal, b0)
    return centroid, normal + 0.0, np.stack([b0, b1], axis=1)


def projected_area(x, triangles, normal=None):
    """Area of the triangulation projected on a plane.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Node positions.
    triangles : ndarray of int, shape (T, 3)
        Triangle node indices, consistently oriented.
    normal : ndarray, shape (3,), optional
        Normal of the projection plane; default the mid-plane of :func:`fit_midplane`.

    Returns
    -------
    float
        ``|sum_t (n . ((x_b - x_a) x (x_c - x_a))) / 2|``: the signed projected areas summed,
        so triangles that fold over cancel and the result is the area of the sheet's shadow
        on the plane (for a sheet whose projection does not overlap itself). Needs
        consistently oriented triangles.
    """
    x = _as_points(x)
    t = _as_triangles(triangles)
    n = fit_midplane(x)[1] if normal is None else np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    fn = np.cross(x[t[:, 1]] - x[t[:, 0]], x[t[:, 2]] - x[t[:, 0]])
    return float(abs(np.sum(fn @ n)) / 2.0)


def area_per_node(x, triangles, normal=None):
    """Projected area (see :func:`projected_area`) divided by the number of nodes N.

    Returns
    -------
    float
        Units of length^2. For a flat patch of an equilateral lattice of spacing ``a`` this
        is ``a^2`` times a number fixed by the patch's shape; it tends to ``sqrt(3) / 2 a^2``
        for large patches.
    """
    return projected_area(x, triangles, normal=normal) / len(x)


# --------------------------------------------------------------------------- shaping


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


def row_profile(x, rows):
    """Average the nodes of each row into one (y, z) point.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Node positions.
    rows : ndarray of int, shape (N,)
        Row index of each node (the lattice's ``row`` point data).

    Returns
    -------
    ndarray, shape (n_rows, 2)
        Mean (y, z) of the nodes of each row, ordered by increasing row index (only the rows
        that occur).

    Examples
    --------
    >>> x = np.array([[0, 0, 0], [1, 0, 2], [0, 1, 1], [1, 1, 1.0]])
    >>> row_profile(x, np.array([0, 0, 1, 1])).tolist()
    [[0.0, 1.0], [1.0, 1.0]]
    """
    x = _as_points(x)
    rows = np.asarray(rows)
    if rows.shape != (len(x),):
        raise ValueError(f"rows must have shape ({len(x)},), got {rows.shape}")
    _, inv = np.unique(rows, return_inverse=True)
    inv = inv.ravel()
    count = np.bincount(inv)
    return np.stack([np.bincount(inv, x[:, 1]) / count, np.bincount(inv, x[:, 2]) / count],
                    axis=1)


def _arc_residual(p, R, angle):
    """Signed distance to the goal arc: + outside the circle, - inside; magnitude exact."""
    half = min(angle, 2.0 * np.pi) / 2.0
    r = np.hypot(p[:, 0], p[:, 1])
    phi = np.arctan2(p[:, 0], -p[:, 1])  # 0 at the arc's lowest point (0, -R)
    ends = R * np.array([[np.sin(half), -np.cos(half)], [-np.sin(half), -np.cos(half)]])
    d_end = np.min(np.linalg.norm(p[:, None, :] - ends[None], axis=2), axis=1)
    sign = np.where(r >= R, 1.0, -1.0)
    return np.where(np.abs(phi) <= half, r - R, sign * d_end)


def arc_distance(points2d, R, angle):
    """Distance from points of the (y, z) plane to the goal arc.

    Parameters
    ----------
    points2d : ndarray, shape (n, 2)
        Points ``(y, z)``.
    R : float
        Arc radius.
    angle : float
        Angle subtended by the arc (radians; values above ``2 pi`` mean the full circle).

    Returns
    -------
    ndarray, shape (n,)
        Distance to the nearest point of the arc ``R (sin phi, -cos phi)``,
        ``|phi| <= angle / 2``: ``| |p| - R |`` when the nearest point of the full circle
        lies on the arc, otherwise the distance to the nearer end point.

    Examples
    --------
    >>> arc_distance(np.array([[0.0, -2.0], [0.0, 0.0], [0.0, 1.0]]), 1.0, np.pi).tolist()
    [1.0, 1.0, 1.4142135623730951]
    """
    return np.abs(_arc_residual(_as_points(points2d, 2), R, angle))


def _rotate2d(p, theta):
    c, s = np.cos(theta), np.sin(theta)
    return p @ np.array([[c, -s], [s, c]]).T


#: Distances of the cylinder's eta: to the nearest point of the goal arc, or to the
#: corresponding point (where the row was placed when the sheet was wrapped).
ETA_DISTANCES = ("nearest", "corresponding")
#: Rigid fits of the cylinder's eta: minimise sum Z_i^2, or sum Z_i.
ETA_FITS = ("least-squares", "sum")

_SUM_RESTARTS = 4  # Nelder-Mead restarts of the sum fit from its own result, at most


def _check_eta_options(distance, fit):
    if distance not in ETA_DISTANCES:
        raise ValueError(f"distance must be one of {ETA_DISTANCES}, got {distance!r}")
    if fit not in ETA_FITS:
        raise ValueError(f"fit must be one of {ETA_FITS}, got {fit!r}")


def _profile_distances(moved, R, angle, goal, distance):
    """Residual rows (n, 1) signed arc distances or (n, 2) vectors to the goal points."""
    if distance == "nearest":
        return _arc_residual(moved, R, angle)[:, None]
    return moved - goal


def _sum_fit(move, residual, q0, scale, length):
    """Minimise ``sum_i |r_i(q)|`` from q0 by Nelder-Mead, restarted from its own result.

    ``sum |r_i|`` has kinks where some ``r_i = 0`` (the minimum often sits on one), which
    gradient methods handle badly; a simplex method does not need derivatives, and a restart
    with a fresh simplex (size ``scale`` in rotation and ``scale R`` in translation: ``q`` is
    (angle, ty / R, tz / R)) gets it off a ridge where it stalled. It stops when the simplex
    is within 1e-10 in q and 1e-12 relative in the sum (floored at 1e-12 ``length``).
    Returns (q, sum |r_i|), never worse than at q0. Deterministic.
    """
    def total(q):
        return float(np.sum(np.linalg.norm(residual(move(q)), axis=1)))

    q, best = np.asarray(q0, dtype=float), total(q0)
    for _ in range(_SUM_RESTARTS):
        simplex = q + np.vstack([np.zeros(3), scale * np.eye(3)])
        sol = minimize(total, q, method="Nelder-Mead",
                       options={"initial_simplex": simplex, "xatol": 1e-10,
                                "fatol": 1e-12 * max(best, length), "maxiter": 2000})
        if not sol.fun < best * (1 - 1e-12):
            break
        q, best, scale = sol.x, float(sol.fun), 0.1 * scale
    return q, best


def align_to_arc(points2d, R, angle, *, distance="nearest", fit="least-squares", goal=None):
    """Best 2D rigid alignment of a profile to the goal arc.

    Minimises ``sum_i Z_i^2`` (``fit="least-squares"``) or ``sum_i Z_i`` (``fit="sum"``)
    over rotations and translations of the (y, z) plane (no reflection). ``Z_i`` is the
    :func:`arc_distance` of point i (``distance="nearest"``: the nearest point of the arc,
    no point-to-point correspondence) or its distance to the corresponding goal point
    ``goal[i]`` (``distance="corresponding"``: where row i was placed when the sheet was
    wrapped, :func:`goal_profile`).

    Starts: the Kabsch alignment of point i onto the i-th of n equally spaced points of the arc
    (:func:`goal_profile`), the same onto the reversed arc (profile in the reverse
    orientation), and both of these rotated by pi about the arc's centroid. Each start is
    refined by ``scipy.optimize.least_squares`` over (rotation angle, ty, tz), the rotation
    about the start's centroid; the lowest cost wins (first start on ties). The sum fit
    starts from every least-squares result (the best one included, so its ``sum Z_i`` is
    never larger than the least-squares fit's) and minimises ``sum Z_i`` by Nelder-Mead,
    restarted from its own result (``sum Z_i`` has kinks where some ``Z_i = 0``).
    Deterministic.

    Parameters
    ----------
    points2d : ndarray, shape (n, 2)
        Profile points ``(y, z)``, in order along the profile.
    R, angle : float
        Goal arc, see :func:`arc_distance`.
    distance : {"nearest", "corresponding"}
    fit : {"least-squares", "sum"}
    goal : ndarray, shape (n, 2), optional
        The corresponding goal points (default ``goal_profile(n, R, angle)``).

    Returns
    -------
    aligned : ndarray, shape (n, 2)
        The moved profile.
    Z : ndarray, shape (n,)
        Distance of each aligned point to the arc (nearest) or to its goal point.

    Examples
    --------
    A copy of the goal points, rotated and shifted, is moved back onto them:

    >>> goal = goal_profile(5, 2.0, np.pi)
    >>> p = _rotate2d(goal, 0.3) + [1.0, -0.5]
    >>> [float(np.round(align_to_arc(p, 2.0, np.pi, distance=d, fit=f)[1].max(), 8))
    ...  for d in ETA_DISTANCES for f in ETA_FITS]
    [0.0, 0.0, 0.0, 0.0]
    """
    _check_eta_options(distance, fit)
    p = _as_points(points2d, 2)
    arc = goal_profile(len(p), R, angle)
    goal = arc if goal is None else _as_points(goal, 2)
    if goal.shape != p.shape:
        raise ValueError(f"goal must have shape {p.shape}, got {goal.shape}")
    gc = arc.mean(axis=0)

    def residual(moved):
        return _profile_distances(moved, R, angle, goal, distance)

    starts = []
    for target in (arc, arc[::-1]):
        s = align(p, target)
        starts += [s, 2.0 * gc - s]  # the second: rotated by pi about gc
    fitted = []
    for s in starts:
        c = s.mean(axis=0)

        def move(q, s=s, c=c):
            return _rotate2d(s - c, q[0]) + c + R * q[1:]

        sol = least_squares(lambda q, move=move: residual(move(q)).ravel(), np.zeros(3),
                            xtol=1e-14, ftol=1e-14, gtol=1e-14)
        fitted.append((move, sol.x, float(np.sum(residual(move(sol.x)) ** 2))))
    if fit == "least-squares":
        move, q, _ = min(fitted, key=lambda f: f[2])  # first on ties
    else:
        distinct = []  # starts whose least-squares fits coincide need one sum fit only
        for move, q, _ in fitted:
            if all(np.max(np.abs(move(q) - m(r))) > 1e-6 * R for m, r in distinct):
                distinct.append((move, q))
        runs = [(move,) + _sum_fit(move, residual, q, 1e-2, 1e-3 * R) for move, q in distinct]
        move, q, _ = min(runs, key=lambda f: f[2])
    moved = move(q)
    return moved, np.linalg.norm(residual(moved), axis=1)


def eta(x_shaped, x_flat, rows, R, angle, *, distance="nearest", fit="least-squares"):
    """Shaping error eta of a cylinder (docs/model.md).

    Both relaxed sheets are reduced to a (y, z) profile by :func:`row_profile` (the mean (y, z)
    of the nodes of each row: "averaging along x", the rows being the lines of constant y of
    the flat lattice). Each profile is aligned to the goal arc independently by
    :func:`align_to_arc` (best 2D rotation + translation, no reflection), and
    ``eta = sum Z_i^2 / sum Z0_i^2``. The default (``distance="nearest"``,
    ``fit="least-squares"``): ``Z_i`` is the distance of aligned point i to the nearest point
    of the arc (end points included), the alignment minimises ``sum Z_i^2``. The reference
    study's wording reads differently, and is offered too: ``distance="corresponding"``
    measures each row point's distance to the goal point it was placed at when wrapped
    (:func:`goal_profile`, row i at the i-th of n equally spaced arc points), and
    ``fit="sum"`` aligns so that ``sum Z_i`` (not ``sum Z_i^2``) is minimal.

    Parameters
    ----------
    x_shaped : ndarray, shape (N, 3)
        Relaxed shaped sheet (wrapped on the goal cylinder, then relaxed), in a frame where its
        rows run along x (as built: cylinder axis along x).
    x_flat : ndarray, shape (N, 3)
        Relaxed flat sheet, same nodes and same frame convention.
    rows : ndarray of int, shape (N,)
        Row index of each node.
    R, angle : float
        Goal arc: radius and subtended angle (see :func:`wrap_on_cylinder`).
    distance : {"nearest", "corresponding"}
    fit : {"least-squares", "sum"}

    Returns
    -------
    dict
        ``eta`` (float; NaN if ``sum Z0^2 = 0``), ``Z`` and ``Z0`` (n_rows,) the distances of
        the shaped and flat profiles, ``profile`` and ``profile0`` (n_rows, 2) the aligned
        profiles, ``distance`` and ``fit``. eta near 0: shape kept; near 1: the sheet sprang
        back flat; exactly 1 when both sheets are the same.

    Notes
    -----
    Only the (y, z) coordinates of the row means are used, so a residual 3D rotation of a sheet
    about the y or z axis shows up only at second order (and as a translation at first order);
    rotations about x and all translations are removed by the alignment. For a given
    alignment, the corresponding point is never nearer than the nearest one, so the
    corresponding reading's minimal sums are never smaller; eta is a ratio of two such sums
    and can move either way.
    """
    _check_eta_options(distance, fit)
    opts = {"distance": distance, "fit": fit}
    profile, Z = align_to_arc(row_profile(x_shaped, rows), R, angle, **opts)
    profile0, Z0 = align_to_arc(row_profile(x_flat, rows), R, angle, **opts)
    den = float(Z0 @ Z0)
    value = float(Z @ Z) / den if den > 0 else float("nan")
    return {"eta": value, "Z": Z, "Z0": Z0, "profile": profile, "profile0": profile0, **opts}


# --------------------------------------------------------------------------- compound goals
#
# The sphere and saddle goals of the shaping protocol. Placement convention, as for the
# cylinder: the goal opens towards +z and the middle of the sheet's (x, y) bounding box goes
# to the goal's symmetry point, the origin of the (x, y) plane; the sphere's centre is the
# origin (lowest point (0, 0, -R)), the saddle is z = c (x^2 - y^2) (saddle point at the
# origin). Both maps are geodesic polar maps: a node at planar distance r from the middle
# in direction u ends at geodesic distance r from the symmetry point, along the geodesic that
# leaves it in direction u. Distances from the middle are kept exactly; lengths across the
# rays shrink on the sphere (by sin(r / R) / (r / R)) and grow on the saddle (negative
# Gaussian curvature -4 c^2 at the saddle point).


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
    x = _as_points(x)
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
    x = _as_points(x)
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


def _rotvec_matrix(w):
    """Rotation matrix of the rotation vector ``w`` (3,) (Rodrigues)."""
    theta = np.linalg.norm(w)
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(theta) / theta * K + (1.0 - np.cos(theta)) / theta**2 * K @ K


def _fit_rigid(p, foot, maxiter=200):
    """Levenberg-Marquardt on the nearest-point distances over rigid motions of ``p``.

    The distance d_i = |p_i - q_i| to the nearest point q_i has the exact gradient
    ``e_i = (p_i - q_i) / d_i`` (also at the goal's edges), so the Jacobian row of a small
    rotation ``w`` about the centroid c and translation t is ``((p_i - c) x e_i, e_i)``
    (point-to-plane ICP). ``J^T d`` and ``J^T J`` are smooth through the surface, where e_i
    flips sign. Returns the moved points.
    """
    p = p.copy()
    r = p - foot(p)
    cost = float(np.sum(r * r))
    lam = 1e-3
    for _ in range(maxiter):
        d = np.linalg.norm(r, axis=1)
        e = np.divide(r, d[:, None], out=np.zeros_like(r), where=d[:, None] > 0)
        c = p.mean(axis=0)
        J = np.column_stack([np.cross(p - c, e), e])
        H, g = J.T @ J, J.T @ d
        if not np.any(g):
            break
        ridge = 1e-14 * max(np.trace(H), 1e-300)
        while lam < 1e12:
            step = np.linalg.solve(H + lam * np.diag(np.diag(H)) + ridge * np.eye(6), -g)
            trial = (p - c) @ _rotvec_matrix(step[:3]).T + c + step[3:]
            r_trial = trial - foot(trial)
            cost_trial = float(np.sum(r_trial * r_trial))
            if cost_trial <= cost:
                break
            lam *= 4.0
        else:
            break
        done = cost - cost_trial <= 1e-12 * cost
        p, r, cost, lam = trial, r_trial, cost_trial, max(lam / 3.0, 1e-12)
        if done:
            break
    return p


def align_to_surface(x, foot, x_goal):
    """Best 3D rigid alignment of a point set to a goal surface, by nearest-point distances.

    Minimises ``sum_i |p_i - foot(p_i)|^2`` over proper rigid motions ``p = Q x + t`` (no
    reflection), ``foot`` giving each point's nearest point of the goal surface, by
    Levenberg-Marquardt with the exact distance gradients (point-to-plane ICP). Starts: the
    Kabsch motion of ``x`` onto ``x_goal`` (node i onto goal node i), and that motion followed
    by a turn by pi about the x and about the y axis and by pi / 2 about the z axis through
    the centroid of ``x_goal`` (a sheet curved the wrong way; the opposite saddle). The lowest
    cost wins (first start on ties). Deterministic.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Points to align (a relaxed sheet).
    foot : callable
        ``foot(p) -> q``, (N, 3) -> (N, 3): nearest points of the goal surface.
    x_goal : ndarray, shape (N, 3)
        The same nodes placed on the goal (the start of the shaping relaxation).

    Returns
    -------
    aligned : ndarray, shape (N, 3)
        The moved points.
    Z : ndarray, shape (N,)
        Distance of each aligned point to the goal surface.
    """
    x, x_goal = _as_points(x), _as_points(x_goal)
    gc = x_goal.mean(axis=0)
    base = align(x, x_goal)
    turns = [np.eye(3), _rotvec_matrix([np.pi, 0, 0]), _rotvec_matrix([0, np.pi, 0]),
             _rotvec_matrix([0, 0, np.pi / 2])]
    best, best_cost = None, np.inf
    for T in turns:
        p = _fit_rigid((base - gc) @ T.T + gc, foot)
        cost = float(np.sum((p - foot(p)) ** 2))
        if cost < best_cost:
            best, best_cost = p, cost
    return best, np.linalg.norm(best - foot(best), axis=1)


def surface_eta(x_shaped, x_flat, foot, x_goal):
    """Shaping error eta on a goal surface without a translation symmetry (sphere, saddle).

    The generalisation of :func:`eta`: there, each row of nodes is averaged into one point
    because the cylinder is invariant along its generator, and the row means are aligned in
    the (y, z) plane; a sphere cap or a saddle has no such symmetry, so every node is its own
    point and the alignment is a full 3D rigid motion. Each sheet is aligned to the goal
    independently (:func:`align_to_surface`), ``Z_i`` is the distance of node i to the nearest
    point of the goal (its edges included), and ``eta = sum Z_i^2 / sum Z0_i^2``, i.e. the
    mean squared nearest-point distance of the shaped sheet over that of the relaxed flat one.

    Parameters
    ----------
    x_shaped, x_flat : ndarray, shape (N, 3)
        The relaxed shaped sheet and the relaxed flat sheet (same nodes).
    foot : callable
        Nearest points of the goal, e.g. ``functools.partial(sphere_cap_foot, R=R,
        theta_max=theta_max)`` or ``functools.partial(saddle_foot, c=c, half_widths=hw)``.
    x_goal : ndarray, shape (N, 3)
        The nodes as placed on the goal (starts of the alignments).

    Returns
    -------
    dict
        ``eta`` (float; NaN if ``sum Z0^2 = 0``), ``Z`` and ``Z0`` (N,), ``aligned`` and
        ``aligned0`` (N, 3). eta is 0 when the sheet keeps the goal shape, 1 for a sheet that
        is the relaxed flat one (exactly, since the alignment is deterministic).
    """
    aligned, Z = align_to_surface(x_shaped, foot, x_goal)
    aligned0, Z0 = align_to_surface(x_flat, foot, x_goal)
    den = float(Z0 @ Z0)
    value = float(Z @ Z) / den if den > 0 else float("nan")
    return {"eta": value, "Z": Z, "Z0": Z0, "aligned": aligned, "aligned0": aligned0}


def quadric_curvatures(x):
    """Principal curvatures of the quadratic height function that best fits a sheet.

    The sheet's heights ``h`` above its mid-plane (:func:`fit_midplane`, normal towards +z)
    are fitted in the plane's coordinates (u, v) by least squares with
    ``a + b u + c v + (k_uu u^2 + 2 k_uv u v + k_vv v^2) / 2``; the principal curvatures are
    the eigenvalues of ``[[k_uu, k_uv], [k_uv, k_vv]]``. A global, texture-blind measure of
    the sheet's shape: lattice-scale puckers go into the residual. For a cap of a sphere of
    radius R it is close to ``(1 / R, 1 / R)`` while the cap is shallow (the r^4 / (8 R^3)
    term of the height biases it upwards for deep caps); for z = c (x^2 - y^2), ``(-2 c, 2 c)``.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Node positions, N >= 6.

    Returns
    -------
    kappa : ndarray, shape (2,)
        Principal curvatures, ascending (units of 1 / length; positive: curving towards the
        normal, i.e. up for a sheet lying in z = 0).
    residual : float
        Root-mean-square height residual of the fit (units of length).

    Examples
    --------
    >>> u, v = np.meshgrid(np.linspace(-1, 1, 5), np.linspace(-1, 1, 5))
    >>> x = np.column_stack([u.ravel(), v.ravel(), 0.1 * (u.ravel()**2 - v.ravel()**2)])
    >>> kappa, res = quadric_curvatures(x)
    >>> np.round(kappa, 12).tolist(), res < 1e-12
    ([-0.2, 0.2], True)
    """
    x = _as_points(x)
    if len(x) < 6:
        raise ValueError(f"a quadric fit needs at least 6 points, got {len(x)}")
    c, n, basis = fit_midplane(x)
    d = x - c
    u, v, h = d @ basis[:, 0], d @ basis[:, 1], d @ n
    A = np.column_stack([np.ones_like(u), u, v, 0.5 * u * u, u * v, 0.5 * v * v])
    coef = np.linalg.lstsq(A, h, rcond=None)[0]
    kappa = np.linalg.eigvalsh(np.array([[coef[3], coef[4]], [coef[4], coef[5]]]))
    return kappa + 0.0, float(np.sqrt(np.mean((h - A @ coef) ** 2)))
