"""Tests of springfem.lattices: builders (docs/model.md), topology, validation, I/O."""

import re
import sys
import warnings
from pathlib import Path

import meshio
import numpy as np
import pytest

from springfem import lattices as L
from springfem.lattices import Lattice, LatticeWarning

MESHES = Path(__file__).resolve().parents[2] / "meshes"
SIZES = [(2, 2), (2, 5), (5, 2), (3, 3), (4, 7), (8, 8), (13, 10)]


def lengths(lat, points=None):
    x = lat.points if points is None else points
    return np.linalg.norm(x[lat.springs[:, 0]] - x[lat.springs[:, 1]], axis=1)


def brute_edges(triangles):
    """Unique sorted edges and their triangle counts, with Python sets (reference)."""
    count = {}
    for t in triangles.tolist():
        for u, v in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
            e = (min(u, v), max(u, v))
            count[e] = count.get(e, 0) + 1
    return count


def tri_normals(x, tri):
    return np.cross(x[tri[:, 1]] - x[tri[:, 0]], x[tri[:, 2]] - x[tri[:, 0]])


def parts(lat):
    return dict(points=lat.points, triangles=lat.triangles, springs=lat.springs,
                rest_length=lat.rest_length, stiffness=lat.stiffness)


def moebius(n=8, radius=3.0):
    """A Moebius strip: n quads (two triangles each) around a loop with a half twist."""
    u = 2 * np.pi * np.arange(n) / n
    pts = []
    for w in (-1.0, 1.0):  # nodes 0..n-1 bottom, n..2n-1 top
        rho = radius + w * np.cos(u / 2)
        pts.append(np.column_stack([rho * np.cos(u), rho * np.sin(u), w * np.sin(u / 2)]))
    b, t = np.arange(n), np.arange(n, 2 * n)
    quads = [(b[k], b[k + 1], t[k + 1], t[k]) for k in range(n - 1)]
    quads.append((b[n - 1], t[0], b[0], t[n - 1]))  # the twist joins bottom to top
    tri = [(q[0], q[1], q[2]) for q in quads] + [(q[0], q[2], q[3]) for q in quads]
    return np.concatenate(pts), np.array(tri)


# --------------------------------------------------------------------------------------
# builders: counts, positions, rest lengths
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("rows, cols", SIZES)
def test_counts_match_formula(rows, cols):
    lat = L.equilateral(rows, cols)
    n_springs = rows * (cols - 1) + (rows - 1) * (2 * cols - 1)
    assert lat.n_nodes == rows * cols
    assert lat.n_springs == n_springs
    assert lat.n_triangles == 2 * (rows - 1) * (cols - 1)
    assert len(lat.hinges()) == n_springs - 2 * (rows + cols - 2)
    assert lat.n_nodes - len(lat.edges()) + lat.n_triangles == 1  # Euler: a disk
    # the springs are exactly the mesh edges, in sorted order
    np.testing.assert_array_equal(lat.springs, lat.edges())
    assert sorted(brute_edges(lat.triangles)) == [tuple(e) for e in lat.springs.tolist()]
    assert np.all(lat.spring_kind == L.MESH_EDGE)


@pytest.mark.parametrize("rows, cols", [(3, 4), (6, 5)])
def test_positions_and_orientation(rows, cols):
    a = 1.7
    lat = L.equilateral(rows, cols, a=a)
    j, i = lat.point_data["row"], lat.point_data["col"]
    np.testing.assert_array_equal(np.arange(lat.n_nodes), j * cols + i)
    np.testing.assert_allclose(lat.points[:, 0], (i + (j % 2) / 2) * a)
    np.testing.assert_allclose(lat.points[:, 1], j * np.sqrt(3) / 2 * a)
    assert np.all(lat.points[:, 2] == 0)
    assert lat.points[0].tolist() == [0, 0, 0]
    nz = tri_normals(lat.points, lat.triangles)[:, 2]
    np.testing.assert_allclose(nz, np.sqrt(3) / 2 * a**2)  # ccw from +z, equilateral


