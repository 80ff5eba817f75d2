"""Element kernels: finite differences, invariances, closed forms and degenerate input."""

import pickle

import numpy as np
import pytest

from springfem.elements import DegenerateElementError, bars, hinges

# ---------------------------------------------------------------------------------------
# Configurations. make_case(kernel, family) returns (f, x, scale, params): the kernel as
# f(x, order, **params), a batch x of shape (n, nodes, 3), scale (n,) the smallest length
# feature of each element (finite-difference steps are 1e-6 * scale) and params the
# kernel's per-element parameters.


def random_rotation(rng):
    """A uniformly random proper rotation matrix."""
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


def rigid(x, rng):
    """x moved by one random rotation and translation per element."""
    R = np.stack([random_rotation(rng) for _ in range(len(x))])
    t = rng.normal(size=(len(x), 1, 3))
    return np.einsum("nij,nkj->nki", R, x) + t


def rodrigues(v, axis, angle):
    """Rotate vectors v (n, 3) about unit axes (n, 3) by angles (n,)."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return v * c + np.cross(axis, v) * s + axis * np.sum(axis * v, axis=1, keepdims=True) * (1 - c)


def hinge(phi, ell=1.0, h1=1.0, h2=1.0, s1=0.5, s2=0.5):
    """Hinges with edge b = 0 -> c = (ell, 0, 0) and dihedral angle phi (arrays broadcast).

    Triangle 1 lies in z = 0 with n1 = -z; d starts flat at (s2 ell, h2, 0) and is turned
    about ê = +x by phi, which turns n2 by phi about ê, so theta = phi by definition.
    """
    phi, ell, h1, h2, s1, s2 = np.broadcast_arrays(*map(np.asarray, (phi, ell, h1, h2, s1, s2)))
    z = np.zeros_like(phi)
    a = np.stack([s1 * ell, -h1, z], -1)
    b = np.zeros_like(a)
    c = np.stack([ell, z, z], -1)
    d = np.stack([s2 * ell, h2 * np.cos(phi), h2 * np.sin(phi)], -1)
    return np.stack([a, b, c, d], axis=1)


def hinge_scale(x):
    """Smallest of the two triangle heights over the shared edge and the edge length."""
    a, b, c, d = np.moveaxis(x, 1, 0)
    ell = np.linalg.norm(c - b, axis=1)
    h1 = np.linalg.norm(np.cross(b - a, c - a), axis=1) / ell
    h2 = np.linalg.norm(np.cross(c - d, b - d), axis=1) / ell
    return np.minimum(np.minimum(h1, h2), ell)


def random_hinges(rng, n):
    phi = rng.uniform(-3.0, 3.0, n)
    x = hinge(
        phi,
        rng.uniform(0.5, 2, n),
        rng.uniform(0.3, 2, n),
        rng.uniform(0.3, 2, n),
        rng.uniform(-0.5, 1.5, n),
        rng.uniform(-0.5, 1.5, n),
    )
    return rigid(x, rng)


def hinge_family(name, rng, n=16):
    """Hinge batches, all moved rigidly at random (except the exactly flat ones)."""
    shape = dict(
        ell=rng.uniform(0.5, 2, n),
        h1=rng.uniform(0.3, 2, n),
        h2=rng.uniform(0.3, 2, n),
        s1=rng.uniform(-0.5, 1.5, n),
        s2=rng.uniform(-0.5, 1.5, n),
    )
    sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    if name == "random":
        return random_hinges(rng, n)
    if name == "nearly flat":
        return rigid(hinge(sign * 10.0 ** rng.uniform(-12, -6, n), **shape), rng)
    if name == "exactly flat":
        x = hinge(np.zeros(n), **shape)
        angle = rng.uniform(0, 2 * np.pi, n)  # in-plane motion keeps z = 0 exactly
        c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
        xy = x[..., :2].copy()
        x[..., 0] = c * xy[..., 0] - s * xy[..., 1] + rng.normal(size=(n, 1))
        x[..., 1] = s * xy[..., 0] + c * xy[..., 1] + rng.normal(size=(n, 1))
        assert np.all(x[..., 2] == 0.0)
        return x
    if name == "nearly folded":
        phi = sign * (np.pi - 10.0 ** rng.uniform(-4, -3, n))
        return rigid(hinge(phi, **shape), rng)
    if name == "sliver":  # triangle 1 with height 1e-3 of its base
        shape["h1"] = 1e-3 * shape["ell"]
        return rigid(hinge(rng.uniform(-3, 3, n), **shape), rng)
    if name == "needle":  # apex a within 1e-3 of b, the other triangle ordinary
        shape["h1"] = shape["s1"] = 1e-3 * rng.uniform(0.5, 1, n)
        return rigid(hinge(rng.uniform(-3, 3, n), **shape), rng)
    raise ValueError(name)


def bar_family(name, rng, n=16):
    l = rng.uniform(0.5, 2, n)
    factor = {
        "random": rng.uniform(0.2, 3, n),
        "stretched": 1 + rng.uniform(0.05, 0.5, n),
        "compressed": 1 - rng.uniform(0.05, 0.5, n),
        "nearly zero length": 1e-3 * rng.uniform(0.5, 1, n),
    }[name]
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    xa = rng.normal(size=(n, 3))
    x = np.stack([xa, xa + (factor * l)[:, None] * u], axis=1)
    return x, factor * l, dict(k=rng.uniform(0.5, 2, n), l=l)


def wrap(angle):
    return np.pi - np.mod(np.pi - angle, 2 * np.pi)


def make_case(kernel, family, seed=0):
    """(evaluate(x, order, **params), x, scale, params) for one kernel and family."""
    rng = np.random.default_rng(seed)
    if kernel == "bar":
        x, scale, params = bar_family(family, rng)
        return (lambda x, order, k, l: bars.evaluate(x, k, l, order=order)), x, scale, params
    x = hinge_family(family, rng)
    n = len(x)
    if kernel == "paper":
        params = dict(C=rng.uniform(0.5, 2, n))
        return (
            (lambda x, order, C: hinges.paper_evaluate(x, C, order=order)),
            x,
            hinge_scale(x),
            params,
        )
    theta = hinges.dihedral_angle(x)
    if family == "nearly folded":
        # Half at theta0 = 0 (theta - theta0 1e-3 short of the branch cut), half at
        # theta0 = -theta (theta - theta0 = +-2 theta, wrapped across the cut to ~ -+2e-3).
        theta0 = np.where(np.arange(n) % 4 < 2, 0.0, -theta)
    elif family in ("exactly flat", "nearly flat"):
        theta0 = np.where(np.arange(n) % 3 == 0, 0.0, rng.uniform(-3, 3, n))
    else:  # theta - theta0 well inside (-pi, pi) so finite differences do not straddle it
        theta0 = wrap(theta - rng.uniform(-3, 3, n))
    params = dict(k_theta=rng.uniform(0.5, 2, n), theta0=theta0)
    f = lambda x, order, k_theta, theta0: hinges.dihedral_evaluate(x, k_theta, theta0, order)  # noqa: E731
    return f, x, hinge_scale(x), params


HINGE_FAMILIES = ["random", "nearly flat", "exactly flat", "nearly folded", "sliver", "needle"]
BAR_FAMILIES = ["random", "stretched", "compressed", "nearly zero length"]
CASES = [("bar", f) for f in BAR_FAMILIES] + [
    (k, f) for k in ("paper", "dihedral") for f in HINGE_FAMILIES
]
KERNELS = ["bar", "paper", "dihedral"]


# ---------------------------------------------------------------------------------------
# Central finite differences, all coordinates of all elements in one batched call.


def central_differences(f, x, scale, params):
    """(dE/dx, dg/dx) by central differences with steps 1e-6 * scale."""
    n, nodes, _ = x.shape
    m = 3 * nodes
    h = 1e-6 * scale
    steps = np.einsum("n,jk->jnk", h, np.eye(m))  # (m, n, m)
    xf = x.reshape(1, n, m)
    plus, minus = xf + steps, xf - steps
    width = np.einsum("jnj->jn", plus - minus)  # the steps actually taken, (m, n)
    X = np.concatenate([plus, minus]).reshape(-1, nodes, 3)
    tiled = {key: np.tile(np.broadcast_to(v, (n,)), 2 * m) for key, v in params.items()}
    e, g, _ = f(X, 1, **tiled)
    e, g = e.reshape(2, m, n), g.reshape(2, m, n, m)
    g_fd = ((e[0] - e[1]) / width).T  # (n, m)
    H_fd = ((g[0] - g[1]) / width[..., None]).transpose(1, 2, 0)  # (n, i, j)
    return g_fd, H_fd


@pytest.mark.parametrize(("kernel", "family"), CASES)
def test_finite_differences(kernel, family):
    f, x, scale, params = make_case(kernel, family)
    e, g, H = f(x, 2, **params)
    g_fd, H_fd = central_differences(f, x, scale, params)
    # Gradients relative to their size plus |H| * scale, the gradient change that an
    # element-sized deformation would produce (g itself vanishes at flat paper hinges).
    g_size = np.abs(g).max(1) + np.abs(H).max((1, 2)) * scale
    g_err = np.abs(g_fd - g).max(1) / g_size
    H_err = np.abs(H_fd - H).max((1, 2)) / np.abs(H).max((1, 2))
    assert np.all(np.isfinite(e)) and np.all(np.isfinite(g)) and np.all(np.isfinite(H))
    assert g_err.max() < 1e-6, g_err.max()
    assert H_err.max() < 1e-6, H_err.max()


def test_finite_differences_can_fail():
    """The checker notices a Hessian that is wrong by 1e-4 of its size."""
    f, x, scale, params = make_case("dihedral", "random")
    _, _, H = f(x, 2, **params)
    _, H_fd = central_differences(f, x, scale, params)
    H_bad = H.copy()
    H_bad[:, 0, 5] += 1e-4 * np.abs(H).max((1, 2))
    assert (np.abs(H_fd - H_bad).max((1, 2)) / np.abs(H).max((1, 2))).min() > 1e-5


# ---------------------------------------------------------------------------------------
# Structure and invariances.


@pytest.mark.parametrize(("kernel", "family"), CASES)
def test_hessian_symmetric(kernel, family):
    f, x, _, params = make_case(kernel, family, seed=1)
    _, _, H = f(x, 2, **params)
    asym = np.abs(H - H.transpose(0, 2, 1)).max((1, 2)) / np.abs(H).max((1, 2))
    assert asym.max() < 1e-12


@pytest.mark.parametrize(("kernel", "family"), CASES)
def test_translation_and_rotation_free(kernel, family):
    """sum_i g_i = 0, sum_i x_i × g_i = 0, H t = 0 and H (w × x) = w × g per node."""
    f, x, _, params = make_case(kernel, family, seed=2)
    x = x - x.mean(axis=1, keepdims=True)  # torques about the centroid: no cancellation
    n, nodes, _ = x.shape
    _, g, H = f(x, 2, **params)
    G = g.reshape(n, nodes, 3)
    radius = np.abs(x).max((1, 2))
    H_size = np.abs(H).max((1, 2))
    g_size = np.abs(g).max(1) + H_size * radius  # g = 0 for flat paper hinges
    assert (np.abs(G.sum(1)).max(1) / g_size).max() < 1e-12
    torque = np.cross(x, G).sum(1)
    assert (np.abs(torque).max(1) / (g_size * radius)).max() < 1e-12
    rng = np.random.default_rng(3)
    t = np.tile(rng.uniform(-1, 1, size=(n, 1, 3)), (1, nodes, 1)).reshape(n, -1)
    w = rng.uniform(-1, 1, size=(n, 1, 3))
    Ht = np.einsum("nij,nj->ni", H, t)
    Hw = np.einsum("nij,nj->ni", H, np.cross(w, x).reshape(n, -1))
    assert (np.abs(Ht).max(1) / H_size).max() < 1e-12
    assert (np.abs(Hw - np.cross(w, G).reshape(n, -1)).max(1) / g_size).max() < 1e-12


@pytest.mark.parametrize("kernel", KERNELS)
def test_rigid_motion_invariance(kernel):
    f, x, _, params = make_case(kernel, "random", seed=4)
    rng = np.random.default_rng(5)
    n, nodes, _ = x.shape
    R = random_rotation(rng)
    y = x @ R.T + rng.normal(size=3)
    e, g, H = f(x, 2, **params)
    e2, g2, H2 = f(y, 2, **params)
    np.testing.assert_allclose(e2, e, rtol=1e-11, atol=1e-14)
    Rg = (g.reshape(n, nodes, 3) @ R.T).reshape(n, -1)
    np.testing.assert_allclose(g2, Rg, rtol=0, atol=1e-11 * np.abs(g).max())
    Rb = np.kron(np.eye(nodes), R)  # block-diagonal rotation of all coordinates
    np.testing.assert_allclose(H2, Rb @ H @ Rb.T, rtol=0, atol=1e-11 * np.abs(H).max())


@pytest.mark.parametrize("kernel", KERNELS)
def test_orders_wrappers_and_blocks(kernel, monkeypatch):
    """Orders agree; thin wrappers match; results do not depend on how a batch is cut."""
    f, x, _, params = make_case(kernel, "random", seed=6)
    e, g, H = f(x, 2, **params)
    e0, g0, H0 = f(x, 0, **params)
    e1, g1, H1 = f(x, 1, **params)
    assert g0 is None and H0 is None and H1 is None
    np.testing.assert_array_equal(e0, e)
    np.testing.assert_array_equal(e1, e)
    np.testing.assert_array_equal(g1, g)
    if kernel == "bar":
        wrapped = [bars.energy(x, **params), bars.gradient(x, **params), bars.hessian(x, **params)]
    elif kernel == "paper":
        C = params["C"]
        wrapped = [
            hinges.paper_energy(x, C),
            hinges.paper_gradient(x, C),
            hinges.paper_hessian(x, C),
        ]
    else:
        k, t0 = params["k_theta"], params["theta0"]
        wrapped = [
            hinges.dihedral_energy(x, k, t0),
            hinges.dihedral_gradient(x, k, t0),
            hinges.dihedral_hessian(x, k, t0),
        ]
    for got, want in zip(wrapped, (e, g, H)):
        np.testing.assert_array_equal(got, want)
    # Hinges are evaluated in blocks: cut the batch into odd-sized blocks and permute it.
    monkeypatch.setattr(hinges, "_BLOCK", 3)
    perm = np.random.default_rng(7).permutation(len(x))
    _, g_p, H_p = f(x[perm], 2, **{key: v[perm] for key, v in params.items()})
    np.testing.assert_allclose(g_p, g[perm], rtol=1e-13, atol=0)
    np.testing.assert_allclose(H_p, H[perm], rtol=1e-13, atol=1e-13 * np.abs(H).max())


def test_scalar_parameters_broadcast_and_empty_batches():
    x = make_case("dihedral", "random")[1]
    np.testing.assert_array_equal(
        hinges.dihedral_evaluate(x, 2.0, 0.5)[2],
        hinges.dihedral_evaluate(x, np.full(len(x), 2.0), np.full(len(x), 0.5))[2],
    )
    e, g, H = bars.evaluate(np.zeros((0, 2, 3)), 1.0, 1.0)
    assert e.shape == (0,) and g.shape == (0, 6) and H.shape == (0, 6, 6)
    e, g, H = hinges.paper_evaluate(np.zeros((0, 4, 3)), 1.0)
    assert e.shape == (0,) and g.shape == (0, 12) and H.shape == (0, 12, 12)
    with pytest.raises(ValueError, match="shape"):
        bars.evaluate(np.zeros((3, 3, 3)), 1.0, 1.0)
    with pytest.raises(ValueError, match="shape"):
        hinges.paper_evaluate(np.zeros((3, 4, 2)), 1.0)
    with pytest.raises(ValueError, match="k"):
        bars.evaluate(np.ones((3, 2, 3)), np.ones(2), 1.0)
    with pytest.raises(ValueError, match="order"):
        bars.evaluate(np.ones((3, 2, 3)), 1.0, 1.0, order=3)
    with pytest.raises(ValueError, match="offset"):
        hinges.paper_evaluate(x, 1.0, offset=1.0)


# ---------------------------------------------------------------------------------------
# Closed forms.


def test_bar_known_stretch():
    x = np.array([[[1.0, 2.0, 3.0], [1.0, 2.0, 4.5]]])  # length 1.5 along z
    e, g, H = bars.evaluate(x, k=2.0, l=1.0)
    np.testing.assert_allclose(e, [0.25])
    np.testing.assert_allclose(g, [[0, 0, -1.0, 0, 0, 1.0]])  # k (L - l) = 1, pulls a up
    # K = k u u^T + k (1 - l/L) (I - u u^T), u = -z
    np.testing.assert_allclose(H[0, :3, :3], np.diag([2 / 3, 2 / 3, 2.0]))
    np.testing.assert_allclose(H[0, :3, 3:], -H[0, :3, :3])
    # At rest, only the axial stiffness is left; compressed, the transverse one is negative.
    _, _, H_rest = bars.evaluate(x, k=2.0, l=1.5)
    np.testing.assert_allclose(H_rest[0, :3, :3], np.diag([0, 0, 2.0]), atol=1e-15)
    _, _, H_comp = bars.evaluate(x, k=2.0, l=3.0)
    np.testing.assert_allclose(np.diag(H_comp[0, :3, :3]), [-2.0, -2.0, 2.0])


def test_paper_energy_values():
    C, offset = 0.7, 1.1
    e = hinges.paper_energy(hinge([0.0, np.pi / 2, -np.pi / 2, np.pi]), C, offset=offset)
    np.testing.assert_allclose(e, [C / (offset + 1), C / offset, C / offset, C / (offset - 1)])
    # Default offset is the reference study's 1.1; the energy rises as the hinge closes.
    e = hinges.paper_energy(hinge(np.linspace(0, 3, 7)), 1.0)
    np.testing.assert_allclose(e, 1.0 / (1.1 + np.cos(np.linspace(0, 3, 7))), rtol=1e-14)
    assert np.all(np.diff(e) > 0)


def test_dihedral_angle_of_constructed_hinges():
    """Turning d about the shared edge by phi from flat gives theta = phi."""
    rng = np.random.default_rng(8)
    phi = np.concatenate(
        [
            [0.0, 1e-9, -1e-9, np.pi / 2, -np.pi / 2, 3.0, -3.0],
            rng.uniform(-np.pi, np.pi, 40),
            np.pi - 1e-6 * rng.uniform(0, 1, 5),
        ]
    )
    n = len(phi)
    flat = random_hinges(rng, n)  # then flattened: d mirrored into a's plane, other side
    a, b, c, d = np.moveaxis(flat, 1, 0)
    ehat = (c - b) / np.linalg.norm(c - b, axis=1, keepdims=True)
    n1 = np.cross(b - a, c - a)
    n1 /= np.linalg.norm(n1, axis=1, keepdims=True)
    along = np.sum((d - b) * ehat, axis=1, keepdims=True)
    width = np.linalg.norm(d - b - along * ehat, axis=1, keepdims=True)
    side = np.cross(ehat, n1)  # in-plane, pointing away from a
    assert np.all(np.sum((a - b) * side, axis=1) < 0)
    d_flat = b + along * ehat + width * side
    d = b + rodrigues(d_flat - b, ehat, phi)
    x = np.stack([a, b, c, d], axis=1)
    theta = hinges.dihedral_angle(x)
    np.testing.assert_allclose(theta, phi, rtol=1e-12, atol=1e-14)
    n1_, n2_ = hinges.normals(x)
    np.testing.assert_allclose(n1_, n1, atol=1e-14)
    np.testing.assert_allclose(np.sum(n1_ * n2_, axis=1), np.cos(phi), atol=1e-14)


def test_dihedral_angle_against_interior_angle():
    """|theta| = pi - (angle between the half-planes), sign from the side of d."""
    x = random_hinges(np.random.default_rng(9), 200)
    a, b, c, d = np.moveaxis(x, 1, 0)
    ehat = (c - b) / np.linalg.norm(c - b, axis=1, keepdims=True)
    ua = (a - b) - np.sum((a - b) * ehat, axis=1, keepdims=True) * ehat
    ud = (d - b) - np.sum((d - b) * ehat, axis=1, keepdims=True) * ehat
    cos_interior = np.sum(ua * ud, axis=1) / np.linalg.norm(ua, axis=1) / np.linalg.norm(ud, axis=1)
    n1 = np.cross(b - a, c - a)
    # Valley (d on the side n1 points to) is negative, mountain positive.
    expected = -np.sign(np.sum(n1 * (d - b), axis=1)) * (np.pi - np.arccos(cos_interior))
    np.testing.assert_allclose(hinges.dihedral_angle(x), expected, atol=1e-9)


def test_dihedral_sign_convention_and_range():
    # n1 = -z for hinge(): d lifted to z < 0 (towards n1) is a valley, theta < 0.
    valley, mountain = hinge([-0.5, 0.5])
    assert valley[3, 2] < 0 < mountain[3, 2]
    theta = hinges.dihedral_angle(np.stack([valley, mountain]))
    np.testing.assert_allclose(theta, [-0.5, 0.5])
    # Folded completely shut (exactly, d in the plane of a on a's side): +pi, never -pi.
    shut = hinge([0.0], s2=0.2)
    shut[:, 3, 1] = -1.0
    assert np.all(hinges.dihedral_angle(shut) == np.pi)
    # A shut hinge whose (n1 × n2) · ê rounds to -0.0, where atan2 alone gives -pi.
    shut = np.array([[[-7.0, 5, 2], [-1, 3, 0], [-4, 2, 1], [-10, 4, 3]]])
    assert hinges.dihedral_angle(shut)[0] == np.pi
    assert np.all(hinges.dihedral_angle(hinge([0.0])) == 0.0)


def test_dihedral_energy_values_and_wrap():
    k, eps = 3.0, 1e-3
    x = hinge([0.4, np.pi - eps, -np.pi + eps])
    e = hinges.dihedral_energy(x, k, [0.1, -np.pi + eps, np.pi])
    # theta - theta0 = 0.3; 2 pi - 2 eps -> -2 eps; -2 pi + eps -> eps.
    np.testing.assert_allclose(e, 0.5 * k * np.array([0.3, 2 * eps, eps]) ** 2, rtol=1e-9)
    # Continuous through the fold for theta0 = pi, and the gradients agree there.
    e, g, _ = hinges.dihedral_evaluate(hinge([np.pi - eps, -np.pi + eps]), k, np.pi)
    np.testing.assert_allclose(e[0], e[1], rtol=1e-9)
    np.testing.assert_allclose(e[0], 0.5 * k * eps**2, rtol=1e-9)
    # Mirror-image hinges (z -> -z): the gradients are mirrored, the z components flip.
    np.testing.assert_allclose(g[0].reshape(4, 3) * [1, 1, -1], g[1].reshape(4, 3), atol=1e-12)


# ---------------------------------------------------------------------------------------
# Degenerate input.


@pytest.mark.filterwarnings("error")  # raising cleanly, without numpy warnings on the way
def test_bar_degenerate():
    x = np.tile([[[0.0, 0, 0], [1.0, 0, 0]]], (10, 1, 1))
    x[3, 1] = x[3, 0]
    x[7] = 2.0
    x[5, 0, 1] = np.nan
    x[8, 1, 2] = np.inf
    with pytest.raises(DegenerateElementError, match=r"\[3, 5, 7, 8\]") as info:
        bars.evaluate(x, 1.0, 1.0)
    np.testing.assert_array_equal(info.value.indices, [3, 5, 7, 8])
    assert isinstance(info.value, ValueError)
    with pytest.raises(DegenerateElementError):
        bars.energy(x, 1.0, 1.0)  # even when only the energy is asked for
    # The threshold: L <= 1e-12 l is degenerate, a bit longer is fine and finite.
    x = np.array([[[0, 0, 0], [1e-13, 0, 0]], [[0, 0, 0], [1e-11, 0, 0]]], dtype=float)
    with pytest.raises(DegenerateElementError) as info:
        bars.evaluate(x, 1.0, 1.0)
    np.testing.assert_array_equal(info.value.indices, [0])
    e, g, H = bars.evaluate(x[1:], 1.0, 1.0)
    assert np.all(np.isfinite(H))
    # The threshold is relative to the rest length; a zero rest length tolerates any L > 0.
    x = np.zeros((3, 2, 3))
    x[:, 1, 0] = [1e-11, 1e-9, 1e-20]
    with pytest.raises(DegenerateElementError) as info:
        bars.evaluate(x, 1.0, [100.0, 100.0, 0.0])
    np.testing.assert_array_equal(info.value.indices, [0])
    e, g, H = bars.evaluate(x[2:], 2.0, 0.0)
    np.testing.assert_allclose(e, [1e-40])
    np.testing.assert_allclose(H[0, :3, :3], 2.0 * np.eye(3))  # u u^T + (I - u u^T)


@pytest.mark.parametrize(
    "call",
    [
        hinges.normals,
        hinges.dihedral_angle,
        lambda x: hinges.paper_evaluate(x, 1.0),
        lambda x: hinges.dihedral_evaluate(x, 1.0, 0.0, order=0),
    ],
    ids=["normals", "dihedral_angle", "paper", "dihedral"],
)
@pytest.mark.parametrize("block", [4000, 5])
@pytest.mark.filterwarnings("error")
def test_hinge_degenerate(call, block, monkeypatch):
    monkeypatch.setattr(hinges, "_BLOCK", block)  # indices must be those of the whole batch
    x = hinge(np.linspace(-2, 2, 12))
    x[2, 0] = 0.5 * (x[2, 1] + x[2, 2])  # a on the edge: triangle 1 has zero area
    x[4, 3] = x[4, 1] + 2.0 * (x[4, 2] - x[4, 1])  # d on the edge line: triangle 2
    x[6, 2] = x[6, 1]  # zero-length shared edge
    x[8, 3, 0] = np.inf
    x[9] = 1.0  # all nodes coincide
    x[11, 0] = x[11, 1] + 1e-13 * (x[11, 0] - x[11, 1])  # below 1e-12 of the longest edge^2
    with pytest.raises(DegenerateElementError) as info:
        call(x)
    np.testing.assert_array_equal(info.value.indices, [2, 4, 6, 8, 9, 11])
    assert "2, 4, 6, 8, 9, 11" in str(info.value)
    # Aspect ratio 1e-6 is still a valid triangle.
    ok = hinge([0.3], h1=1e-6)
    assert np.all(np.isfinite(hinges.dihedral_evaluate(ok, 1.0, 0.0)[2]))


def test_degenerate_error_message_and_pickle():
    bad = np.arange(0, 50, 2)
    x = hinge(np.zeros(50))
    x[bad, 0] = x[bad, 1]
    with pytest.raises(DegenerateElementError) as info:
        hinges.paper_evaluate(x, 1.0)
    err = info.value
    np.testing.assert_array_equal(err.indices, bad)
    assert str(err).startswith("25 degenerate element(s)")
    assert "0, 2, 4, 6, 8, 10, 12, 14, 16, 18, ..." in str(err) and "20" not in str(err)
    clone = pickle.loads(pickle.dumps(err))
    np.testing.assert_array_equal(clone.indices, bad)
    assert str(clone) == str(err)
