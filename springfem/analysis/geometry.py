"""Measures of a triangulated sheet: curvature, dihedral angles, rigid alignment, planes, areas.

Pure, vectorised functions over numpy arrays; nothing here knows about energies, solvers or
goal surfaces (the shaping protocol's goals and its error eta are in
:mod:`springfem.protocols.goals` and :mod:`springfem.protocols.eta`). Shapes used throughout:

- ``x`` : (N, 3) float, node positions (units of length, the lattice spacing ``a`` unless
  said otherwise);
- ``triangles`` : (T, 3) int, node indices, consistently oriented;
- ``hinges`` : (H, 4) int, rows ``(a, b, c, d)`` with shared edge ``b-c``, triangle 1 =
  ``(a, b, c)`` and triangle 2 = ``(d, c, b)``, both consistently oriented.
"""

import numpy as np

from springfem.elements.hinges import dihedral_angle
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
    "rms_thickness",
    "apex_heights",
    "as_points",
    "corner_geometry",
]


# --------------------------------------------------------------------------- helpers


def as_points(x, d=3):
    """``x`` as a float array of ``n`` points in ``d`` dimensions.

    Parameters
    ----------
    x : array_like, shape (n, d)
        Points.
    d : int
        Their dimension.

    Returns
    -------
    ndarray of float, shape (n, d)

    Raises
    ------
    ValueError
        If ``x`` is not of shape (n, d).
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != d:
        raise ValueError(f"expected an array of shape (n, {d}), got {x.shape}")
    return x


def _as_triangles(triangles):
    t = np.asarray(triangles)
    if t.ndim != 2 or t.shape[1] != 3 or not np.issubdtype(t.dtype, np.integer):
        raise ValueError(f"triangles must be an int array of shape (T, 3), got {t.shape}")
    return t


def corner_geometry(x, triangles):
    """Edge vectors and corner angles of every triangle.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Node positions.
    triangles : ndarray of int, shape (T, 3)
        Triangle node indices.

    Returns
    -------
    e : ndarray, shape (T, 3, 3)
        ``e[:, k]`` is the edge opposite corner k, running from corner k+1 to corner k+2.
    angles : ndarray, shape (T, 3)
        The interior angle at each corner (rad, in [0, pi]).

    Examples
    --------
    >>> x = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> e, angles = corner_geometry(x, np.array([[0, 1, 2]]))
    >>> e[0, 0].tolist(), np.round(np.degrees(angles[0]), 9).tolist()
    ([-1.0, 1.0, 0.0], [90.0, 45.0, 45.0])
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
    x = as_points(x)
    t = _as_triangles(triangles)
    _, angles = corner_geometry(x, t)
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
    x = as_points(x)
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
    x = as_points(x)
    t = _as_triangles(triangles)
    n = len(x)
    e, angles = corner_geometry(x, t)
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
    x = as_points(x)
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
    x = as_points(x)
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


def rms_thickness(x, triangles):
    """Out-of-plane roughness of a sheet: rms thickness, and its ratio to the sheet's width.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Node positions.
    triangles : ndarray of int, shape (T, 3)
        Consistently oriented triangles (for the width).

    Returns
    -------
    thickness : float
        Root-mean-square distance of the nodes from their least-squares plane
        (:func:`fit_midplane`), units of length.
    ratio : float
        ``thickness / sqrt(A)``, ``A`` the sheet's area projected on that plane
        (:func:`projected_area`): the thickness over the width of a square of the same area.

    Examples
    --------
    >>> x = np.array([[0, 0, 0.1], [1, 0, -0.1], [0, 1, -0.1], [1, 1, 0.1]])
    >>> t, r = rms_thickness(x, [[0, 1, 3], [0, 3, 2]])
    >>> round(t, 12), round(r, 12)
    (0.1, 0.1)
    """
    x = as_points(x)
    centroid, normal, _ = fit_midplane(x)
    t = float(np.sqrt(np.mean(((x - centroid) @ normal) ** 2)))
    area = projected_area(x, triangles, normal)
    return t, (float(t / np.sqrt(area)) if area > 0 else float("inf"))


def apex_heights(x, centres, rims):
    """Height of each apex over the plane fitted to its rim, signed along the sheet's normal.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Node positions.
    centres : ndarray of int, shape (m,)
        Apex (hexagon centre) nodes.
    rims : ndarray of int, shape (m, k)
        The ``k >= 3`` rim nodes of each apex.

    Returns
    -------
    ndarray, shape (m,)
        Distance of each apex from the least-squares plane of its rim, positive on the side
        of the sheet's mid-plane normal (:func:`fit_midplane`), units of length.

    Examples
    --------
    >>> ring = [[np.cos(t), np.sin(t), 0.0] for t in np.arange(6) * np.pi / 3]
    >>> x = np.array(ring + [[0.0, 0.0, 0.3]])
    >>> apex_heights(x, np.array([6]), np.array([[0, 1, 2, 3, 4, 5]])).round(12).tolist()
    [0.3]
    """
    x = as_points(x)
    centres, rims = np.asarray(centres, dtype=np.int64), np.asarray(rims, dtype=np.int64)
    if rims.ndim != 2 or rims.shape[0] != centres.shape[0] or rims.shape[1] < 3:
        raise ValueError(f"rims must have shape ({len(centres)}, k >= 3), got {rims.shape}")
    ring = x[rims]                                   # (m, k, 3)
    mid = ring.mean(axis=1)
    _, _, Vt = np.linalg.svd(ring - mid[:, None], full_matrices=False)
    n = Vt[:, 2]                                     # (m, 3) rim-plane normals
    sheet_normal = fit_midplane(x)[1]
    n *= np.where(n @ sheet_normal < 0, -1.0, 1.0)[:, None]
    return np.einsum("mi,mi->m", x[centres] - mid, n)