def test_equilateral_springs_have_length_a():
    lat = L.equilateral(6, 7, a=2.5, k=3.0)
    np.testing.assert_allclose(lengths(lat), 2.5, rtol=1e-14)
    np.testing.assert_array_equal(lat.rest_length, 2.5)
    np.testing.assert_array_equal(lat.stiffness, 3.0)
    energy = 0.5 * np.sum(lat.stiffness * (lengths(lat) - lat.rest_length) ** 2)
    assert energy < 1e-25


@pytest.mark.parametrize("rows, cols", [(4, 4), (7, 9), (10, 3)])
def test_boundary_nodes_are_those_with_fewer_than_six_neighbours(rows, cols):
    lat = L.equilateral(rows, cols)
    nbrs = lat.neighbour_count()
    np.testing.assert_array_equal(lat.boundary_nodes(), nbrs < 6)
    assert nbrs.max() == 6 if min(rows, cols) >= 3 else nbrs.max() < 6
    assert np.count_nonzero(~lat.boundary_nodes()) == (rows - 2) * (cols - 2)


def test_random_lattices_are_seeded_and_bounded():
    a, spread = 2.0, 0.3
    one, two = L.random(6, 6, spread, seed=3, a=a), L.random(6, 6, spread, seed=3, a=a)
    other = L.random(6, 6, spread, seed=4, a=a)
    np.testing.assert_array_equal(one.rest_length, two.rest_length)
    assert not np.allclose(one.rest_length, other.rest_length)
    assert np.all(np.abs(one.rest_length - a) <= a * spread / 2)
    assert one.rest_length.std() > 0.05 * a * spread  # really spread out
    u = np.random.default_rng(3).uniform(-0.5, 0.5, one.n_springs)  # drawn in spring order
    np.testing.assert_allclose(one.rest_length, a * (1 + spread * u))
    np.testing.assert_array_equal(one.points, L.equilateral(6, 6, a=a).points)
    np.testing.assert_array_equal(L.random(4, 4, spread=0.0).rest_length, 1.0)


