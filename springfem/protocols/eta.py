"""The shaping error eta: a relaxed sheet aligned to its goal surface, and its fitted curvatures.

eta (docs/model.md) compares the relaxed shaped sheet and the relaxed flat sheet with the
goal: each is aligned to the goal by the best rigid motion and ``eta = sum Z_i^2 / sum Z0_i^2``,
``Z_i`` the distance of point i to the goal. On the cylinder (:func:`eta`) the points are the
row means of :func:`row_profile`, aligned in the (y, z) plane to the arc
(:func:`align_to_arc`); on a sphere cap or a saddle (:func:`surface_eta`) every node is a
point, aligned in 3D (:func:`align_to_surface`). The goals are placed as in
:mod:`springfem.protocols.goals`. :func:`quadric_curvatures` says which way a sheet curves,
where eta says how far it is from the goal.
"""

import numpy as np
from scipy.optimize import least_squares, minimize

from springfem.analysis.geometry import align, as_points, fit_midplane, kabsch
from springfem.protocols.goals import goal_profile

__all__ = [
    "row_profile",
    "arc_distance",
    "align_to_arc",
    "eta",
    "ETA_DISTANCES",
    "ETA_FITS",
    "ARC_START_ANGLES",
    "align_to_surface",
    "surface_eta",
    "quadric_curvatures",
]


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
    x = as_points(x)
    rows = np.asarray(rows)
    if rows.shape != (len(x),):
        raise ValueError(f"rows must have shape ({len(x)},), got {rows.shape}")
    _, inv = np.unique(rows, return_inverse=True)
    inv = inv.ravel()
    count = np.bincount(inv)
    return np.stack([np.bincount(inv, x[:, 1]) / count, np.bincount(inv, x[:, 2]) / count],
                    axis=1)


def _arc_residual(p, R, angle):
    """Signed distance to the goal arc: + outside the circle, - inside; magnitude exact.

    The residual of :func:`_arc_residual_gradient` (the same quantity, to rounding), without
    the gradient: the fits call it many times.
    """
    half = min(angle, 2.0 * np.pi) / 2.0
    r = np.hypot(p[:, 0], p[:, 1])
    phi = np.arctan2(p[:, 0], -p[:, 1])  # 0 at the arc's lowest point (0, -R)
    ends = R * np.array([[np.sin(half), -np.cos(half)], [-np.sin(half), -np.cos(half)]])
    d_end = np.min(np.linalg.norm(p[:, None, :] - ends[None], axis=2), axis=1)
    sign = np.where(r >= R, 1.0, -1.0)
    return np.where(np.abs(phi) <= half, r - R, sign * d_end)


def _arc_residual_gradient(p, R, angle):
    """:func:`_arc_residual` of points ``p`` (..., 2) and its gradient (..., 2) in ``p``.

    On the arc's sector the gradient is the radial unit vector; beyond the ends, the unit
    vector from the nearer end (signed like the residual); 0 where that is undefined.
    """
    half = min(angle, 2.0 * np.pi) / 2.0
    r = np.hypot(p[..., 0], p[..., 1])
    phi = np.arctan2(p[..., 0], -p[..., 1])  # 0 at the arc's lowest point (0, -R)
    to_right = p - R * np.array([np.sin(half), -np.cos(half)])
    to_left = p - R * np.array([-np.sin(half), -np.cos(half)])
    d_right, d_left = np.hypot(to_right[..., 0], to_right[..., 1]), np.hypot(
        to_left[..., 0], to_left[..., 1])
    right = d_right <= d_left
    d_end = np.where(right, d_right, d_left)
    v_end = np.where(right[..., None], to_right, to_left)
    sign = np.where(r >= R, 1.0, -1.0)
    on_arc = np.abs(phi) <= half
    residual = np.where(on_arc, r - R, sign * d_end)
    with np.errstate(invalid="ignore", divide="ignore"):
        grad = np.where(on_arc[..., None], p / r[..., None],
                        (sign / d_end)[..., None] * v_end)
    return residual, np.nan_to_num(grad, nan=0.0, posinf=0.0, neginf=0.0)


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
    return np.abs(_arc_residual(as_points(points2d, 2), R, angle))


