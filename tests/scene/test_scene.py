"""Scenes: defaults, validation messages, building, running, outputs and the examples."""

import io as _io
import json
import math
import re
import tomllib
from pathlib import Path

import meshio
import numpy as np
import pytest

import springfem
from springfem import lattices
from springfem.runs.progress import Progress
from springfem.scene import (
    TABLES,
    SceneError,
    build,
    build_lattice,
    dumps_scene,
    dumps_toml,
    load_scene,
    run_scene,
)
from springfem.solvers import linalg
from springfem.solvers.methods import METHODS
from springfem.solvers.relaxation import MAXITER
from springfem.solvers.starts import flat_start

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / "examples").glob("*.toml"))
DOCS = ROOT / "docs" / "scenes.md"
DISK = ROOT / "meshes" / "disk.msh"
BACKEND = "cholmod" if linalg.have_cholmod() else "scipy"

# The defaults of the scene contract for a scene that declares nothing.
MINIMAL = {
    "lattice": {"type": "random", "rows": 8, "cols": 8, "a": 1.0, "spread": 0.1, "seed": 0},
    "energy": {"k": 1.0, "edge_springs": 0.0, "bending": "none"},
    "start": {"noise": 1e-3, "seed": 0},
    "constraints": {"fixed": [], "lines": [], "planes": [], "prescribed": []},
    "loads": {"forces": [], "radial": None, "wall": None},
    "solver": {"method": "newton", "backend": BACKEND, "gtol": 1e-10, "gtol_abs": None,
               "maxiter": 1000, "radius": None, "max_radius": None, "subproblem": None,
               "refresh": None, "cg_iterations": None, "escape_saddles": True,
               "multilevel": None, "preconditioner": None,
               "ordering": None, "cg_tol": None, "cg_maxiter": None,
               "require_converged": False},
    "protocol": {"type": "relax"},
    "output": {"vtu": None, "png": None, "pvd": None},
}

# Scenes that together reach every key of every variant.
VARIANTS = [
    {},
    {"lattice": {"type": "equilateral"}},
    {"lattice": {"type": "hierarchical", "size": 6, "levels": 1}},
    {"lattice": {"type": "puckered", "rows": 5, "cols": 5},
     "energy": {"bending": "paper"}},
    {"lattice": {"type": "mesh", "file": str(DISK)}, "energy": {"bending": "dihedral"},
     "solver": {"method": "flow"}},
    {"lattice": {"rows": 4, "cols": 4}, "solver": {"method": "lbfgs"},
     "loads": {"radial": {"strength": 1.0}, "wall": {"strength": 2.0},
               "forces": [{"node": 1, "force": [0, 0, 1]}]},
     "constraints": {"fixed": [0], "lines": [{"node": 2, "direction": [1, 0, 0]}],
                     "planes": [{"node": 3, "normal": [0, 0, 1]}],
                     "prescribed": [{"node": 4, "position": [0, 1, 0]}]},
     "output": {"vtu": "a.vtu", "png": "a.png"}},
    {"protocol": {"type": "shape"}, "energy": {"edge_springs": 0.1, "bending": "paper"}},
    {"protocol": {"type": "shape", "surface": "sphere", "curvature": 0.2}},
    {"protocol": {"type": "flip", "node": 27}},
    {"protocol": {"type": "modes"}},
    {"protocol": {"type": "hysteresis"}, "output": {"pvd": "h.pvd"}},
    {"protocol": {"type": "bistability"}},
    {"protocol": {"type": "springback"}},
    {"protocol": {"type": "continuation", "nodes": [5], "max_load": 1.0,
                  "max_displacement": 2.0}},
    {"lattice": {"type": "puckered", "periodic": True, "cells": [2, 1]},
     "protocol": {"type": "bulk-modulus"}},
]


def write(path, scene):
    path.write_text(dumps_toml(scene))
    return path


# -- defaults and documentation --------------------------------------------------------