@pytest.mark.parametrize("spread", [2.0, -0.1, np.nan, "0.1"])
def test_random_rejects_bad_spread(spread):
    with pytest.raises(ValueError, match="spread"):
        L.random(4, 4, spread=spread)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: L.equilateral(1, 4), "rows"),
        (lambda: L.equilateral(4, 1), "cols"),
        (lambda: L.equilateral(4.0, 4), "rows"),
        (lambda: L.equilateral(4, 4, a=0), "a must be positive"),
        (lambda: L.equilateral(4, 4, a=-1.0), "a must be positive"),
        (lambda: L.random(4, 4, a=np.inf), "a must be a finite"),
        (lambda: L.puckered(5, 5, a_m=0.0), "a_m"),
        (lambda: L.puckered(5, 5, a_l=-1.1), "a_l"),
    ],
)
def test_builders_reject_bad_arguments(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# --------------------------------------------------------------------------------------
# puckered lattices
# --------------------------------------------------------------------------------------


def centre_springs(lat, c):
    """Rest lengths and rim colours of the six springs of centre c, by angle."""
    mine = np.flatnonzero((lat.springs == c).any(axis=1))
    other = lat.springs[mine].sum(axis=1) - c
    d = lat.points[other] - lat.points[c]
    order = np.argsort(np.arctan2(d[:, 1], d[:, 0]))
    return lat.rest_length[mine[order]], lat.point_data["colour"][other[order]]


@pytest.mark.parametrize("rows, cols", [(5, 5), (8, 9), (12, 13)])
def test_puckered_colouring_is_proper(rows, cols):
    lat = L.puckered(rows, cols)
    colour = lat.point_data["colour"]
    assert colour[0] == 0  # phase: corner (0, 0) is colour 0
    assert set(np.unique(colour)) == {0, 1, 2}
    assert np.all(colour[lat.springs[:, 0]] != colour[lat.springs[:, 1]])
    # plain (i - j) mod 3 in offset-row indices is not a proper colouring
    naive = (lat.point_data["col"] - lat.point_data["row"]) % 3
    assert np.any(naive[lat.springs[:, 0]] == naive[lat.springs[:, 1]])


@pytest.mark.parametrize("rows, cols, n_apex", [(2, 2, 0), (3, 3, 1), (5, 5, 3), (9, 9, 18)])
def test_apex_count(rows, cols, n_apex):
    lat = L.puckered(rows, cols)
    apex = lat.point_data["apex"]
    assert apex.dtype == bool and apex.sum() == n_apex
    # reference: colour-0 nodes with six nodes at distance a (geometry, not topology)
    x = lat.points
    six = (np.abs(np.linalg.norm(x[:, None] - x[None], axis=2) - 1) < 1e-9).sum(axis=1) == 6
    np.testing.assert_array_equal(apex, six & (lat.point_data["colour"] == 0))


@pytest.mark.parametrize("rotate", [True, False])
def test_puckered_centres_alternate_and_columns_swap(rotate):
    a_m, a_l, a = 1.05, 1.15, 2.0
    lat = L.puckered(11, 12, a_m, a_l, rotate=rotate, a=a)
    apex = np.flatnonzero(lat.point_data["apex"])
    x = lat.points[apex, 0]
    column = np.round((x - x.min()) / (1.5 * a)).astype(int)
    np.testing.assert_allclose((x - x.min()) / (1.5 * a), column, atol=1e-12)
    assert len(np.unique(column)) >= 5
    n_swapped = 0
    for c, col in zip(apex, column):
        rest, rim_colour = centre_springs(lat, c)
        assert len(rest) == 6
        np.testing.assert_array_equal(rim_colour[::2], rim_colour[0])  # rims alternate
        np.testing.assert_allclose(rest[::2], rest[0])  # so do the lengths
        np.testing.assert_allclose(rest[1::2], rest[1])
        swapped = rotate and col % 2 == 1
        expected_1 = a_l if swapped else a_m  # length of the centre-to-colour-1 springs
        np.testing.assert_allclose(rest[rim_colour == 1], expected_1 * a)
        np.testing.assert_allclose(rest[rim_colour == 2], (a_m + a_l - expected_1) * a)
        n_swapped += swapped
    assert (n_swapped > 0) == rotate
    rim = ~lat.point_data["apex"][lat.springs].any(axis=1)
    np.testing.assert_array_equal(lat.rest_length[rim], a)


def test_puckered_variants():
    sym = L.puckered_symmetric(7, 7, a_p=1.1)
    on_centre = sym.point_data["apex"][sym.springs].any(axis=1)
    np.testing.assert_allclose(sym.rest_length[on_centre], 1.1)
    np.testing.assert_array_equal(sym.rest_length[~on_centre], 1.0)
    equal = L.puckered_equal(7, 7)
    np.testing.assert_array_equal(equal.rest_length, 1.0)
    np.testing.assert_array_equal(equal.point_data["apex"], sym.point_data["apex"])
    # a_m = a_l makes rotation irrelevant
    np.testing.assert_array_equal(
        L.puckered(7, 7, 1.1, 1.1, rotate=True).rest_length, sym.rest_length
    )


# --------------------------------------------------------------------------------------
# hinges and edge springs
# --------------------------------------------------------------------------------------


def cyclic(t):
    t = list(t)
    return {tuple(t[k:] + t[:k]) for k in range(3)}


@pytest.mark.parametrize("rows, cols", [(2, 2), (4, 6), (7, 5)])
def test_hinges_follow_the_convention(rows, cols):
    lat = L.random(rows, cols, seed=1)
    h = lat.hinges()
    count = brute_edges(lat.triangles)
    interior = sorted(e for e, n in count.items() if n == 2)
    assert h.shape == (len(interior), 4) and h.dtype == np.int64
    assert [tuple(e) for e in h[:, 1:3].tolist()] == interior  # b < c, sorted by edge
    oriented = set().union(*(cyclic(t) for t in lat.triangles.tolist()))
    for a, b, c, d in h.tolist():
        assert (a, b, c) in oriented and (d, c, b) in oriented
    x = lat.points
    n1 = np.cross(x[h[:, 1]] - x[h[:, 0]], x[h[:, 2]] - x[h[:, 0]])
    n2 = np.cross(x[h[:, 2]] - x[h[:, 3]], x[h[:, 1]] - x[h[:, 3]])
    assert np.all(n1[:, 2] > 0) and np.all(n2[:, 2] > 0)
    np.testing.assert_allclose(n1[:, :2], 0, atol=1e-14)
    assert lat.hinges() is h  # cached
    np.testing.assert_allclose(np.linalg.norm(x[h[:, 0]] - x[h[:, 3]], axis=1), np.sqrt(3))


def _second_shell_by_distance(x, a=1.0):
    """Brute force over all node pairs: sqrt(3) a apart, one of them with < 6 neighbours."""
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    boundary = (np.abs(d - a) < 1e-9).sum(axis=1) < 6
    i, j = np.nonzero(np.triu(np.abs(d - np.sqrt(3) * a) < 1e-9))
    return {(int(p), int(q)) for p, q in zip(i, j) if boundary[p] or boundary[q]}


def _second_shell_by_offsets(rows, cols):
    """Enumerate second-shell pairs by lattice offsets in (i, j) indices of offset rows."""
    pairs = set()
    for j in range(rows):
        for i in range(cols):
            s = j % 2  # odd rows are shifted by a/2 to the right
            # the six sqrt(3) a offsets: (+-3/2, +-sqrt3/2) and (0, +-sqrt3)
            offsets = [(0, 2), (0, -2), (1 + s, 1), (s - 2, 1), (1 + s, -1), (s - 2, -1)]
            for di, dj in offsets:
                p, q = i + di, j + dj
                if 0 <= p < cols and 0 <= q < rows:
                    pairs.add(tuple(sorted((j * cols + i, q * cols + p))))
    inner = lambda i, j: 0 < i < cols - 1 and 0 < j < rows - 1  # noqa: E731
    on_boundary = {j * cols + i for j in range(rows) for i in range(cols) if not inner(i, j)}
    return {p for p in pairs if p[0] in on_boundary or p[1] in on_boundary}


@pytest.mark.parametrize("n, count", [(4, 22), (7, 58), (8, 70), (10, 94)])
def test_edge_spring_counts_and_pairs_match_lattice_offsets(n, count):
    lat = L.puckered(n, n)
    out = L.with_edge_springs(lat)
    new = {tuple(p) for p in out.springs[out.spring_kind == L.EDGE_SPRING].tolist()}
    assert len(new) == count
    assert new == _second_shell_by_offsets(n, n) == _second_shell_by_distance(lat.points)
    # the zig-zag sides: node (0, j) and node (0, j + 2) are joined on every row
    cols = n
    assert all((j * cols, (j + 2) * cols) in new for j in range(n - 2))


def test_edge_springs_on_a_mesh_lattice_keep_sqrt3_pairs_and_drop_straight_pairs():
    # a flat triangulated hexagon of side 3, built from the lattice and read back as a mesh
    big = L.equilateral(9, 9)
    centre = big.points[4 * 9 + 4]
    keep = np.linalg.norm(big.points - centre, axis=1) < 3.01
    tri = big.triangles[keep[big.triangles].all(axis=1)]
    used = np.unique(tri)
    remap = -np.ones(big.n_nodes, dtype=int)
    remap[used] = np.arange(len(used))
    mesh = meshio.Mesh(big.points[used] * 2.0, [("triangle", remap[tri])])
    lat = L.from_mesh(mesh)
    out = L.with_edge_springs(lat)
    new = {tuple(p) for p in out.springs[out.spring_kind == L.EDGE_SPRING].tolist()}
    assert new == _second_shell_by_distance(lat.points, a=2.0)
    assert len(new) > 0


def test_edge_springs_only_at_the_boundary_and_relaxed():
    lat = L.random(6, 7, seed=2)
    lat.stiffness[:] = 2.0
    out = L.with_edge_springs(lat)
    extra = out.spring_kind == L.EDGE_SPRING
    assert extra.sum() > 0 and out.n_springs == lat.n_springs + extra.sum()
    np.testing.assert_array_equal(out.springs[~extra], lat.springs)
    new = out.springs[extra]
    assert np.all(lat.boundary_nodes()[new].any(axis=1))
    np.testing.assert_allclose(out.rest_length[extra], lengths(out)[extra])  # zero energy
    np.testing.assert_allclose(out.rest_length[extra], np.sqrt(3), rtol=1e-14)
    np.testing.assert_allclose(out.stiffness[extra], 0.2)  # ratio * mean mesh-edge k
    keys = {tuple(sorted(s)) for s in out.springs.tolist()}
    assert len(keys) == out.n_springs  # no duplicates, nothing joined twice
    assert {tuple(s) for s in new.tolist()} == _second_shell_by_distance(lat.points)
    assert L.with_edge_springs(out).n_springs == out.n_springs  # idempotent


def test_edge_springs_reference_and_stiffness():
    lat = L.equilateral(5, 5)
    ref = lat.points * 1.1 + [0, 0, 0.3]
    out = L.with_edge_springs(lat, ratio=0.5, reference=ref, k=4.0)
    extra = out.spring_kind == L.EDGE_SPRING
    np.testing.assert_allclose(out.rest_length[extra], 1.1 * np.sqrt(3))
    np.testing.assert_allclose(lengths(out, ref)[extra], out.rest_length[extra])
    np.testing.assert_array_equal(out.stiffness[extra], 2.0)
    with pytest.raises(ValueError, match="reference"):
        L.with_edge_springs(lat, reference=ref[:-1])
    with pytest.raises(ValueError, match="ratio"):
        L.with_edge_springs(lat, ratio=0)


# --------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------


def perturbed(**change):
    """Arguments of a valid 4 x 5 lattice with some of them replaced."""
    lat = L.equilateral(4, 5)
    args = {k: np.array(v) for k, v in parts(lat).items()}
    for key, fix in change.items():
        fix(args[key])
    return args


def _set(index, value):
    def fix(arr):
        arr[index] = value
    return fix


INVALID = [
    ("nan point", dict(points=_set((3, 1), np.nan)), r"points \[3\] have NaN"),
    ("inf point", dict(points=_set((7, 2), np.inf)), r"points \[7\] have NaN or infinite"),
    ("coincident", dict(points=_set(12, [0.0, 0.0, 0.0])), r"coincident points .*\(0, 12\)"),
    ("out of range", dict(triangles=_set((5, 2), 20)), r"triangles \[5\] have node indices"),
    ("negative", dict(triangles=_set((6, 0), -1)), r"triangles \[6\] have node indices"),
    ("repeated", dict(triangles=_set((4, 1), 2)), r"triangles \[4\] repeat a node"),
    ("rest 0", dict(rest_length=_set(7, 0.0)), r"springs \[7\] have non-positive .*rest"),
    ("rest nan", dict(rest_length=_set([2, 9], np.nan)), r"springs \[2, 9\] have non-pos"),
    ("k < 0", dict(stiffness=_set(3, -1.0)), r"springs \[3\] have non-positive .*stiffn"),
    ("k inf", dict(stiffness=_set(30, np.inf)), r"springs \[30\] have .*stiffnesses"),
    ("spring node", dict(springs=_set((2, 1), 20)), r"springs \[2\] reference nodes"),
    ("self spring", dict(springs=_set(4, [3, 3])), r"springs \[4\] join a node to itself"),
]


@pytest.mark.parametrize("change, match", [c[1:] for c in INVALID], ids=[c[0] for c in INVALID])
def test_invalid_lattices_raise_with_indices(change, match):
    args = perturbed(**change)
    with pytest.raises(ValueError, match=match):
        Lattice(**args)
    Lattice(**args, validate=False)  # the checks are what raises


def test_unused_point_duplicate_triangle_and_nonmanifold_edge():
    lat = L.equilateral(4, 5)
    args = parts(lat)
    with pytest.raises(ValueError, match=r"points \[20\] belong to no triangle"):
        Lattice(**{**args, "points": np.vstack([lat.points, [9.0, 9.0, 0.0]])})
    tri = np.vstack([lat.triangles, lat.triangles[5, [1, 2, 0]]])
    with pytest.raises(ValueError, match=r"duplicate triangles .*\(5, 24\)"):
        Lattice(**{**args, "triangles": tri})  # interior: each edge gets three triangles
    tri = np.vstack([lat.triangles, lat.triangles[0, ::-1]])
    with pytest.raises(ValueError, match=r"duplicate triangles .*\(0, 24\)"):
        Lattice(**{**args, "triangles": tri})  # corner: two boundary edges, now doubled
    b, c = lat.hinges()[3, 1:3]  # an interior edge gets a third triangle
    tri = np.vstack([lat.triangles, [b, c, 20]])
    pts = np.vstack([lat.points, [1.0, 1.0, 1.0]])
    with pytest.raises(ValueError, match=rf"edges \(node pairs\) \[\({b}, {c}\)\] are shared"):
        Lattice(**{**args, "points": pts, "triangles": tri})
    with pytest.raises(ValueError, match=r"point_data\['w'\] must have shape \(20,\)"):
        Lattice(**args, point_data={"w": np.zeros(19)})


def test_moebius_strip_is_rejected():
    points, tri = moebius()
    springs = np.unique(np.sort(np.vstack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]),
                                axis=1), axis=0)
    with pytest.raises(ValueError, match="not orientable"):
        Lattice(points, tri, springs, 1.0, 1.0)
    # the same strip without the twist (an annulus) is fine after re-orientation
    ann_pts = points.copy()
    ann_pts[:, 2] = 0
    n = len(points) // 2
    ann_pts[:, :2] *= np.where(np.arange(2 * n) < n, 1.0, 1.5)[:, None]
    ann_tri = tri[: n - 1].tolist() + tri[n: 2 * n - 1].tolist()
    ann_tri += [[n - 1, 0, n], [n - 1, n, 2 * n - 1]]
    ann = Lattice(ann_pts, ann_tri, springs, 1.0, 1.0)
    assert ann.n_nodes - len(ann.edges()) + ann.n_triangles == 0  # annulus


