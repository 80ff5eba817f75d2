"""A results directory knows what made it: mesh contents, resolved defaults, springfem version."""

import hashlib
import json

import meshio
import numpy as np

import springfem.scene.schema
from springfem.commands.cli import main
from springfem.runs.store import Store
from springfem.scene import dumps_toml

_FOUR = ([[0, 0, 0], [1, 0, 0], [0.5, 0.8, 0], [0.5, -0.8, 0]], [[0, 1, 2], [1, 0, 3]])
_THREE = ([[0, 0, 0], [1, 0, 0], [0.5, 0.8, 0]], [[0, 1, 2]])


def _mesh(path, mesh):
    points, triangles = mesh
    meshio.write(path, meshio.Mesh(np.asarray(points, float), [("triangle", triangles)]))


def _mesh_scene(tmp_path):
    _mesh(tmp_path / "m.vtu", _FOUR)
    path = tmp_path / "s.toml"
    path.write_text(dumps_toml({"lattice": {"type": "mesh", "file": "m.vtu"}}))
    return str(path)


def _sweep(scene, out, seeds="0:2", *extra):
    return ["sweep", scene, "--scheduler", "none", "--param", f"start.seed={seeds}", "--out",
            str(out), "-q", *extra]


def _n_nodes(out):
    return sorted(r["n_nodes"] for r in Store.read(out).records())


def test_a_replaced_mesh_is_refused_naming_the_file_then_fresh_starts_again(tmp_path, capsys):
    scene, out = _mesh_scene(tmp_path), tmp_path / "r"
    assert main(_sweep(scene, out)) == 0
    _mesh(tmp_path / "m.vtu", _THREE)
    capsys.readouterr()
    assert main(_sweep(scene, out, "0:3")) == 2
    err = capsys.readouterr().err
    assert err.startswith("springfem: error: ") and "Traceback" not in err
    assert f"the file {tmp_path / 'm.vtu'} that the scene reads has changed" in err
    assert "--fresh" in err
    assert _n_nodes(out) == [4, 4]  # nothing was added
    assert main(_sweep(scene, out, "0:3", "--fresh")) == 0
    assert _n_nodes(out) == [3, 3, 3]
    assert main(_sweep(scene, out, "0:3")) == 0  # and it resumes as usual


def test_run_results_of_a_replaced_mesh_is_refused_not_shown_as_done(tmp_path, capsys):
    scene, out = _mesh_scene(tmp_path), tmp_path / "res"
    assert main(["run", scene, "--results", str(out), "-q"]) == 0
    _mesh(tmp_path / "m.vtu", _THREE)
    capsys.readouterr()
    assert main(["run", scene, "--results", str(out), "-q"]) == 2
    captured = capsys.readouterr()
    assert "already done" not in captured.err and captured.out == ""
    assert "m.vtu that the scene reads has changed" in captured.err
    assert main(["run", scene, "--results", str(out), "-q", "--json", "--fresh"]) == 0
    assert json.loads(capsys.readouterr().out)["n_nodes"] == 3
    assert _n_nodes(out) == [3]


def test_another_springfem_version_is_refused_naming_both(tmp_path, capsys):
    scene, out = _mesh_scene(tmp_path), tmp_path / "r"
    assert main(_sweep(scene, out)) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["springfem"] = "0.0.1"
    (out / "manifest.json").write_text(json.dumps(manifest))
    capsys.readouterr()
    assert main(_sweep(scene, out)) == 2
    err = capsys.readouterr().err
    assert f"springfem 0.0.1 made it, this is springfem {springfem.__version__}" in err


def test_a_changed_default_is_refused_naming_the_key(tmp_path, capsys, monkeypatch):
    scene, out = _mesh_scene(tmp_path), tmp_path / "r"
    assert main(_sweep(scene, out)) == 0
    monkeypatch.setattr(springfem.scene.schema, "GTOL", 1e-9)  # what a new default would do
    capsys.readouterr()
    assert main(_sweep(scene, out, "2:4")) == 2  # also for tasks it has never run
    err = capsys.readouterr().err
    assert "[solver] gtol (1e-10 then, 1e-09 now)" in err
    assert main(["run", scene, "--results", str(tmp_path / "one"), "-q"]) == 0
    monkeypatch.setattr(springfem.scene.schema, "GTOL", 1e-10)
    assert main(["run", scene, "--results", str(tmp_path / "one"), "-q"]) == 2
    assert "[solver] gtol (1e-09 then, 1e-10 now)" in capsys.readouterr().err


def test_an_unchanged_scene_resumes_and_the_manifest_records_its_inputs(tmp_path, capsys):
    scene, out = _mesh_scene(tmp_path), tmp_path / "r"
    assert main(_sweep(scene, out)) == 0
    (tmp_path / "s.toml").write_text("# a comment\n" + (tmp_path / "s.toml").read_text())
    assert main(_sweep(scene, out, "0:3")) == 0
    assert "3 tasks: 2 already done, 1 run" in capsys.readouterr().out
    fingerprint = json.loads((out / "manifest.json").read_text())["fingerprint"]
    digest = hashlib.sha256((tmp_path / "m.vtu").read_bytes()).hexdigest()
    assert fingerprint["inputs"] == {str(tmp_path / "m.vtu"): digest}
    assert len(fingerprint["resolved"]) == 3


def test_fresh_never_empties_a_folder_that_is_not_a_results_directory(tmp_path, capsys):
    scene, mine = _mesh_scene(tmp_path), tmp_path / "mine"
    (mine / "records").mkdir(parents=True)
    (mine / "records" / "notes.txt").write_text("not springfem's")
    assert main(_sweep(scene, mine, "0:2", "--fresh")) == 2
    assert "not a springfem results directory" in capsys.readouterr().err
    assert (mine / "records" / "notes.txt").read_text() == "not springfem's"