def test_minimal_toml_resolves_to_every_default(tmp_path):
    scene = load_scene(write(tmp_path / "minimal.toml", {"lattice": {}}))
    assert scene == MINIMAL
    assert list(scene) == list(TABLES)
    assert load_scene({}) == MINIMAL  # a dict may be empty
    empty = tmp_path / "empty.toml"
    empty.write_text("# nothing declared\n")  # an empty file is a mistake, not a scene
    with pytest.raises(SceneError, match="the scene file is empty"):
        load_scene(empty)


def test_variant_defaults():
    puck = load_scene({"lattice": {"type": "puckered"}, "energy": {"bending": "paper"}})
    assert puck["lattice"] == {"type": "puckered", "rows": 8, "cols": 8, "a": 1.0,
                               "a_m": 1.05, "a_l": 1.15, "rotate": True}
    assert puck["energy"]["C"] == pytest.approx(1 / 3000, rel=1e-15)
    dih = load_scene({"energy": {"bending": "dihedral", "k": 2.0}, "lattice": {"a": 0.5}})
    assert dih["energy"]["k_theta"] == pytest.approx(1e-3 * 2.0 * 0.25)
    shape = load_scene({"protocol": {"type": "shape"}})
    assert shape["protocol"] == {"type": "shape", "surface": "cylinder", "angle": 1.5 * math.pi,
                                 "eta": "nearest", "fit": "least-squares"}
    assert shape["solver"]["method"] == "flow"
    assert shape["solver"]["maxiter"] == MAXITER["flow"] == 20_000
    assert shape["solver"]["scheme"] == "rodas4" and shape["solver"]["tol"] is None  # its own
    assert shape["solver"]["radius"] is None
    assert "escape_saddles" not in shape["solver"]  # a newton option
    explicit = load_scene({"protocol": {"type": "shape"}, "solver": {"method": "newton"}})
    assert explicit["solver"]["method"] == "newton"
    mesh = load_scene({"lattice": {"type": "mesh", "file": str(DISK)}})
    assert mesh["lattice"]["a"] == pytest.approx(lattices.from_mesh(DISK).a)
    assert "rows" not in mesh["lattice"]
    assert load_scene({"loads": {"radial": {"strength": 1.0}}})["loads"]["radial"] == {
        "strength": 1.0, "radius": 0.0, "point": [0.0, 0.0, 0.0], "axis": [1.0, 0.0, 0.0],
        "nodes": "all"}


def documented_keys():
    """{table: set of keys} from the '## [table]' sections of docs/scenes.md."""
    text = DOCS.read_text()
    keys = {}
    for match in re.finditer(r"^## \[(\w+)\]\n(.*?)(?=^## |\Z)", text, re.S | re.M):
        rows = re.findall(r"^\| `([\w.]+)` \|", match.group(2), re.M)
        keys[match.group(1)] = {r.split(".")[0] for r in rows}
    return keys


def test_documentation_lists_exactly_the_keys():
    documented = documented_keys()
    assert set(documented) == set(TABLES)
    resolved = {name: set() for name in TABLES}
    for scene in VARIANTS + [{"solver": {"method": m}} for m in METHODS]:
        for name, table in load_scene(scene).items():
            resolved[name] |= set(table)
    for name in TABLES:
        assert resolved[name] == documented[name], name


@pytest.mark.parametrize("scene", VARIANTS)
def test_resolved_scene_round_trips_through_toml(scene):
    resolved = load_scene(scene)
    again = load_scene(tomllib.loads(dumps_scene(resolved)))
    assert again == resolved
    assert load_scene(resolved) == resolved


# -- validation --------------------------------------------------------------------------