def canonical(tri):
    """Rotate each triangle cyclically so that its smallest node comes first."""
    k = np.argmin(tri, axis=1)[:, None]
    return np.take_along_axis(tri, (k + np.arange(3)) % 3, axis=1)


def test_inconsistent_orientation_is_repaired_with_a_warning():
    lat = L.random(5, 6, seed=0)
    tri = np.array(lat.triangles)
    tri[[0, 10, 11]] = tri[[0, 10, 11]][:, ::-1]  # includes the BFS root
    with pytest.warns(LatticeWarning, match="flipped 3 of 40 triangles"):
        fixed = Lattice(**{**parts(lat), "triangles": tri})
    np.testing.assert_array_equal(canonical(fixed.triangles), lat.triangles)  # majority kept
    np.testing.assert_array_equal(fixed.hinges(), lat.hinges())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mirrored = Lattice(**{**parts(lat), "triangles": lat.triangles[:, ::-1]})
    assert np.all(tri_normals(mirrored.points, mirrored.triangles)[:, 2] < 0)


def test_triangle_inequality_warning_names_triangles():
    lat = L.equilateral(4, 5)
    rest = lat.rest_length.copy()
    s = np.flatnonzero((lat.springs == [6, 7]).all(axis=1))[0]
    rest[s] = 2.5
    on_edge = [t for t, tr in enumerate(lat.triangles.tolist()) if {6, 7} <= set(tr)]
    assert len(on_edge) == 2
    with pytest.warns(LatticeWarning, match=re.escape(str(on_edge)) + ".*triangle inequality"):
        Lattice(**{**parts(lat), "rest_length": rest})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rest[s] = 1.999  # still possible
        Lattice(**{**parts(lat), "rest_length": rest})
        L.random(10, 10, spread=0.6, seed=0)  # lengths in [0.7, 1.3]: always possible
    with pytest.warns(LatticeWarning, match="triangle inequality"):
        L.random(10, 10, spread=1.0, seed=0)  # lengths in [0.5, 1.5]: not always


