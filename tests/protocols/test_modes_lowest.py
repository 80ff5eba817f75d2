"""The k lowest modes through a scene: JSON, VTU point and field data, constraints, masses,
the PVD animation, the CLI summary, validation."""

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pytest
import scipy.linalg as la

import springfem
from springfem import lattices
from springfem.commands.cli import main
from springfem.io import read_field_data
from springfem.scene import SceneError, load_scene, run_scene

ROOT = Path(__file__).resolve().parents[2]
BASE = {"lattice": {"type": "random", "rows": 6, "cols": 6, "seed": 1},
        "energy": {"bending": "paper"}, "start": {"noise": 1e-2},
        "solver": {"gtol": 1e-12, "method": "newton"}, "output": {"vtu": "m.vtu"}}
FLOPPY_KEYS = {"n_zero", "n_rigid", "n_floppy", "n_self_stress", "gap", "threshold",
               "lambda_max", "maxwell_floppy", "modes_method", "floppiness_by_class"}


def scene(**protocol):
    return {**BASE, "protocol": {"type": "modes", **protocol}}


def model_of(bending="paper"):
    return springfem.Model(lattices.random(6, 6, seed=1), bending=bending)


def dense_projected(H, R, k):
    """Lowest k eigenvalues of H on the complement of span(R), by dense numpy eigh."""
    Q = la.null_space(R.T) if R.shape[1] else np.eye(H.shape[0])
    return np.linalg.eigvalsh(Q.T @ H @ Q)[:k]


def analytic_rigid(x):
    c = x - x.mean(axis=0)
    cols = [np.tile(np.eye(3)[a], len(x)) for a in range(3)]
    return np.stack(cols + [np.cross(np.eye(3)[a], c).ravel() for a in range(3)], axis=1)


def test_twenty_lowest_modes_in_json_and_vtu(tmp_path):
    result = run_scene(scene(k=20), out_dir=tmp_path)
    assert json.loads(json.dumps(result)) == result
    assert FLOPPY_KEYS <= set(result)  # the free sheet's numbers stay
    s = result["spectrum"]
    assert (s["k"], s["n_rigid"], s["rigid"], s["method"]) == (20, 6, "remove", "shift-invert")
    assert s["eigenvalue_unit"] == "k" and result["frequencies"] is None
    assert s["max_residual"] < 1e-10 and len(s["residuals"]) == 20
    mesh = meshio.read(result["files"]["vtu"])
    x = mesh.points
    H = model_of().hessian(x).toarray()
    w_ref = dense_projected(H, analytic_rigid(x), 20)
    np.testing.assert_allclose(result["eigenvalues"], w_ref, rtol=1e-8)
    names = [f"mode_{j:03d}" for j in range(20)]
    assert all(mesh.point_data[n].shape == (36, 3) for n in names)
    assert "mode_020" not in mesh.point_data
    V = np.stack([mesh.point_data[n].ravel() for n in names], axis=1)
    np.testing.assert_allclose(H @ V, V * w_ref, atol=1e-9 * w_ref[-1])
    field = read_field_data(result["files"]["vtu"])
    np.testing.assert_allclose(field["eigenvalues"], result["eigenvalues"], rtol=1e-15)
    assert field["eigenvalue_007"] == pytest.approx(result["eigenvalues"][7], rel=1e-15)
    assert (field["n_floppy"], field["n_rigid"], field["spectrum_n_rigid"],
            field["spectrum_n_floppy"]) == (result["n_floppy"], 6, 6, s["n_floppy"])
    assert field["spectrum_gap"] == pytest.approx(s["gap"], rel=1e-15)
    assert field["gap"] == pytest.approx(result["gap"], rel=1e-15)
    assert read_field_data(result["files"]["vtm"])["eigenvalue_019"] == pytest.approx(
        result["eigenvalues"][19], rel=1e-15)


