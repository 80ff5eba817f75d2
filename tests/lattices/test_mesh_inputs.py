"""from_mesh takes meshio meshes, pyvista datasets and VTK files; to_pyvista hands one back.

Expected triangles and springs are derived by brute force from the cells (every triangle
side, deduplicated), not by the lattice code.
"""

import sys

import numpy as np
import pytest

from springfem import lattices
from springfem.errors import SceneError
from springfem.scene import load_scene

pv = pytest.importorskip("pyvista")


def brute_edges(triangles):
    """Every side of every triangle, as sorted pairs, once."""
    out = set()
    for t in np.asarray(triangles).tolist():
        for i in range(3):
            a, b = t[i], t[(i + 1) % 3]
            out.add((min(a, b), max(a, b)))
    return out


def grid_polydata(rows=3, cols=4):
    """A flat grid of float64 points split into triangles, built by hand."""
    x, y = np.meshgrid(np.arange(cols, dtype=float), np.arange(rows, dtype=float))
    points = np.column_stack([x.ravel(), y.ravel(), np.zeros(rows * cols)])
    tri = []
    for r in range(rows - 1):
        for c in range(cols - 1):
            i = r * cols + c
            tri += [[i, i + 1, i + cols + 1], [i, i + cols + 1, i + cols]]
    tri = np.array(tri)
    faces = np.column_stack([np.full(len(tri), 3), tri]).ravel()
    return pv.PolyData(points, faces=faces), points, tri


def canonical(triangles):
    """Triangles as a set of node sets (orientation and order free)."""
    return {frozenset(t) for t in np.asarray(triangles).tolist()}


@pytest.mark.parametrize("cast", [False, True])
def test_a_pyvista_dataset_is_a_mesh(cast):
    poly, points, tri = grid_polydata()
    mesh = poly.cast_to_unstructured_grid() if cast else poly
    lat = lattices.from_mesh(mesh)
    np.testing.assert_array_equal(lat.points, points)
    assert canonical(lat.triangles) == canonical(tri)
    assert set(map(tuple, lat.springs.tolist())) == brute_edges(tri)
    lengths = [np.linalg.norm(points[a] - points[b]) for a, b in lat.springs.tolist()]
    np.testing.assert_allclose(lat.rest_length, lengths, rtol=1e-15)


@pytest.mark.parametrize("name", ["sheet.vtp", "sheet.vtk", "grid.vtk"])
def test_vtp_and_legacy_vtk_files_load(tmp_path, name):
    poly, points, tri = grid_polydata()
    poly.point_data["tag"] = np.arange(len(points), dtype=float)
    mesh = poly.cast_to_unstructured_grid() if name.startswith("grid") else poly
    mesh.save(tmp_path / name)
    lat = lattices.from_mesh(tmp_path / name)
    np.testing.assert_array_equal(lat.points, points)
    assert canonical(lat.triangles) == canonical(tri)
    np.testing.assert_array_equal(lat.point_data["tag"], np.arange(len(points)))


def test_to_pyvista_hands_back_the_surface_and_the_springs():
    lat = lattices.with_edge_springs(lattices.random(4, 4, seed=1))
    x = lat.points + np.random.default_rng(0).normal(0, 0.05, lat.points.shape)
    surface, springs = lat.to_pyvista(x)
    np.testing.assert_array_equal(surface.points, x)
    np.testing.assert_array_equal(surface.faces.reshape(-1, 4)[:, 1:], lat.triangles)
    np.testing.assert_array_equal(surface.point_data["displacement"], x - lat.points)
    np.testing.assert_array_equal(surface.point_data["row"], lat.point_data["row"])
    np.testing.assert_array_equal(springs.lines.reshape(-1, 3)[:, 1:], lat.springs)
    for name in ("rest_length", "stiffness", "spring_kind"):
        np.testing.assert_array_equal(springs.cell_data[name], getattr(lat, name))
    strain = [np.linalg.norm(x[a] - x[b]) / lat.rest_length[s] - 1
              for s, (a, b) in enumerate(lat.springs.tolist())]
    np.testing.assert_allclose(springs.cell_data["strain"], strain, rtol=1e-12, atol=1e-15)
    # and the surface is a mesh again: the same triangles, springs rebuilt from its edges
    back = lattices.from_mesh(surface)
    np.testing.assert_array_equal(back.triangles, lat.triangles)
    assert back.n_springs == len(brute_edges(lat.triangles))
    assert "displacement" in lat.to_pyvista(x)[0].point_data
    assert "displacement" not in lat.to_pyvista()[0].point_data


