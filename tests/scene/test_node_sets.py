"""Named node sets in scenes: "boundary", "corners", a box and a circle.

Each set is checked against a derivation of its own: the rim of a rows x cols sheet
enumerated from rows and columns, the edges that belong to exactly one triangle counted by
brute force, and point-in-region loops over the nodes.
"""

import math
from pathlib import Path

import numpy as np
import pytest

import springfem
from springfem import lattices
from springfem.errors import SceneError
from springfem.scene import load_scene
from springfem.scene.parts import build

ROOT = Path(__file__).resolve().parents[2]
DISK = ROOT / "meshes" / "disk.msh"


def scene(fixed=None, lattice=None, **tables):
    lat = lattice or {"type": "equilateral", "rows": 5, "cols": 7}
    out = {"lattice": lat, **tables}
    if fixed is not None:
        out["constraints"] = {"fixed": fixed}
    return out


def rim(rows, cols):
    """The rim of a rows x cols sheet (node i of row j is j * cols + i)."""
    return sorted({j * cols + i for j in range(rows) for i in range(cols)
                   if j in (0, rows - 1) or i in (0, cols - 1)})


def single_triangle_edge_nodes(triangles):
    """Nodes on an edge that belongs to exactly one triangle (brute-force count)."""
    count = {}
    for t in np.asarray(triangles).tolist():
        for k in range(3):
            e = tuple(sorted((t[k], t[(k + 1) % 3])))
            count[e] = count.get(e, 0) + 1
    return sorted({v for e, c in count.items() if c == 1 for v in e})


@pytest.mark.parametrize("typ", ["equilateral", "random", "puckered"])
@pytest.mark.parametrize("rows, cols", [(5, 7), (6, 4)])
def test_boundary_of_a_builder_sheet_is_its_rim(typ, rows, cols):
    s = load_scene(scene("boundary", {"type": typ, "rows": rows, "cols": cols}))
    assert s["constraints"]["fixed"] == rim(rows, cols)


def test_boundary_of_a_mesh_is_its_single_triangle_edges():
    s = load_scene(scene("boundary", {"type": "mesh", "file": str(DISK)}))
    lat = lattices.from_mesh(DISK)
    want = single_triangle_edge_nodes(lat.triangles)
    assert s["constraints"]["fixed"] == want
    assert want == list(range(61, 91))  # the disk's round rim of 30 nodes


@pytest.mark.parametrize("rows, cols", [(5, 7), (6, 4), (2, 2)])
def test_corners_of_a_builder_sheet(rows, cols):
    s = load_scene(scene("corners", {"type": "puckered", "rows": rows, "cols": cols}))
    assert s["constraints"]["fixed"] == sorted({0, cols - 1, (rows - 1) * cols,
                                                rows * cols - 1})


def test_corners_of_a_rectangular_mesh(tmp_path):
    """A mesh without row and column data: the corners of its bounding rectangle."""
    pv = pytest.importorskip("pyvista")
    grid = pv.Plane(center=(2.0, 1.5, 0.0), i_size=4, j_size=3, i_resolution=4,
                    j_resolution=3).triangulate()
    grid.points = grid.points.astype(float)
    path = tmp_path / "plane.vtp"
    grid.save(path)
    s = load_scene(scene("corners", {"type": "mesh", "file": str(path)}))
    x = lattices.from_mesh(path).points
    want = sorted(i for i in range(len(x))
                  if any(abs(x[i, 0] - cx) < 1e-6 and abs(x[i, 1] - cy) < 1e-6
                         for cx in (0.0, 4.0) for cy in (0.0, 3.0)))
    assert len(want) == 4 and s["constraints"]["fixed"] == want


def test_box_against_a_loop():
    box = [0.9, 3.6, -0.1, 2.7]
    s = load_scene(scene({"box": box}, {"type": "random", "rows": 6, "cols": 6}))
    x = lattices.random(6, 6).points
    want = [i for i in range(len(x))
            if box[0] <= x[i, 0] <= box[1] and box[2] <= x[i, 1] <= box[3]]
    assert 0 < len(want) < len(x) and s["constraints"]["fixed"] == want


def test_a_box_through_a_row_catches_the_whole_row():
    """Row 2 sits at y = 2 sqrt(3)/2 (rounded): a box drawn at that height catches it."""
    y = 2 * math.sqrt(3) / 2
    s = load_scene(scene({"box": [-1, 100, y, y]}))
    assert s["constraints"]["fixed"] == list(range(14, 21))