def test_rigid_include_keeps_the_rigid_motions_first(tmp_path):
    result = run_scene(scene(k=8, rigid="include"), out_dir=tmp_path)
    assert result["spectrum"]["n_rigid"] == 6
    np.testing.assert_allclose(result["eigenvalues"][:6], 0.0,
                               atol=1e-8 * result["spectrum"]["lambda_max"])
    mesh = meshio.read(result["files"]["vtu"])
    V = np.stack([mesh.point_data[f"mode_{j:03d}"].ravel() for j in range(6)], axis=1)
    assert np.max(la.subspace_angles(V, analytic_rigid(mesh.points))) < 1e-6


def test_constrained_modes_through_a_scene(tmp_path):
    fixed = [0, 5, 30]
    s = {**scene(k=6), "constraints": {"fixed": fixed}}
    result = run_scene(s, out_dir=tmp_path)
    assert not FLOPPY_KEYS & set(result)  # the floppy analysis is of the free sheet only
    assert result["spectrum"]["n_rigid"] == 0 and result["spectrum"]["n_unknowns"] == 3 * 33
    mesh = meshio.read(result["files"]["vtu"])
    for j in range(6):
        assert np.all(mesh.point_data[f"mode_{j:03d}"][fixed] == 0.0)
    free = np.setdiff1d(np.arange(108), 3 * np.array(fixed)[:, None] + np.arange(3))
    H = model_of().hessian(mesh.points).toarray()[np.ix_(free, free)]
    np.testing.assert_allclose(result["eigenvalues"], np.linalg.eigvalsh(H)[:6], rtol=1e-8)


def test_masses_give_frequencies_with_units(tmp_path):
    result = run_scene(scene(k=5, masses="area", density=2.0), out_dir=tmp_path)
    s = result["spectrum"]
    assert (s["masses"], s["eigenvalue_unit"], s["frequency_unit"]) == (True, "k / m",
                                                                        "sqrt(k / m)")
    lat = lattices.random(6, 6, seed=1)
    m = springfem.modes.node_masses(lat, "area", density=2.0)
    mesh = meshio.read(result["files"]["vtu"])
    lam = la.eigh(model_of().hessian(mesh.points).toarray(), np.diag(np.repeat(m, 3)),
                  eigvals_only=True)
    np.testing.assert_allclose(result["frequencies"], np.sqrt(lam[6:11]), rtol=1e-8)
    assert read_field_data(result["files"]["vtu"])["frequency_002"] == pytest.approx(
        result["frequencies"][2], rel=1e-15)


def test_the_pvd_animates_one_mode_over_a_period(tmp_path):
    s = scene(k=3, animate=1, animate_frames=8, animate_amplitude=0.5)
    s["output"] = {"vtu": "m.vtu", "pvd": "anim/mode.pvd"}
    result = run_scene(s, out_dir=tmp_path)
    pvd = Path(result["files"]["pvd"])
    steps = [float(d.get("timestep")) for d in ET.parse(pvd).getroot().iter("DataSet")]
    assert steps[::2] == [j / 8 for j in range(8)]
    v = meshio.read(result["files"]["vtu"]).point_data["mode_001"]
    x = meshio.read(result["files"]["vtu"]).points
    frame = meshio.read(pvd.with_name("mode_0002.vtu"))  # t = 1/4: the largest swing
    d = frame.points - x
    assert np.max(np.linalg.norm(d, axis=1)) == pytest.approx(0.5, rel=1e-6)  # 0.5 a, a = 1
    np.testing.assert_allclose(d, 0.5 * v / np.max(np.linalg.norm(v, axis=1)), atol=1e-6)
    np.testing.assert_allclose(frame.point_data["displacement"], d, atol=1e-6)