def _rotate2d(p, theta):
    c, s = np.cos(theta), np.sin(theta)
    return p @ np.array([[c, -s], [s, c]]).T


#: Distances of the cylinder's eta: to the nearest point of the goal arc, or to the
#: corresponding point (where the row was placed when the sheet was wrapped).
ETA_DISTANCES = ("nearest", "corresponding")
#: Rigid fits of the cylinder's eta: minimise sum Z_i^2, or sum Z_i.
ETA_FITS = ("least-squares", "sum")

_SUM_RESTARTS = 4  # Nelder-Mead restarts of the sum fit from its own result, at most
_SUM_STARTS = 4  # distinct least-squares fits (the lowest) the sum fit starts from
_POLISHED = 6  # distinct local optima of the batched starts (the lowest) polished by scipy
_SAME_OPTIMUM = 0.05  # starts whose moved points are this close (units of R): one optimum
#: Starting rotations of the arc alignment: this many angles, equally spaced over a turn
#: (besides the Kabsch starts), every one refined. On every shaped and synthetic profile
#: tried, at least a tenth of the starts end in the best fit's basin.
ARC_START_ANGLES = 180
_SHIFTED_START_ANGLES = 12  # angles of the starts shifted by R / 2, per direction
_LM_ITERATIONS = 200  # Levenberg-Marquardt iterations of the batched starts, at most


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


def _profile_residual_jacobian(moved, angle, goal, distance):
    """Residuals (..., n, m) of moved profiles (..., n, 2) on the unit arc, and their
    derivatives (..., n, m, 2) in the moved points (m = 1 nearest, 2 corresponding)."""
    if distance == "nearest":
        r, g = _arc_residual_gradient(moved, 1.0, angle)
        return r[..., None], g[..., None, :]
    return moved - goal, np.broadcast_to(np.eye(2), moved.shape + (2,))


def _rotate_batch(v, theta):
    """``v`` (n, 2) rotated by each of ``theta`` (M,): (M, n, 2)."""
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], axis=-1)


def _fit_from_every_start(s, c, q0, angle, goal, distance):
    """Least squares of the profile ``s`` rotated about ``c`` and shifted, from each start.

    Levenberg-Marquardt on all starts at once (one batch of 3 x 3 systems per iteration):
    ``q = (rotation angle, ty, tz)``, ``moved = rot(q_0) (s - c) + c + (q_1, q_2)``, in units
    of the radius, from each row of ``q0`` (M, 3). A start stops when a step lowers its cost
    by at most 1e-13 of it (or 1e-30: an exact fit) or its damping reaches 1e12. Returns q
    (M, 3) and the cost ``sum r^2`` (M,) of each start.
    """
    v0 = s - c
    M = len(q0)
    q = np.array(q0, dtype=float)

    def evaluate(q):
        v = _rotate_batch(v0, q[:, 0])
        r, G = _profile_residual_jacobian(v + c + q[:, None, 1:], angle, goal, distance)
        return v, r.reshape(len(q), -1), G

    v, r, G = evaluate(q)
    cost = np.sum(r * r, axis=1)
    lam = np.full(M, 1e-3)
    live = np.arange(M)  # the starts still iterating
    for _ in range(_LM_ITERATIONS):
        if not len(live):
            break
        perp = np.stack([-v[..., 1], v[..., 0]], axis=-1)  # d moved / d rotation angle
        J = np.concatenate([np.einsum("pnmk,pnk->pnm", G, perp)[..., None], G],
                           axis=-1).reshape(len(live), -1, 3)
        A = np.einsum("pki,pkj->pij", J, J)
        g = np.einsum("pki,pk->pi", J, r)
        D = np.einsum("pii->pi", A)
        ridge = 1e-15 * np.maximum(D.sum(axis=1), 1e-300)
        H = A + (lam[live, None] * D + ridge[:, None])[:, :, None] * np.eye(3)
        trial = q[live] + np.linalg.solve(H, -g[..., None])[..., 0]
        v_t, r_t, G_t = evaluate(trial)
        cost_t = np.sum(r_t * r_t, axis=1)
        better = cost_t < cost[live]
        small = better & (cost[live] - cost_t <= np.maximum(1e-13 * cost[live], 1e-30))
        q[live[better]], cost[live[better]] = trial[better], cost_t[better]
        lam[live] = np.where(better, np.maximum(lam[live] / 3.0, 1e-12), lam[live] * 4.0)
        v = np.where(better[:, None, None], v_t, v)
        r = np.where(better[:, None], r_t, r)
        G = np.where(better[:, None, None, None], G_t, G)
        keep = ~small & (lam[live] < 1e12)
        live, v, r, G = live[keep], v[keep], r[keep], G[keep]
    return q, cost


