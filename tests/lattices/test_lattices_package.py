"""Tests of the springfem.lattices package: its public names, its boundary routine, its rules.

The package replaced a single module; the names and signatures below are those of that
module (written out here, not read from the code), so anything that used it keeps working.
"""

import ast
import inspect
import math
from pathlib import Path

import meshio
import numpy as np
import pytest

import springfem
from springfem import lattices as L
from springfem.analysis import geometry

PACKAGE = Path(L.__file__).resolve().parent
MESHES = Path(__file__).resolve().parents[2] / "meshes"

#: Public names of the former module springfem/lattices.py and their signatures
#: (None: not a callable).
OLD_NAMES = {
    "Lattice": "(points, triangles, springs, rest_length, stiffness, spring_kind=None, "
               "point_data=None, a=1.0, validate=True)",
    "LatticeWarning": None,
    "MESH_EDGE": None,
    "EDGE_SPRING": None,
    "SQRT3": None,
    "equilateral": "(rows, cols, a=1.0, *, k=1.0)",
    "random": "(rows, cols, spread=0.1, seed=0, a=1.0, *, k=1.0)",
    "puckered": "(rows, cols, a_m=1.05, a_l=1.15, rotate=True, a=1.0, *, k=1.0)",
    "puckered_symmetric": "(rows, cols, a_p=1.1, a=1.0, *, k=1.0)",
    "puckered_equal": "(rows, cols, a=1.0, *, k=1.0)",
    "from_mesh": "(mesh_or_path, rest_length='current', stiffness=1.0, *, a=None, "
                 "merge_points=None, degenerate='error')",
    "with_edge_springs": "(lattice, ratio=0.1, reference=None, k=None, *, max_distance=1.9)",
    "spring_lengths": "(springs, x)",
}
#: The former module's ``__all__``.
OLD_ALL = ["Lattice", "LatticeWarning", "MESH_EDGE", "EDGE_SPRING", "equilateral", "random",
           "puckered", "puckered_symmetric", "puckered_equal", "from_mesh",
           "with_edge_springs", "spring_lengths"]
#: Public names that replaced private ones other modules imported, with their signatures.
NEW_NAMES = {
    "boundary_nodes": "(triangles, n_nodes)",
    "colour": "(i, j)",
    "puckered_rest": "(on_centre, rim_colour, swapped, a_m, a_l, a)",
}
#: Methods and properties of the former Lattice class.
OLD_METHODS = {
    "edges": "(self)",
    "hinges": "(self)",
    "neighbour_count": "(self)",
    "boundary_nodes": "(self)",
    "copy": "(self, points=None)",
    "to_meshio": "(self)",
}


# --------------------------------------------------------------------------------------
# public names
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name, signature", {**OLD_NAMES, **NEW_NAMES}.items())
def test_every_public_name_is_there_with_its_signature(name, signature):
    obj = getattr(L, name)
    if signature is not None:
        assert str(inspect.signature(obj)) == signature
        assert obj.__doc__ and obj.__doc__.strip()


def test_all_lists_the_old_names_and_the_new_public_ones():
    assert set(OLD_ALL) <= set(L.__all__)
    assert set(NEW_NAMES) <= set(L.__all__)
    assert len(L.__all__) == len(set(L.__all__))
    namespace = {}
    exec("from springfem.lattices import *", namespace)
    assert set(L.__all__) <= set(namespace)


def test_constants_and_the_lattice_class_keep_their_values_and_methods():
    assert (L.MESH_EDGE, L.EDGE_SPRING) == (0, 1)
    assert L.SQRT3 == math.sqrt(3.0)
    assert issubclass(L.LatticeWarning, UserWarning)
    for name, signature in OLD_METHODS.items():
        assert str(inspect.signature(getattr(L.Lattice, name))) == signature
    for name in ("n_nodes", "n_springs", "n_triangles"):
        assert isinstance(inspect.getattr_static(L.Lattice, name), property)
    assert springfem.lattices is L


def test_no_module_imports_a_private_name_of_another_package():
    """Outside springfem.lattices only the transitional ``_positive`` may be imported."""
    allowed = {"_positive"}
    offenders = []
    for path in sorted(Path(springfem.__file__).parent.rglob("*.py")):
        if PACKAGE in path.parents:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
                    "springfem.lattices"):
                offenders += [(path.name, a.name) for a in node.names
                              if a.name.startswith("_") and a.name not in allowed]
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id == "lattices" and node.attr.startswith("_")):
                offenders.append((path.name, node.attr))
    assert offenders == []


@pytest.mark.parametrize("path", sorted(PACKAGE.glob("*.py")), ids=lambda p: p.name)
def test_submodules_are_small_and_say_what_they_do(path):
    text = path.read_text()
    assert len(text.splitlines()) <= 600
    doc = ast.get_docstring(ast.parse(text))
    assert doc and doc.splitlines()[0].strip().endswith(".")


# --------------------------------------------------------------------------------------
# the boundary routine
# --------------------------------------------------------------------------------------