def _python_calls(fn):
    """Number of Python-level function calls made while running ``fn()``."""
    calls = 0

    def count(frame, event, arg):
        nonlocal calls
        calls += event == "call"

    sys.setprofile(count)
    try:
        fn()
    finally:
        sys.setprofile(None)
    return calls


def test_validation_is_vectorised():
    # building, validating and adding edge springs makes as many Python calls for 90 000
    # nodes as for 100: no per-node or per-element Python loop
    small = _python_calls(lambda: L.with_edge_springs(L.random(10, 10, seed=0)))
    large = _python_calls(lambda: L.with_edge_springs(L.random(300, 300, seed=0)))
    assert large < 1.2 * small + 50, (small, large)


# --------------------------------------------------------------------------------------
# copies, meshio round trip, files
# --------------------------------------------------------------------------------------


def assert_same(lat, other):
    for name in ("points", "triangles", "springs", "rest_length", "stiffness", "spring_kind"):
        x, y = getattr(lat, name), getattr(other, name)
        assert x.dtype == y.dtype, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    assert lat.point_data.keys() == other.point_data.keys()
    for name, arr in lat.point_data.items():
        assert arr.dtype == other.point_data[name].dtype, name
        np.testing.assert_array_equal(arr, other.point_data[name], err_msg=name)