BAD = [
    ({"lattice": {"rows": "eight"}}, "[lattice] rows: expected an integer >= 2, got 'eight'"),
    ({"lattice": {"rows": 1}}, "[lattice] rows: expected an integer >= 2, got 1"),
    ({"lattice": {"cols": 8.0}}, "[lattice] cols: expected an integer"),
    ({"lattice": {"colums": 8}}, "[lattice] colums: unknown key (did you mean 'cols'?)"),
    ({"lattice": {"type": "randon"}}, "[lattice] type: expected one of"),
    ({"lattice": {"a": 0}}, "[lattice] a: expected a number > 0, got 0"),
    ({"lattice": {"spread": 2.0}}, "[lattice] spread: expected a number in [0, 2)"),
    ({"lattice": {"seed": -1}}, "[lattice] seed: expected an integer >= 0"),
    ({"lattice": {"a_m": 1.1}}, "[lattice] a_m: applies only to type 'puckered'"),
    ({"lattice": {"type": "puckered", "rotate": "yes"}}, "[lattice] rotate: expected true"),
    ({"lattice": {"type": "mesh"}}, "[lattice] file: missing"),
    ({"lattice": {"type": "mesh", "file": "no/such.msh"}}, "[lattice] file: mesh file not found"),
    ({"energy": {"k": -1.0}}, "[energy] k: expected a number > 0"),
    ({"energy": {"bending": "papr"}}, "(did you mean 'paper'?)"),
    ({"energy": {"bending": "paper", "C": 0.0}}, "[energy] C: expected a number > 0"),
    ({"energy": {"k_theta": 1e-3}}, "[energy] k_theta: applies only to bending 'dihedral'"),
    ({"energy": {"edge_springs": -0.1}}, "[energy] edge_springs: expected a number >= 0"),
    ({"start": {"noise": "small"}}, "[start] noise: expected a number in [0, 1000] (the rms "
                                     "height of the start, units of a), got 'small'"),
    ({"solver": {"gtol": 0}}, "[solver] gtol: expected a number > 0"),
    ({"solver": {"maxiter": -1}}, "[solver] maxiter: expected an integer >= 0"),
    ({"solver": {"method": "bfgs"}}, "[solver] method: expected one of"),
    ({"solver": {"method": "fire", "backend": "scipy"}}, "[solver] backend: applies only to"),
    ({"solver": {"escape_saddles": False, "method": "flow"}},
     "[solver] escape_saddles: applies only to"),
    ({"solver": {"require_converged": 1}}, "[solver] require_converged: expected true or false"),
    ({"protocol": {"type": "shape", "surface": "torus"}},
     "[protocol] surface: goal surface 'torus' is not implemented yet"),
    ({"protocol": {"type": "shape", "surface": "sphere"}},
     "[protocol] curvature: missing: surface 'sphere' needs a curvature"),
    ({"protocol": {"type": "shape", "surface": "saddle", "curvature": -0.1}},
     "[protocol] curvature: expected a number > 0"),
    ({"protocol": {"type": "shape", "curvature": 0.1}},
     "[protocol] curvature: the cylinder is set by angle"),
    ({"protocol": {"type": "shape", "surface": "sphere", "curvature": 0.1, "angle": 1.0}},
     "[protocol] angle: applies only to surface 'cylinder'"),
    ({"protocol": {"type": "relax", "curvature": 0.1}},
     "[protocol] curvature: applies only to protocol type 'shape'"),
    ({"protocol": {"type": "flip", "node": 64}}, "[protocol] node: expected a node index in "
                                                 "[0, 64)"),
    ({"protocol": {"type": "flip"}, "constraints": {"fixed": [0]}},
     "[constraints]: protocol 'flip' sets its own constraints"),
    ({"protocol": {"type": "continuation"}}, "[protocol] nodes: missing"),
    ({"protocol": {"type": "springback", "strengths": [1e-2, 1e-3]}},
     "[protocol] strengths: expected a non-empty increasing list"),
    ({"protocol": {"type": "springback", "contact": 1}}, "[protocol] contact:"),
    ({"protocol": {"type": "springback", "contact_range": 0}}, "[protocol] contact_range:"),
    ({"protocol": {"type": "shape", "contact": True}},
     "[protocol] contact: applies only to protocol type 'springback'"),
    ({"protocol": {"type": "shape", "angle": 7.0}}, "[protocol] angle: expected an angle"),
    ({"protocol": {"angle": 1.0}}, "[protocol] angle: applies only to protocol type 'shape'"),
    ({"protocol": {"type": "shape"}, "constraints": {"fixed": [0]}},
     "[constraints]: protocol 'shape' takes no constraints"),
    ({"protocol": {"type": "shape"}, "lattice": {"type": "mesh", "file": str(DISK)}},
     "[lattice] type: protocol 'shape' needs a builder lattice"),
    ({"constraints": {"fixed": [0, 64]}}, "[constraints] fixed[1]: expected a node index in "
                                          "[0, 64)"),
    ({"constraints": {"fixed": [1], "planes": [{"node": 1, "normal": [0, 0, 1]}]}},
     "[constraints] planes: node 1 is constrained in both fixed and planes"),
    ({"constraints": {"lines": [{"node": 1, "direction": [0, 0, 0]}]}},
     "[constraints] lines[0].direction: must not be the zero vector"),
    ({"constraints": {"lines": [{"node": 1}]}}, "[constraints] lines[0].direction: missing"),
    ({"constraints": {"prescribed": [{"node": 1, "position": [0, 0]}]}},
     "[constraints] prescribed[0].position: expected a list of 3 finite numbers"),
    ({"loads": {"forces": [{"node": 1, "forse": [0, 0, 1]}]}},
     "[loads] forces[0].forse: unknown key (did you mean 'force'?)"),
    ({"loads": {"radial": {"strength": 1.0, "axes": [0, 0, 1]}}},
     "[loads] radial.axes: unknown key (did you mean 'axis'?)"),
    ({"loads": {"wall": {"point": [0, 0, 0]}}}, "[loads] wall.strength: missing"),
    ({"loads": {"wall": {"strength": 1.0, "nodes": [99]}}}, "[loads] wall.nodes[0]: expected"),
    ({"output": {"vtu": "out.vtk"}}, "[output] vtu: expected a file name ending in '.vtu'"),
    ({"output": {"vtu": 3}}, "[output] vtu: expected a non-empty string"),
    ({"solvr": {}}, "[solvr]: unknown table (did you mean [solver]?)"),
    ({"lattice": 3}, "[lattice]: expected a table, got 3"),
]


