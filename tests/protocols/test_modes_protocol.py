"""The modes protocol: JSON and VTU, the rigid reading, the unrelaxed start, validation."""

import json
from pathlib import Path

import meshio
import numpy as np
import pytest

import springfem
from springfem import lattices
from springfem.analysis.modes import (
    floppy_modes,
)
from springfem.commands.cli import main
from springfem.scene import SceneError, load_scene, run_scene

ROOT = Path(__file__).resolve().parents[2]


# -- the modes protocol ----------------------------------------------------------------

MODES_KEYS = {"n_zero", "n_rigid", "n_floppy", "n_self_stress", "gap", "n_nodes", "n_springs",
              "energy", "grad_norm", "converged", "threshold", "lambda_max", "maxwell_floppy"}


def test_modes_protocol_json_and_vtu(tmp_path):
    scene = {"lattice": {"type": "random", "rows": 6, "cols": 6, "seed": 1},
             "start": {"noise": 1e-2}, "solver": {"gtol": 1e-12},
             "protocol": {"type": "modes", "write_modes": True, "max_modes": 3},
             "output": {"vtu": "m.vtu"}}
    result = run_scene(scene, out_dir=tmp_path)
    assert MODES_KEYS <= set(result) and result["protocol"] == "modes"
    assert json.loads(json.dumps(result)) == result  # JSON-able as it is
    assert result["converged"] and result["relaxed"] and result["nit"] > 0
    assert (result["n_zero"], result["n_rigid"], result["n_floppy"], result["n_self_stress"],
            result["maxwell_floppy"]) == (23, 6, 17, 0, 17)
    mesh = meshio.read(result["files"]["vtu"])
    assert {"floppiness", "floppiness_floppy", "floppiness_null", "mode_0", "mode_1",
            "mode_2"} <= set(mesh.point_data)
    assert "mode_3" not in mesh.point_data
    lat = lattices.random(6, 6, seed=1)
    r = floppy_modes(springfem.Model(lat), mesh.points)
    np.testing.assert_allclose(mesh.point_data["floppiness"], r.floppiness, atol=1e-6)
    modes = np.stack([mesh.point_data[f"mode_{j}"].ravel() for j in range(3)], axis=1)
    np.testing.assert_allclose(modes.T @ modes, np.eye(3), atol=1e-6)
    assert np.linalg.norm(modes - r.modes @ (r.modes.T @ modes)) < 1e-6  # in the subspace


def test_modes_protocol_rigid_key_picks_the_reading(tmp_path):
    base = {"lattice": {"type": "puckered", "rows": 5, "cols": 5}, "start": {"noise": 1e-3},
            "solver": {"gtol": 1e-12, "method": "newton"}, "output": {"vtu": "m.vtu"}}
    got = {}
    for rigid in ("remove", "include"):
        scene = {**base, "protocol": {"type": "modes", "rigid": rigid}}
        result = run_scene(scene, out_dir=tmp_path / rigid)
        mesh = meshio.read(result["files"]["vtu"])
        F, F_f, F_n = (mesh.point_data[k] for k in ("floppiness", "floppiness_floppy",
                                                    "floppiness_null"))
        assert result["rigid"] == rigid
        np.testing.assert_array_equal(F, F_f if rigid == "remove" else F_n)
        assert np.all(F_n >= F_f - 1e-9) and np.max(F_n - F_f) > 0.01
        interior = result["floppiness_by_class"]["classes"]["interior"]
        np.testing.assert_allclose(interior["F"], F[~lattices.puckered(5, 5).boundary_nodes()]
                                   .mean(axis=0), atol=1e-6)
        got[rigid] = interior["F"]
    assert got["include"][0] > got["remove"][0] + 1e-3  # in-plane: only rigid motions


def test_modes_protocol_without_relaxation():
    scene = {"lattice": {"type": "equilateral", "rows": 5, "cols": 5}, "start": {"noise": 0.0},
             "protocol": {"type": "modes", "relax": False}}
    result = run_scene(scene)
    assert (result["nit"], result["method"], result["converged"]) == (0, "none", True)
    assert (result["n_zero"], result["n_floppy"]) == (25 + 3, 25 - 3)
    assert result["files"] == {}


def test_modes_example_through_the_cli(tmp_path, capsys):
    path = ROOT / "examples" / "modes-puckered.toml"
    assert main(["run", str(path), "--json", "--quiet", "--out", str(tmp_path)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert MODES_KEYS <= set(result)
    assert result["n_floppy"] == result["maxwell_floppy"] == 21 and result["n_rigid"] == 6
    mesh = meshio.read(result["files"]["vtu"])
    F = mesh.point_data["floppiness"]
    assert F.shape == (49, 3) and np.all(F[[0, 42], 2] > 0.9)  # the two-spring corners
    assert sorted(k for k in mesh.point_data if k.startswith("mode_")) == [
        f"mode_{j}" for j in range(5)]


@pytest.mark.parametrize("protocol, constraints, message", [
    ({"type": "modes", "rel_tol": 0.0}, {}, "[protocol] rel_tol: expected a number in (0, 1)"),
    ({"type": "modes", "relax": 1}, {}, "[protocol] relax: expected true or false"),
    ({"type": "modes", "max_modes": -1}, {}, "[protocol] max_modes: expected an integer >= 0"),
    ({"type": "modes", "rigid": "keep"}, {}, "[protocol] rigid: "),
    ({"type": "relax", "rigid": "include"}, {},
     "[protocol] rigid: applies only to protocol type 'modes'"),
    ({"type": "relax", "write_modes": True}, {},
     "[protocol] write_modes: applies only to protocol type 'modes'"),
    ({"type": "modes"}, {"fixed": [0]}, "[constraints]: protocol 'modes'"),
])
def test_modes_protocol_validation(protocol, constraints, message):
    with pytest.raises(SceneError) as err:
        load_scene({"lattice": {"rows": 4, "cols": 4}, "protocol": protocol,
                    "constraints": constraints})
    assert str(err.value).startswith(message)


def test_modes_protocol_defaults():
    p = load_scene({"protocol": {"type": "modes"}})["protocol"]
    assert p == {"type": "modes", "relax": True, "rel_tol": 1e-8, "write_modes": False,
                 "max_modes": 10, "rigid": "remove", "k": 0, "masses": "none", "density": 1.0,
                 "sigma": "auto", "eigensolver": "auto", "animate": 0,
                 "animate_amplitude": 0.2, "animate_frames": 24}