def test_copy_shares_topology():
    lat = L.puckered(5, 6)
    x = lat.points + [0, 0, 1.0]
    new = lat.copy(x)
    np.testing.assert_array_equal(new.points, x)
    assert new.triangles is lat.triangles and new.hinges() is lat.hinges()
    assert not lat.triangles.flags.writeable and not lat.springs.flags.writeable
    new.rest_length[0] = 9.0
    assert lat.rest_length[0] != 9.0
    assert np.array_equal(lat.copy().points, lat.points) and lat.copy().points is not lat.points
    with pytest.raises(ValueError, match="shape"):
        lat.copy(x[:-1])
    x[4, 0] = np.nan
    with pytest.raises(ValueError, match=r"points \[4\]"):
        lat.copy(x)


def test_meshio_round_trip(tmp_path):
    lat = L.with_edge_springs(L.puckered(6, 7, a=1.3))
    lat.stiffness[5] = 7.0
    mesh = lat.to_meshio()
    assert [b.type for b in mesh.cells] == ["triangle", "line"]
    np.testing.assert_array_equal(mesh.cell_data["rest_length"][0], 0)
    np.testing.assert_array_equal(mesh.cell_data["spring_kind"][1], lat.spring_kind)
    again = L.from_mesh(mesh)
    assert_same(lat, again)
    assert again.a == 1.3
    path = tmp_path / "lattice.vtu"
    meshio.write(path, mesh)
    from_file = L.from_mesh(path)
    assert_same(lat, from_file)
    assert from_file.a == pytest.approx(1.3)  # median edge length of the flat sheet
    assert repr(from_file).startswith(f"Lattice(42 nodes, {lat.n_springs} springs")