def test_cli_summary_and_json(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('[lattice]\ntype = "random"\nrows = 5\ncols = 5\n[energy]\n'
                    'bending = "paper"\n[protocol]\ntype = "modes"\nk = 4\n')
    assert main(["run", str(path), "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "lowest    4 modes (shift-invert, rigid remove: 6 rigid" in text
    assert main(["run", str(path), "--json", "--quiet", "--out", str(tmp_path)]) == 0
    assert len(json.loads(capsys.readouterr().out)["eigenvalues"]) == 4


@pytest.mark.parametrize("protocol, extra, message", [
    ({"k": -1}, {}, "[protocol] k: expected an integer >= 0"),
    ({"k": 200}, {}, "[protocol] k: expected at most 102 modes"),
    ({"k": 2, "masses": "lumped"}, {}, "[protocol] masses: expected one of"),
    ({"k": 2, "density": 0}, {}, "[protocol] density: expected a number > 0"),
    ({"k": 2, "sigma": "low"}, {}, '[protocol] sigma: expected a finite number or "auto"'),
    ({"k": 2, "eigensolver": "arpack"}, {}, "[protocol] eigensolver: expected one of"),
    ({}, {"output": {"pvd": "a.pvd"}}, "[output] pvd: protocol 'modes' writes a PVD"),
    ({"k": 2, "animate": 2}, {"output": {"pvd": "a.pvd"}}, "[protocol] animate: expected"),
    ({"k": 2, "animate_frames": 1}, {}, "[protocol] animate_frames: expected an integer >= 2"),
    ({}, {"constraints": {"fixed": [0]}}, "[constraints]: protocol 'modes'"),
])
def test_lowest_modes_validation(protocol, extra, message):
    with pytest.raises(SceneError) as err:
        load_scene({"lattice": {"rows": 6, "cols": 6}, "protocol": {"type": "modes", **protocol},
                    **extra})
    assert str(err.value).startswith(message), str(err.value)


def test_a_sigma_inside_the_spectrum_gives_the_modes_nearest_it(tmp_path):
    low = run_scene(scene(k=12), out_dir=tmp_path)["eigenvalues"]
    sigma = 0.5 * (low[8] + low[9])
    near = run_scene(scene(k=2, sigma=sigma), out_dir=tmp_path)
    np.testing.assert_allclose(near["eigenvalues"], low[8:10], rtol=1e-8)
    assert near["spectrum"]["sigma"] == sigma


def test_lowest_modes_example_through_the_cli(tmp_path, capsys):
    path = ROOT / "examples" / "modes-lowest-random.toml"
    assert main(["run", str(path), "--json", "--quiet", "--out", str(tmp_path)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["converged"] and len(result["eigenvalues"]) == 20
    assert result["spectrum"]["n_rigid"] == 6 and result["spectrum"]["masses"]
    np.testing.assert_allclose(result["frequencies"], np.sqrt(result["eigenvalues"]), rtol=1e-12)
    mesh = meshio.read(result["files"]["vtu"])
    assert sorted(k for k in mesh.point_data if k.startswith("mode_")) == [
        f"mode_{j:03d}" for j in range(20)]
    assert len(result["files"]["pvd_files"]) == 2 * 24


def test_vtk_reads_the_modes_as_vectors_ready_for_warp_by_vector(tmp_path):
    # VTK's own reader (what ParaView runs): every mode a 3-component point vector, the
    # eigenvalues field data, and Warp By Vector moves each node by scale * mode
    pv = pytest.importorskip("pyvista")
    result = run_scene(scene(k=3), out_dir=tmp_path)
    grid = pv.read(result["files"]["vtu"])
    assert grid.point_data["mode_002"].shape == (36, 3)
    np.testing.assert_allclose(grid.field_data["eigenvalues"], result["eigenvalues"],
                               rtol=1e-15)
    warped = grid.warp_by_vector("mode_001", factor=2.0)
    np.testing.assert_allclose(warped.points - grid.points,
                               2.0 * grid.point_data["mode_001"], atol=1e-12)
    blocks = pv.read(result["files"]["vtm"])
    assert "mode_000" in blocks["surface"].point_data