def brute_boundary(triangles, n_nodes):
    """Nodes on an edge used by exactly one triangle, or in no triangle, by Python loops."""
    count = {}
    for t in np.asarray(triangles).tolist():
        for u, v in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
            count[frozenset((u, v))] = count.get(frozenset((u, v)), 0) + 1
    on = {node for edge, c in count.items() if c == 1 for node in edge}
    used = {node for t in np.asarray(triangles).tolist() for node in t}
    return np.array([i in on or i not in used for i in range(n_nodes)])


def holed_lattice():
    """A mesh lattice with a hole: two adjacent interior triangles removed from a patch."""
    base = L.random(8, 9, seed=3)
    keep = np.ones(base.n_triangles, dtype=bool)
    keep[[40, 41]] = False  # the up and down triangle of one interior cell
    mesh = meshio.Mesh(base.points, [("triangle", base.triangles[keep])])
    return L.from_mesh(mesh)


def mesh_lattices():
    return {"random": L.random(7, 11, spread=0.2, seed=5),
            "disk": L.from_mesh(MESHES / "disk.msh"),
            "holed": holed_lattice()}


@pytest.mark.parametrize("name", ["random", "disk", "holed"])
def test_boundary_matches_brute_force(name):
    lat = mesh_lattices()[name]
    ref = brute_boundary(lat.triangles, lat.n_nodes)
    assert ref.any() and not ref.all()
    for got in (lat.boundary_nodes(), L.boundary_nodes(lat.triangles, lat.n_nodes),
                geometry.boundary_nodes(lat.triangles, lat.n_nodes)):
        assert got.dtype == bool and got.shape == (lat.n_nodes,)
        np.testing.assert_array_equal(got, ref)


def test_hole_adds_an_inner_boundary_of_four_nodes():
    lat, base = holed_lattice(), L.random(8, 9, seed=3)
    assert lat.boundary_nodes().sum() == base.boundary_nodes().sum() + 4


def test_geometry_uses_the_lattices_boundary_routine():
    assert geometry.boundary_nodes is L.boundary_nodes


def test_boundary_of_raw_triangles_edge_cases():
    # a closed fan (cone) without its base: the apex is interior, node 4 is in no triangle
    fan = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1]], dtype=np.int32)
    np.testing.assert_array_equal(L.boundary_nodes(fan, 5), brute_boundary(fan, 5))
    assert L.boundary_nodes(fan, 5).tolist() == [False, True, True, True, True]
    # a closed surface (tetrahedron) has no boundary, orientation does not matter
    tet = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [0, 2, 3]])
    assert not L.boundary_nodes(tet, 4).any()
    assert not L.boundary_nodes(tet[:, ::-1], 4).any()
    assert L.boundary_nodes(np.empty((0, 3), dtype=int), 3).tolist() == [True] * 3
    with pytest.raises(ValueError, match="int array"):
        L.boundary_nodes(fan.astype(float), 5)
    with pytest.raises(ValueError, match=r"outside \[0, 3\)"):
        L.boundary_nodes(fan, 3)


def test_unvalidated_lattice_flags_unused_nodes_like_geometry():
    lat = L.equilateral(3, 3)
    extra = L.Lattice(np.r_[lat.points, [[9.0, 9.0, 0.0]]], lat.triangles, lat.springs,
                      1.0, 1.0, validate=False)
    np.testing.assert_array_equal(extra.boundary_nodes(), np.r_[lat.boundary_nodes(), True])


# --------------------------------------------------------------------------------------
# the puckered rules
# --------------------------------------------------------------------------------------


def test_colour_classes_are_sqrt3_sublattices():
    """Same-colour nodes are never neighbours: the closest two are sqrt(3) a apart."""
    rows, cols = 9, 10
    lat = L.equilateral(rows, cols)
    c = L.colour(lat.point_data["col"], lat.point_data["row"])
    assert c[0] == 0 and set(c.tolist()) == {0, 1, 2}
    x = lat.points[:, :2]
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    same = (c[:, None] == c[None]) & ~np.eye(len(c), dtype=bool)
    np.testing.assert_allclose(d[same].min(), math.sqrt(3.0), rtol=1e-12)
    assert np.all(d[~same & ~np.eye(len(c), dtype=bool)] >= 1.0 - 1e-12)
    np.testing.assert_array_equal(c, L.puckered(rows, cols).point_data["colour"])


def test_puckered_rest_follows_its_rule_element_by_element():
    rng = np.random.default_rng(0)
    on = rng.random(50) < 0.6
    rim = rng.integers(1, 3, 50)
    swapped = rng.random(50) < 0.5
    got = L.puckered_rest(on, rim, swapped, 1.05, 1.15, 2.0)
    for s in range(50):
        if not on[s]:
            want = 2.0
        elif (rim[s] == 1) != swapped[s]:
            want = 1.05 * 2.0
        else:
            want = 1.15 * 2.0
        assert got[s] == pytest.approx(want, rel=1e-15)