@pytest.mark.parametrize(("scene", "message"), BAD)
def test_invalid_scenes_name_the_key(scene, message):
    with pytest.raises(SceneError) as info:
        load_scene(scene)
    assert message in str(info.value)
    assert str(info.value).startswith(info.value.key)
    assert isinstance(info.value, ValueError)


def test_file_errors(tmp_path):
    with pytest.raises(SceneError, match="scene file not found"):
        load_scene(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[lattice]\nrows = \n")
    with pytest.raises(SceneError, match="TOML syntax error"):
        load_scene(bad)
    garbage = tmp_path / "garbage.msh"
    garbage.write_text("not a mesh\n")
    with pytest.raises(SceneError, match=r"\[lattice\] file: cannot use mesh"):
        load_scene({"lattice": {"type": "mesh", "file": "garbage.msh"}}, base_dir=tmp_path)


def test_mesh_path_is_relative_to_the_scene_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    scene = load_scene(ROOT / "examples" / "relax-mesh-disk.toml")
    assert Path(scene["lattice"]["file"]) == DISK
    with pytest.raises(SceneError, match="mesh file not found"):
        load_scene({"lattice": {"type": "mesh", "file": "../meshes/disk.msh"}})


# -- building ----------------------------------------------------------------------------


def test_k_scales_every_spring_and_only_declared_terms_exist():
    lat, model, cons, x0 = build({"lattice": {"rows": 4, "cols": 5}, "energy": {"k": 2.5}})
    assert np.all(lat.stiffness == 2.5) and cons is None
    assert [t.name for t in model.terms] == ["bars"] and model.n_hinges == 0
    one = build_lattice({"lattice": {"rows": 4, "cols": 5}})
    assert np.array_equal(one.rest_length, lat.rest_length)
    x = x0 + 0.05 * np.random.default_rng(0).standard_normal(x0.shape)
    assert model.energy(x) == pytest.approx(2.5 * springfem.Model(one).energy(x), rel=1e-13)
    mesh = build_lattice({"lattice": {"type": "mesh", "file": str(DISK)}, "energy": {"k": 3.0}})
    assert np.all(mesh.stiffness == 3.0)
    _, paper, _, _ = build({"lattice": {"rows": 4, "cols": 4}, "energy": {"bending": "paper"},
                            "loads": {"wall": {"strength": 1.0}}})
    assert [t.name for t in paper.terms] == ["bars", "paper hinges", "wall"]


def test_start_seed_and_lattice_seed_are_independent():
    base = {"lattice": {"rows": 4, "cols": 4, "seed": 1}, "start": {"seed": 1}}
    lat, _, _, x0 = build(base)
    lat_b, _, _, x0_b = build({**base, "start": {"seed": 2}})
    lat_c, _, _, x0_c = build({**base, "lattice": {"rows": 4, "cols": 4, "seed": 2}})
    assert np.array_equal(lat.rest_length, lat_b.rest_length) and not np.array_equal(x0, x0_b)
    assert np.array_equal(x0, x0_c) and not np.array_equal(lat.rest_length, lat_c.rest_length)
    assert np.array_equal(x0, flat_start(lat, 1e-3, 1))


def test_edge_springs_are_relaxed_in_the_reference():
    lat, model, _, x0 = build({"lattice": {"rows": 5, "cols": 5},
                               "energy": {"edge_springs": 0.1, "bending": "paper", "k": 2.0}})
    extra = lat.spring_kind == lattices.EDGE_SPRING
    assert extra.any() and np.allclose(lat.stiffness[extra], 0.2)
    length = np.linalg.norm(x0[lat.springs[extra, 0]] - x0[lat.springs[extra, 1]], axis=1)
    assert np.allclose(length, lat.rest_length[extra], rtol=0, atol=1e-12)
    assert np.max(np.abs(model.gradient(x0))) < 1e-9


# -- running -----------------------------------------------------------------------------


def test_run_equals_relax_called_directly():
    scene = {"lattice": {"type": "random", "rows": 5, "cols": 5, "seed": 4},
             "energy": {"bending": "paper"}, "start": {"seed": 2}}
    result = run_scene(scene)
    lat = lattices.random(5, 5, seed=4)
    direct = springfem.relax(springfem.Model(lat, bending="paper"), flat_start(lat, 1e-3, 2))
    assert result["energy"] == pytest.approx(direct.energy, rel=1e-12, abs=0)
    assert result["nit"] == direct.nit and result["converged"] and direct.converged
    assert (result["n_nodes"], result["n_springs"]) == (lat.n_nodes, lat.n_springs)


def test_constraints_hold_exactly(tmp_path):
    scene = {"lattice": {"type": "puckered", "rows": 5, "cols": 5},
             "energy": {"bending": "paper"},
             "constraints": {"fixed": [0, 1], "lines": [{"node": 4, "direction": [1, 1, 0]}],
                             "planes": [{"node": 20, "normal": [0, 0, 1]}],
                             "prescribed": [{"node": 12, "position": [2.5, 1.7, 0.4]}]},
             "loads": {"forces": [{"node": 24, "force": [0, 0, 0.01]}]},
             "output": {"vtu": "c.vtu"}}
    _, _, _, x0 = build(scene)
    result = run_scene(scene, out_dir=tmp_path)
    assert result["converged"]
    x = meshio.read(tmp_path / "c.vtu").points
    assert np.array_equal(x[[0, 1]], x0[[0, 1]])
    assert np.array_equal(x[12], [2.5, 1.7, 0.4])
    assert np.linalg.norm(np.cross(x[4] - x0[4], [1, 1, 0])) < 1e-14
    assert abs(x[20, 2] - x0[20, 2]) < 1e-15
    moved = np.linalg.norm(x - x0, axis=1)
    assert moved[24] > 1e-3 and moved[4] > 0


def test_outputs_only_when_asked(tmp_path):
    quiet = tmp_path / "none"
    result = run_scene({"lattice": {"rows": 3, "cols": 3}}, out_dir=quiet)
    assert result["files"] == {}
    assert not quiet.exists() or not any(quiet.iterdir())
    out = tmp_path / "vtu"
    result = run_scene({"lattice": {"rows": 3, "cols": 3}, "output": {"vtu": "sub/r.vtu"}},
                       out_dir=out)
    assert result["files"] == {"vtu": str(out / "sub" / "r.vtu"),
                               "vtu_springs": str(out / "sub" / "r_springs.vtu"),
                               "vtm": str(out / "sub" / "r.vtm")}
    assert sorted(p.name for p in out.rglob("*") if p.is_file()) == [
        "r.vtm", "r.vtu", "r_springs.vtu"]
    mesh = meshio.read(out / "sub" / "r.vtu")
    assert {"force", "height", "displacement"} <= set(mesh.point_data)


def test_callback_sees_the_iterations():
    seen = []
    result = run_scene({"lattice": {"rows": 4, "cols": 4}}, callback=seen.append)
    assert len(seen) == result["nit"] > 0
    assert seen[-1].energy == pytest.approx(result["energy"])


def test_equilateral_example_relaxes_to_zero(tmp_path):
    result = run_scene(ROOT / "examples" / "relax-equilateral.toml", out_dir=tmp_path)
    # At the stop |g| <= gtol = 1e-10 (k a), so the energy left is O(gtol^2 / k) ~ 1e-20.
    assert result["converged"] and result["energy"] < 1e-18


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_examples_load_and_small_ones_run(path, tmp_path):
    scene = load_scene(path)
    assert scene["output"] == load_scene(tomllib.loads(path.read_text()),
                                         base_dir=path.parent)["output"]
    if scene["protocol"]["type"] != "relax":  # shape runs once, in the demo test
        return
    result = run_scene(scene, out_dir=tmp_path)
    assert result["converged"], result["message"]
    for written in result["files"].values():
        assert Path(written).is_file()


def test_examples_cover_the_protocols_and_variants():
    scenes = [load_scene(p) for p in EXAMPLES]
    assert {s["protocol"]["type"] for s in scenes} == {"relax", "shape", "modes", "bulk-modulus",
                                                        "hysteresis", "bistability", "flip",
                                                        "springback", "continuation"}
    assert {s["protocol"]["surface"] for s in scenes if s["protocol"]["type"] == "shape"} == {
        "cylinder", "sphere", "saddle"}
    assert {s["lattice"]["type"] for s in scenes} == {"equilateral", "random", "puckered", "mesh"}
    assert any(any(s["constraints"].values()) and any(s["loads"].values()) for s in scenes)


# -- progress ----------------------------------------------------------------------------


class FakeTTY(_io.StringIO):
    def isatty(self):
        return True


def test_progress_is_a_live_line_on_a_tty_plain_lines_elsewhere_and_nothing_quiet():
    res = springfem.solvers.result.RelaxResult(nit=7, energy=1.5, grad_norm=2e-3)
    tty = FakeTTY()
    with Progress(stream=tty) as progress:
        progress(res)
        progress(res)
    text = tty.getvalue()  # tqdm rewrites one line in place, then ends it
    assert text.startswith("\rrelax: ") and text.count("\n") == 1
    assert "7it" in text and "E = 1.5000000000e+00" in text and "|g|max = 2.000e-03" in text
    log = _io.StringIO()
    with Progress(stream=log, every=5) as progress:
        for nit in range(1, 13):
            progress(springfem.solvers.result.RelaxResult(nit=nit, energy=1.0, grad_norm=1.0))
    lines = log.getvalue().splitlines()  # at 5 and 10, then the end at 12
    assert [line.split("  ")[0] for line in lines] == ["relax: it 5", "relax: it 10",
                                                        "relax: it 12, done"]
    for stream in (FakeTTY(), _io.StringIO()):
        with Progress(stream=stream, quiet=True) as progress:
            assert progress(res) is None
        assert stream.getvalue() == "" and progress.calls == 1


def test_progress_counts_the_relaxations_of_a_protocol():
    log = _io.StringIO()
    progress = Progress(stream=log, every=2)
    for nit in (1, 2, 3, 1, 2):
        progress(springfem.solvers.result.RelaxResult(nit=nit, energy=1.0, grad_norm=1.0))
    progress.close()
    assert progress.stage == 2
    assert [line.split("  ")[0] for line in log.getvalue().splitlines()] == [
        "relax: it 2", "relax: it 3, done", "relax 2: it 2"]


@pytest.mark.slow
def test_hysteresis_scene_json_and_series(tmp_path):
    result = run_scene({"lattice": {"type": "equilateral", "rows": 4, "cols": 4},
                        "energy": {"bending": "paper"},
                        "protocol": {"type": "hysteresis", "amplitude": 0.5, "step": 0.5,
                                     "cycles": 1},
                        "output": {"pvd": "h.pvd"}}, out_dir=tmp_path)
    assert result["converged"]
    assert result["z_mid"][1] - result["z_mid"][0] == pytest.approx(0.5)
    assert len(result["z_mid"]) == len(result["z_avg"]) == 5
    assert abs(result["loop_area"]) < 1e-3  # flat is the unique ground state: no memory
    assert len(list(tmp_path.glob("h_*[0-9].vtu"))) == 5 and (tmp_path / "h.pvd").is_file()
    assert len(list(tmp_path.glob("h_*_springs.vtu"))) == 5  # each frame: surface, springs
    assert result["files"]["pvd"] == str(tmp_path / "h.pvd")
    assert len(result["files"]["pvd_files"]) == 10


@pytest.mark.slow
def test_bistability_scene_finds_the_apexes(tmp_path):
    scene = {"lattice": {"type": "puckered", "rows": 6, "cols": 6},
             "protocol": {"type": "bistability"}, "output": {"vtu": "b.vtu"}}
    result = run_scene(scene, out_dir=tmp_path)
    lat = lattices.puckered(6, 6)
    apexes = np.flatnonzero(lat.point_data["apex"] & ~lat.boundary_nodes())
    assert result["bistable_nodes"] == apexes.tolist()
    mesh = meshio.read(tmp_path / "b.vtu")
    np.testing.assert_array_equal(np.flatnonzero(mesh.point_data["bistable"]), apexes)


@pytest.mark.slow
def test_springback_scene_json(tmp_path):
    result = run_scene({"lattice": {"type": "puckered", "rows": 6, "cols": 6},
                        "energy": {"bending": "paper", "edge_springs": 0.1},
                        "protocol": {"type": "springback", "strengths": [1e-5, 0.3]}},
                       out_dir=tmp_path)
    assert result["method"] == "flow"
    weak, strong = result["steps"]
    assert weak["returned"] and weak["deformation"] < strong["deformation"]
    assert result["max_recovered"] == pytest.approx(weak["deformation"])
    assert result["contact"] == {"range": 0.9, "stiffness": 10.0}
    assert isinstance(result["self_intersecting"], bool)  # 0.3 k squeezes through
    assert {"max_strain", "max_residual_strain", "self_intersecting_squeezed"} <= set(weak)
    json.dumps(result)  # JSON-able


@pytest.mark.parametrize(("keys", "expected"), [({}, (True, 0.9)),
                                                ({"contact": False}, (False, 0.9)),
                                                ({"contact_range": 0.7}, (True, 0.7))])
def test_springback_contact_keys_reach_the_protocol(tmp_path, monkeypatch, keys, expected):
    from springfem.protocols import springback as sb

    seen = []

    def recording(model, x, **kw):
        seen.append((kw["contact"], kw["contact_range"]))
        return {"steps": [], "max_recovered": 0.0, "ipr": None, "moved_most": [],
                "x_released": None, "self_intersecting": False, "contact": None}

    monkeypatch.setattr(sb, "springback", recording)
    run_scene({"lattice": {"type": "puckered", "rows": 4, "cols": 4},
               "protocol": {"type": "springback", "strengths": [1e-3], **keys}},
              out_dir=tmp_path)
    assert seen == [expected]


def test_continuation_scene_snaps_a_truss_through(tmp_path):
    points = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.5]])
    meshio.write(tmp_path / "truss.vtu", meshio.Mesh(points, [("triangle", [[0, 1, 2]])]))
    result = run_scene({"lattice": {"type": "mesh", "file": str(tmp_path / "truss.vtu")},
                        "start": {"noise": 0.0},
                        "constraints": {"fixed": [0, 1],
                                        "lines": [{"node": 2, "direction": [0, 0, 1]}]},
                        "protocol": {"type": "continuation", "nodes": [2], "ds": 0.02,
                                     "max_displacement": 1.05}}, out_dir=tmp_path)
    assert result["converged"]
    l0 = np.hypot(1.0, 0.5)
    l_star = l0 ** (1 / 3)
    p_max = 2 * np.sqrt(l_star**2 - 1) * (l0 / l_star - 1)  # von Mises truss, k = L = 1
    assert max(result["limit_loads"]) == pytest.approx(p_max, rel=2e-4)
    assert result["displacement"][-1][0][2] < -1.0  # snapped through to the other side