def test_from_mesh_edges_become_springs():
    lat = L.random(4, 5, seed=0)
    mesh = meshio.Mesh(lat.points, [("triangle", np.array(lat.triangles)), ("vertex", [[0]])])
    plain = L.from_mesh(mesh)
    np.testing.assert_array_equal(plain.springs, lat.springs)
    np.testing.assert_allclose(plain.rest_length, 1.0)  # current lengths
    assert plain.n_springs == len(plain.edges())
    two = L.from_mesh(mesh, rest_length=2.0, stiffness=np.arange(1.0, lat.n_springs + 1))
    np.testing.assert_array_equal(two.rest_length, 2.0)
    np.testing.assert_array_equal(two.stiffness, np.arange(1, lat.n_springs + 1))
    np.testing.assert_array_equal(L.from_mesh(mesh, rest_length=lat.rest_length).rest_length,
                                  lat.rest_length)
    with pytest.raises(ValueError, match="rest_length"):
        L.from_mesh(mesh, rest_length="relaxed")
    with pytest.raises(ValueError, match="rest_length"):
        L.from_mesh(mesh, rest_length=np.ones(3))


def test_from_mesh_rejects_bad_meshes(tmp_path):
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=float)
    with pytest.raises(ValueError, match=r"unsupported cell types \['quad'\]"):
        L.from_mesh(meshio.Mesh(pts, [("triangle", [[0, 1, 2]]), ("quad", [[0, 1, 2, 3]])]))
    with pytest.raises(ValueError, match="no triangle cells"):
        L.from_mesh(meshio.Mesh(pts, [("line", [[0, 1], [1, 2]])]))
    missing = tmp_path / "nothing_here.msh"
    with pytest.raises(FileNotFoundError, match="nothing_here.msh"):
        L.from_mesh(missing)
    dup = meshio.Mesh(np.vstack([pts, pts[2]]), [("triangle", [[0, 1, 2], [0, 4, 3]])])
    with pytest.raises(ValueError, match=r"coincident points .*\(2, 4\)"):
        L.from_mesh(dup)
    merged = L.from_mesh(dup, merge_points=True)
    assert merged.n_nodes == 4 and merged.triangles.tolist() == [[0, 1, 2], [0, 2, 3]]