def _arc_starts(turn):
    """Starts (M, 3) of the arc alignment, ``(rotation angle, ty, tz)`` in units of R.

    Turned by 0, pi, ``turn`` (onto the reversed arc) and ``turn + pi``, then by each of
    :data:`ARC_START_ANGLES` angles over a full turn, all in place; then
    :data:`_SHIFTED_START_ANGLES` angles shifted by R / 2 in each of four directions (a
    profile centred on the goal's circle can sit at a stationary point that no turn leaves).
    """
    turns = np.concatenate([[0.0, np.pi, turn, turn + np.pi],
                            np.linspace(0.0, 2.0 * np.pi, ARC_START_ANGLES, endpoint=False)])
    shifted = np.linspace(0.0, 2.0 * np.pi, _SHIFTED_START_ANGLES, endpoint=False)
    shifts = 0.5 * np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    return np.vstack([np.column_stack([turns, np.zeros((len(turns), 2))])]
                     + [np.column_stack([shifted, np.tile(t, (len(shifted), 1))])
                        for t in shifts])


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
    wrapped, :func:`~springfem.protocols.goals.goal_profile`).

    A global search over the rotation: the profile is first placed by the Kabsch alignment of
    point i onto the i-th of n equally spaced points of the arc
    (:func:`~springfem.protocols.goals.goal_profile`); the starts are that placement turned
    about its centroid by 0, pi, the turn of the Kabsch alignment onto the reversed arc
    (profile in the reverse orientation) and that plus pi, then by each of
    :data:`ARC_START_ANGLES` angles equally spaced over a full turn, and (a few angles) also
    shifted by R / 2 up, down, left and right. Every start is refined
    over (rotation angle, ty, tz) by Levenberg-Marquardt, all at once; the lowest distinct
    local optima are polished by ``scipy.optimize.least_squares`` and the lowest cost wins
    (first start on ties). Everything is computed in units of R (every tolerance is
    relative: the alignment does not depend on the unit of length). The sum fit starts from
    the lowest polished least-squares optima (the best one included, so its ``sum Z_i`` is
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
    p = as_points(points2d, 2)
    goal = None if goal is None else as_points(goal, 2)
    if goal is not None and goal.shape != p.shape:
        raise ValueError(f"goal must have shape {p.shape}, got {goal.shape}")
    moved, Z = _align_unit_arc(p / R, angle, None if goal is None else goal / R, distance, fit)
    return R * moved, R * Z


def _align_unit_arc(p, angle, goal, distance, fit):
    """:func:`align_to_arc` in units of the radius: the arc of radius 1, so that every
    tolerance is relative to R and the fit does not depend on the unit of length."""
    R = 1.0
    arc = goal_profile(len(p), R, angle)
    goal = arc if goal is None else goal

    def residual(moved):
        return _profile_distances(moved, R, angle, goal, distance)

    s = align(p, arc)
    c = s.mean(axis=0)
    reverse = kabsch(s, align(p, arc[::-1]))[0]  # the start onto the reversed arc
    turn = float(np.arctan2(reverse[1, 0], reverse[0, 0]))
    q0 = _arc_starts(turn)

    def move(q):
        return _rotate2d(s - c, q[0]) + c + R * q[1:]

    def cost(q):
        return float(np.sum(residual(move(q)) ** 2))

    qs, costs = _fit_from_every_start(s, c, q0, angle, goal, distance)
    optima = []  # the lowest local optima, one start each (first start on ties)
    for k in np.argsort(costs, kind="stable"):
        if len(optima) == _POLISHED:
            break
        if all(np.max(np.abs(move(qs[k]) - move(qs[j]))) > _SAME_OPTIMUM for j in optima):
            optima.append(k)
    polished = []
    for k in optima:  # a polish; the problem is in units of R: the tolerances are relative
        sol = least_squares(lambda q: residual(move(q)).ravel(), qs[k], xtol=1e-14,
                            ftol=1e-14, gtol=1e-14)
        polished.append(sol.x if cost(sol.x) < costs[k] else qs[k])
    polished.sort(key=cost)  # stable: first start on ties
    if fit == "least-squares":
        moved = move(polished[0])
        return moved, np.linalg.norm(residual(moved), axis=1)
    distinct = []  # polished optima that coincide need one sum fit only
    for q in polished:
        if all(np.max(np.abs(move(q) - move(d))) > 1e-6 for d in distinct):
            distinct.append(q)
    runs = [_sum_fit(move, residual, q, 1e-2, 1e-3) for q in distinct[:_SUM_STARTS]]
    moved = move(min(runs, key=lambda f: f[1])[0])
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
    (:func:`~springfem.protocols.goals.goal_profile`, row i at the i-th of n equally spaced arc
    points), and ``fit="sum"`` aligns so that ``sum Z_i`` (not ``sum Z_i^2``) is minimal.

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
        Goal arc: radius and subtended angle (see
        :func:`~springfem.protocols.goals.wrap_on_cylinder`).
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
    cost wins (first start on ties). Computed in units of the rms distance of ``x_goal``
    from its centroid, so that it does not depend on the unit of length. Deterministic.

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
    x, x_goal = as_points(x), as_points(x_goal)
    gc = x_goal.mean(axis=0)
    # in units of the goal's extent, so that rotations and translations weigh alike and
    # the fit does not depend on the unit of length
    L = float(np.sqrt(np.mean(np.sum((x_goal - gc) ** 2, axis=1)))) or 1.0
    aligned = _align_to_surface_unit(x / L, lambda p: foot(L * p) / L, x_goal / L)
    return L * aligned, np.linalg.norm(L * aligned - foot(L * aligned), axis=1)


def _align_to_surface_unit(x, foot, x_goal):
    """:func:`align_to_surface` of points in units of the goal's extent: the moved points."""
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
    return best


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

    The sheet's heights ``h`` above its mid-plane
    (:func:`~springfem.analysis.geometry.fit_midplane`, normal towards +z)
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
    x = as_points(x)
    if len(x) < 6:
        raise ValueError(f"a quadric fit needs at least 6 points, got {len(x)}")
    c, n, basis = fit_midplane(x)
    d = x - c
    u, v, h = d @ basis[:, 0], d @ basis[:, 1], d @ n
    A = np.column_stack([np.ones_like(u), u, v, 0.5 * u * u, u * v, 0.5 * v * v])
    coef = np.linalg.lstsq(A, h, rcond=None)[0]
    kappa = np.linalg.eigvalsh(np.array([[coef[3], coef[4]], [coef[4], coef[5]]]))
    return kappa + 0.0, float(np.sqrt(np.mean((h - A @ coef) ** 2)))