@pytest.mark.slow
def test_sphere_scene_equals_the_library_and_rejects_an_unfitting_cap(tmp_path, capsys):
    from springfem.commands.cli import main
    from springfem.protocols.shape import shape

    scene = {"lattice": {"type": "puckered", "rows": 5, "cols": 5},
             "energy": {"bending": "paper", "edge_springs": 0.1},
             "protocol": {"type": "shape", "surface": "sphere", "curvature": 0.3}}
    path = write(tmp_path / "sphere.toml", scene)
    assert main(["run", str(path), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    direct = shape(lattices.puckered(5, 5), surface="sphere", curvature=0.3, bending="paper",
                   edge_springs=0.1)
    assert result["eta"] == direct["eta"] and result["nit"] == direct["nit"]
    assert (result["surface"], result["curvature"], result["angle"]) == ("sphere", 0.3, None)
    assert result["R"] == pytest.approx(1 / 0.3)
    assert result["fit_curvatures_goal"] == pytest.approx(direct["fit_curvatures"]["goal"])
    # a cap beyond a hemisphere for this sheet: found after the flat relaxation, still exit 2
    scene["protocol"]["curvature"] = 0.9
    with pytest.raises(SceneError, match=r"^\[protocol\] curvature: .*hemisphere"):
        run_scene(scene)


@pytest.mark.slow
def test_flip_scene_flips_the_middle_apex(tmp_path, capsys):
    from springfem.commands.cli import main

    scene = {"lattice": {"type": "puckered", "rows": 7, "cols": 7},
             "energy": {"bending": "paper"}, "protocol": {"type": "flip"},
             "output": {"vtu": "f.vtu"}}
    result = run_scene(scene, out_dir=tmp_path)
    lat = lattices.puckered(7, 7)
    apexes = np.flatnonzero(lat.point_data["apex"] & ~lat.boundary_nodes())
    middle = 0.5 * (lat.points.max(0) + lat.points.min(0))
    nearest = apexes[np.argmin(np.linalg.norm(lat.points[apexes] - middle, axis=1))]
    assert result["node"] == nearest and result["flipped"] and result["converged"]
    assert result["moved_most"][0] == nearest and result["node_displacement"] > 0.5
    # mirroring one pyramid changes the sheet's shape but hardly its intrinsic curvature
    assert abs(result["total_deficit_change"]) < 1e-2
    assert result["mean_curvature_change_total"] > 1.0
    assert abs(result["energy_after"] - result["energy_before"]) < 0.05 * result["energy_before"]
    mesh = meshio.read(tmp_path / "f.vtu")
    moved = np.linalg.norm(mesh.point_data["flip_displacement"], axis=1)
    assert moved[nearest] == pytest.approx(result["moved_most_distance"][0], rel=1e-6)
    np.testing.assert_allclose(mesh.point_data["flip_distance"], moved, atol=1e-6)
    json.dumps(result)
    # a boundary node cannot be flipped: a scene error (exit status 2)
    path = write(tmp_path / "bad.toml", {**scene, "protocol": {"type": "flip", "node": 0},
                                         "output": {}})
    assert main(["run", str(path)]) == 2
    assert "[protocol] node: node 0 is not an interior node" in capsys.readouterr().err