def test_stl_file_is_merged(tmp_path):
    strip = L.equilateral(3, 6)
    path = tmp_path / "strip.stl"
    meshio.write(path, meshio.Mesh(strip.points, [("triangle", np.array(strip.triangles))]))
    lat = L.from_mesh(path)
    assert (lat.n_nodes, lat.n_springs, lat.n_triangles) == (18, 37, 20)
    np.testing.assert_allclose(lat.rest_length, 1.0, rtol=1e-6)  # STL stores float32


def test_sample_meshes_load():
    disk = L.from_mesh(MESHES / "disk.msh")
    assert 80 <= disk.n_nodes <= 120
    assert disk.n_nodes - len(disk.edges()) + disk.n_triangles == 1  # Euler: a disk
    r = np.linalg.norm(disk.points[:, :2], axis=1)
    np.testing.assert_allclose(r[disk.boundary_nodes()], 5.0, rtol=1e-9)
    assert np.all(r[~disk.boundary_nodes()] < 4.99)
    assert 0.9 < disk.rest_length.min() and disk.rest_length.max() < 1.45
    assert np.all(tri_normals(disk.points, disk.triangles)[:, 2] > 0)
    strip = L.from_mesh(MESHES / "strip.obj")
    ref = L.equilateral(3, 20)
    assert strip.n_nodes - len(strip.edges()) + strip.n_triangles == 1
    np.testing.assert_array_equal(strip.triangles, ref.triangles)
    np.testing.assert_allclose(strip.points, ref.points, atol=1e-12)
    np.testing.assert_array_equal(strip.springs, ref.springs)
