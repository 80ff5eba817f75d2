"""The springfem command line: exit statuses, stdout/stderr discipline, JSON, demo."""

import json
import re
import tomllib
from pathlib import Path

import pytest

import springfem
from springfem import lattices
from springfem.commands.cli import main
from springfem.scene import dumps_toml, load_scene
from springfem.solvers.starts import flat_start

ROOT = Path(__file__).resolve().parents[2]

REQUIRED = {"energy", "grad_norm", "nit", "converged", "time_s", "n_nodes", "n_springs",
            "method", "backend"}


def scene_file(tmp_path, scene, name="scene.toml"):
    path = tmp_path / name
    path.write_text(dumps_toml(scene))
    return str(path)


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"springfem {springfem.__version__}"


def test_usage_errors(capsys):
    assert main([]) == 2
    assert main(["frobnicate"]) == 2
    assert main(["run"]) == 2
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize(("scene", "key"), [
    ({"lattice": {"rows": "eight"}}, "[lattice] rows: expected an integer >= 2, got 'eight'"),
    ({"solver": {"methd": "newton"}}, "[solver] methd: unknown key (did you mean 'method'?)"),
    ({"energy": {"k": True}}, "[energy] k: expected a number > 0, got True"),
    ({"lattice": {"spread": 3.0}}, "[lattice] spread: expected a number in [0, 2), got 3.0"),
    ({"lattice": {"type": "mesh", "file": "missing.msh"}}, "[lattice] file: mesh file not found"),
    ({"constraints": {"fixed": [64]}}, "[constraints] fixed[0]: expected a node index"),
])
def test_bad_scenes_exit_2_with_the_key_on_stderr(tmp_path, capsys, scene, key):
    path = scene_file(tmp_path, scene)
    for extra in ([], ["--json"], ["--print-scene"]):
        assert main(["run", path, *extra]) == 2
        out, err = capsys.readouterr()
        assert out == ""
        assert key in err and "Traceback" not in err


def test_toml_syntax_error_and_missing_file_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[lattice]\ntype = "random\n')
    assert main(["run", str(bad)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "TOML syntax error" in err and "Traceback" not in err
    assert main(["run", str(tmp_path / "nope.toml"), "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "scene file not found" in err


def test_run_json_matches_relax(tmp_path, capsys):
    scene = {"lattice": {"type": "random", "rows": 6, "cols": 6, "seed": 3},
             "energy": {"bending": "paper"}, "start": {"noise": 1e-3, "seed": 5}}
    assert main(["run", scene_file(tmp_path, scene), "--json", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    result = json.loads(out)  # the whole of stdout is one JSON object
    assert isinstance(result, dict) and REQUIRED <= set(result)
    lat = lattices.random(6, 6, seed=3)
    direct = springfem.relax(springfem.Model(lat, bending="paper"), flat_start(lat, 1e-3, 5))
    assert result["energy"] == pytest.approx(direct.energy, rel=1e-12, abs=0)
    assert result["converged"] is True and result["n_nodes"] == 36
    assert result["method"] == "newton" and result["files"] == {}
    assert list(tmp_path.iterdir()) == [tmp_path / "scene.toml"]


def test_run_summary_and_outputs(tmp_path, capsys):
    scene = {"lattice": {"type": "equilateral", "rows": 4, "cols": 4},
             "output": {"vtu": "eq.vtu"}}
    out_dir = tmp_path / "out"
    assert main(["run", scene_file(tmp_path, scene), "--out", str(out_dir), "-q"]) == 0
    out = capsys.readouterr().out
    assert "converged" in out and "energy" in out and str(out_dir / "eq.vtu") in out
    assert (out_dir / "eq.vtu").is_file()


def test_print_scene_is_the_resolved_scene(tmp_path, capsys):
    path = scene_file(tmp_path, {"lattice": {"type": "puckered", "rows": 5, "cols": 5},
                                 "energy": {"bending": "paper"}})
    assert main(["run", path, "--print-scene"]) == 0
    text = capsys.readouterr().out
    resolved = load_scene(path)
    assert load_scene(tomllib.loads(text)) == resolved
    assert "# vtu: not written" in text
    assert main(["run", path, "--print-scene", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == resolved


def test_not_converged_warns_or_fails(tmp_path, capsys):
    scene = {"lattice": {"rows": 5, "cols": 5}, "solver": {"maxiter": 1}}
    assert main(["run", scene_file(tmp_path, scene), "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["converged"] is False and "did not converge" in err
    scene["solver"]["require_converged"] = True
    assert main(["run", scene_file(tmp_path, scene), "--json"]) == 1
    out, err = capsys.readouterr()
    assert json.loads(out)["converged"] is False and "require_converged" in err


def test_solver_error_exits_1(tmp_path, capsys):
    # node 1 held on top of the fixed node 0: a zero-length spring, a model error
    scene = {"lattice": {"type": "equilateral", "rows": 3, "cols": 3},
             "constraints": {"fixed": [0], "prescribed": [{"node": 1, "position": [0, 0, 0]}]},
             "start": {"noise": 0.0}}
    assert main(["run", scene_file(tmp_path, scene), "--json"]) == 1
    out, err = capsys.readouterr()
    assert out == "" and "run failed" in err and "Traceback" not in err


@pytest.mark.slow
def test_demo(tmp_path, capsys):
    out_dir = tmp_path / "demo"
    assert main(["demo", "--out", str(out_dir), "--quiet"]) == 0
    out = capsys.readouterr().out
    eta = float(re.search(r"eta = ([0-9.eE+-]+)", out).group(1))
    assert 0 < eta < 1
    assert (out_dir / "demo.vtu").is_file()
    lat = springfem.io.read_vtu(out_dir / "demo.vtu")[0]
    assert lat.n_nodes == 49 and (lat.spring_kind == lattices.EDGE_SPRING).any()