def test_circle_against_a_loop():
    cx, cy, r = 3.0, 1.7, 1.6
    s = load_scene(scene({"circle": [cx, cy, r]}))
    x = lattices.equilateral(5, 7).points
    want = [i for i in range(len(x)) if (x[i, 0] - cx) ** 2 + (x[i, 1] - cy) ** 2 <= r * r]
    assert 0 < len(want) < len(x) and s["constraints"]["fixed"] == want


def test_a_named_set_in_a_load_and_the_constraints_run():
    """``nodes`` of a radial or wall load takes the same forms; the fixed rim holds."""
    s = load_scene(scene("boundary", {"type": "random", "rows": 5, "cols": 7},
                         start={"noise": 0.1}, energy={"bending": "paper"},
                         loads={"wall": {"strength": 1.0, "nodes": "corners"}}))
    assert s["loads"]["wall"]["nodes"] == [0, 6, 28, 34]
    lat, model, cons, x0 = build(s)
    assert cons.fixed == rim(5, 7)
    res = springfem.relax(model, x0, constraints=cons)
    assert res.converged
    inner = np.setdiff1d(np.arange(lat.n_nodes), rim(5, 7))
    np.testing.assert_array_equal(res.x[rim(5, 7)], x0[rim(5, 7)])
    assert np.abs(res.x[inner] - x0[inner]).max() > 1e-3  # the inside moved


def test_a_set_and_an_index_list_resolve_to_the_same_scene():
    named = load_scene(scene("boundary"))
    listed = load_scene(scene(rim(5, 7)))
    assert named["constraints"] == listed["constraints"]
    assert load_scene(dict(named))["constraints"] == named["constraints"]  # idempotent


def test_two_constraints_on_one_node_through_a_set():
    with pytest.raises(SceneError, match=r"^\[constraints\] prescribed: node 0 is constrained"):
        load_scene({"lattice": {"type": "equilateral", "rows": 4, "cols": 4},
                    "constraints": {"fixed": "corners",
                                    "prescribed": [{"node": 0, "position": [0, 0, 1]}]}})


@pytest.mark.parametrize("fixed, match", [
    ("boundry", r"^\[constraints\] fixed: expected .* \(did you mean 'boundary'\?\)"),
    ("all", r"^\[constraints\] fixed: expected a list of node indices, one of 'boundary'"),
    ({"box": [0, 1, 0]}, r"^\[constraints\] fixed\.box: expected \[xmin, xmax, ymin, ymax\]"),
    ({"box": [2, 1, 0, 1]}, r"^\[constraints\] fixed\.box: expected xmin <= xmax"),
    ({"box": [100, 101, 0, 1]}, r"^\[constraints\] fixed\.box: holds no node: .* x in \[0"),
    ({"circle": [0, 0, -1]}, r"^\[constraints\] fixed\.circle: the radius must be > 0"),
    ({"circle": [0, 0, "r"]}, r"^\[constraints\] fixed\.circle: expected \[x, y, r\]"),
    ({"circel": [0, 0, 1]}, r"^\[constraints\] fixed: a region is a table of one key.*"
                            r"did you mean 'circle'"),
    ({"box": [0, 1, 0, 1], "circle": [0, 0, 1]}, r"^\[constraints\] fixed: a region is"),
])
def test_bad_sets_name_the_key(fixed, match):
    with pytest.raises(SceneError, match=match):
        load_scene(scene(fixed))


def test_a_periodic_lattice_has_no_named_sets():
    with pytest.raises(SceneError, match=r"^\[loads\] wall\.nodes: named node sets .* periodic"):
        load_scene({"lattice": {"type": "equilateral", "periodic": True, "cells": [2, 2]},
                    "protocol": {"type": "bulk-modulus"},
                    "loads": {"wall": {"strength": 1.0, "nodes": "boundary"}}})


def test_a_bad_set_exits_2_naming_the_key(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "bad.toml"
    path.write_text('[lattice]\ntype = "equilateral"\n[constraints]\nfixed = "rim"\n')
    run = subprocess.run([sys.executable, "-m", "springfem", "run", str(path)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert "[constraints] fixed: expected a list of node indices" in run.stderr
