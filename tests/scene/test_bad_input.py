"""Bad input is a SceneError naming the user's key or file: meshes, spacing, noise, names."""

import os
import warnings

import meshio
import numpy as np
import pytest

from springfem import lattices
from springfem.lattices.validation import LatticeWarning
from springfem.scene import SceneError, load_scene, run_scene

# a strip of two triangles and a flat one: nodes 0, 1, 3 lie on the x axis
_POINTS = [[0, 0, 0], [1, 0, 0], [0.5, 0.8, 0], [2, 0, 0], [1.5, 0.8, 0]]
_FLAT = [[0, 1, 2], [1, 4, 2], [1, 3, 4], [0, 3, 1]]


def _mesh(tmp, points=_POINTS, triangles=_FLAT, name="mesh.vtu"):
    meshio.write(tmp / name, meshio.Mesh(np.asarray(points, float),
                                         [("triangle", np.asarray(triangles))]))
    return tmp / name


def _load(tmp, path, **lattice):
    return load_scene({"lattice": {"type": "mesh", "file": str(path), **lattice}},
                      base_dir=tmp)


# -- meshes ------------------------------------------------------------------------------


def test_a_zero_area_triangle_is_refused_naming_it_and_its_nodes(tmp_path):
    path = _mesh(tmp_path)
    with pytest.raises(SceneError) as info:
        _load(tmp_path, path)
    assert str(info.value) == (
        f"[lattice] file: cannot use mesh {path}: triangle 3 (nodes 0, 3, 1) has zero area: "
        "its corners are collinear; remove it, or set [lattice] degenerate = \"drop\" to "
        "drop such triangles with a warning")
    with pytest.raises(ValueError, match=r"triangle 3 \(nodes 0, 3, 1\) has zero area"):
        lattices.from_mesh(path)


def test_zero_area_triangles_are_dropped_with_a_warning_when_asked(tmp_path):
    path = _mesh(tmp_path)
    with pytest.warns(LatticeWarning, match=r"dropped 1 triangle of zero area: triangle 3 "
                                            r"\(nodes 0, 3, 1\)"):
        scene = _load(tmp_path, path, degenerate="drop")
    assert scene["lattice"]["degenerate"] == "drop"
    assert scene.mesh.n_triangles == 3
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LatticeWarning)
        result = run_scene(load_scene({**scene, "energy": {"bending": "paper"}}))
    assert result["converged"] and result["n_hinges"] == 2


def test_degenerate_is_a_key_of_mesh_lattices_only(tmp_path):
    with pytest.raises(SceneError, match=r"\[lattice\] degenerate: applies only to type 'mesh'"):
        load_scene({"lattice": {"degenerate": "drop"}})
    with pytest.raises(SceneError, match=r"\[lattice\] degenerate: expected one of 'error', "
                                         r"'drop', got 'skip'"):
        _load(tmp_path, _mesh(tmp_path), degenerate="skip")
    good = _mesh(tmp_path, triangles=_FLAT[:3], name="good.vtu")
    assert _load(tmp_path, good)["lattice"]["degenerate"] == "error"


@pytest.mark.parametrize(("scale", "spacing"), [(1e200, "9.43e+199"), (1e-200, "9.43e-201")])
def test_mesh_coordinates_out_of_range_name_the_file(tmp_path, scale, spacing):
    path = _mesh(tmp_path, np.asarray(_POINTS) * scale, _FLAT[:3])
    with pytest.raises(SceneError) as info:
        _load(tmp_path, path)
    assert str(info.value) == (
        f"[lattice] file: cannot use mesh {path}: its edges are {spacing} long (the median), "
        "outside [1e-50, 1e+50]: lengths that far from 1 overflow or vanish when squared; "
        "rescale its coordinates")


@pytest.mark.parametrize("ext", ["vtu", "obj", "msh", "off"])
def test_an_empty_mesh_says_it_is_empty(tmp_path, ext):
    path = tmp_path / f"empty.{ext}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        meshio.write(path, meshio.Mesh(np.zeros((0, 3)), [("triangle", np.zeros((0, 3), int))]))
    with pytest.raises(SceneError) as info:
        _load(tmp_path, path)
    assert str(info.value) == f"[lattice] file: cannot use mesh {path}: the mesh is empty (no " \
                              "triangles)"


def test_a_mesh_file_of_no_bytes_says_it_is_empty(tmp_path):
    path = tmp_path / "zero.obj"
    path.write_bytes(b"")
    with pytest.raises(SceneError, match=r"zero.obj: the mesh file is empty \(0 bytes\)"):
        _load(tmp_path, path)


def test_a_fifo_or_device_is_not_a_mesh_file(tmp_path):
    fifo = tmp_path / "fifo.vtu"
    os.mkfifo(fifo)
    for path in (fifo, "/dev/zero", tmp_path):
        with pytest.raises(SceneError) as info:
            _load(tmp_path, path)
        assert str(info.value) == (f"[lattice] file: {path} is not a regular file (a FIFO, "
                                   "a device or a folder): give a mesh file")
    with pytest.raises(SceneError, match="mesh file not found"):
        _load(tmp_path, tmp_path / "gone.vtu")


# -- spacing, noise, names ---------------------------------------------------------------


@pytest.mark.parametrize("a", [1e-300, 1e-51, 1e51, 1e300])
def test_a_spacing_out_of_range_is_refused(a):
    with pytest.raises(SceneError) as info:
        load_scene({"lattice": {"a": a}, "energy": {"bending": "paper"}})
    assert str(info.value) == (f"[lattice] a: expected a spacing in [1e-50, 1e+50], got {a!r} "
                               "(lengths that far from 1 overflow or vanish when squared)")


@pytest.mark.parametrize("a", [1e-50, 1e50])
def test_the_ends_of_the_spacing_range_run(a):
    scene = load_scene({"lattice": {"type": "puckered", "size": 4, "a": a},
                        "energy": {"bending": "paper", "edge_springs": 0.1}})
    assert run_scene(scene)["converged"]


@pytest.mark.parametrize("noise", [1e300, 1001.0])
def test_a_start_noise_out_of_range_is_refused(noise):
    with pytest.raises(SceneError) as info:
        load_scene({"start": {"noise": noise}})
    assert str(info.value) == (f"[start] noise: expected a number in [0, 1000] (the rms "
                               f"height of the start, units of a), got {noise!r}")


def test_a_start_noise_of_1000_runs():
    assert run_scene(load_scene({"lattice": {"type": "random", "size": 4},
                                 "start": {"noise": 1000.0}}))["converged"]


@pytest.mark.parametrize("key", ["vtu", "png", "pvd"])
def test_a_nul_byte_in_a_file_name_names_the_key(key):
    scene = {"output": {key: f"a\0b.{key}"}}
    if key == "pvd":
        scene["protocol"] = {"type": "hysteresis"}
    with pytest.raises(SceneError) as info:
        load_scene(scene)
    assert str(info.value) == (f"[output] {key}: 'a\\x00b.{key}' holds a NUL byte, which no "
                               "file name may hold")


def test_a_nul_byte_in_the_mesh_file_name_names_the_key():
    with pytest.raises(SceneError, match=r"\[lattice\] file: 'a\\x00b.vtu' holds a NUL byte"):
        load_scene({"lattice": {"type": "mesh", "file": "a\0b.vtu"}})