def test_quads_say_to_triangulate():
    quads = pv.Plane(i_resolution=2, j_resolution=2)
    quads.points = quads.points.astype(float)
    with pytest.raises(ValueError, match=r"\['quad'\].*triangulate\(\)"):
        lattices.from_mesh(quads)
    assert lattices.from_mesh(quads.triangulate()).n_triangles == 8


def _doubled():
    """Two triangles that do not share their common corners' points (as STL stores them)."""
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    faces = np.array([3, 0, 1, 2, 3, 3, 4, 5])
    return pv.PolyData(points, faces=faces)


def test_coincident_points_suggest_merge_points(tmp_path):
    with pytest.raises(ValueError, match=r"coincident points.*merge_points=True"):
        lattices.from_mesh(_doubled())
    lat = lattices.from_mesh(_doubled(), merge_points=True)
    assert lat.n_nodes == 4 and lat.n_springs == 5  # brute force: a square and its diagonal
    path = tmp_path / "doubled.vtp"
    _doubled().save(path)
    with pytest.raises(SceneError, match=r"^\[lattice\] file: .*merge_points = true"):
        load_scene({"lattice": {"type": "mesh", "file": str(path)}})
    scene = load_scene({"lattice": {"type": "mesh", "file": str(path), "merge_points": True}})
    assert scene.mesh.n_nodes == 4
    with pytest.raises(SceneError, match=r"^\[lattice\] merge_points: expected true or false"):
        load_scene({"lattice": {"type": "mesh", "file": str(path), "merge_points": "yes"}})


def test_another_object_is_a_type_error():
    with pytest.raises(TypeError, match="a pyvista PolyData or UnstructuredGrid, or the path"):
        lattices.from_mesh(42)
    with pytest.raises(TypeError, match="MultiBlock holds several meshes: pass one of its"):
        lattices.from_mesh(pv.MultiBlock([grid_polydata()[0]]))


_WARNING_MSH = """$MeshFormat
2.2 0 8
$EndMeshFormat
$Nodes
4
1 0 0 0
2 1 0 0
3 0 1 0
4 1 1 0
$EndNodes
$Elements
2
1 2 2 0 1 1 2 3
2 2 2 0 1 2 4 3
$EndElements
$Comments
never closed
"""


def test_meshio_prints_nothing_on_a_warning(tmp_path, capfd):
    """meshio warns about the unclosed block on stderr; none of it reaches the terminal."""
    path = tmp_path / "warn.msh"
    path.write_text(_WARNING_MSH)
    lat = lattices.from_mesh(path)
    assert lat.n_nodes == 4 and lat.n_triangles == 2
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_meshio_prints_nothing_on_a_failure_and_the_error_says_it(tmp_path, capfd):
    path = tmp_path / "bad.ply"
    path.write_text("ply\nformat weird 1.0\nend_header\n")
    with pytest.raises(ValueError, match=r"meshio cannot read bad\.ply: .*Couldn't read file"):
        lattices.from_mesh(path)
    bad_vtk = tmp_path / "bad.vtk"
    bad_vtk.write_text("garbage\n")
    with pytest.raises(ValueError, match=r"VTK cannot read bad\.vtk"):
        lattices.from_mesh(bad_vtk)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_without_pyvista_a_vtk_file_goes_to_meshio(tmp_path, monkeypatch):
    import meshio

    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=float)
    meshio.write(tmp_path / "m.vtk", meshio.Mesh(points, [("triangle", [[0, 1, 2], [1, 3, 2]])]))
    (tmp_path / "m.vtp").write_text("<VTKFile/>")
    monkeypatch.setitem(sys.modules, "pyvista", None)  # import now raises ImportError
    assert lattices.from_mesh(tmp_path / "m.vtk").n_triangles == 2
    with pytest.raises(ValueError, match=r"reading \.vtp files needs pyvista"):
        lattices.from_mesh(tmp_path / "m.vtp")
