"""A state springfem writes loads back as the same lattice, hinges and energy.

The energy is compared at the stored state, to round-off: springs rebuilt from the mesh
edges at their current lengths (what any other mesh gets) would give another energy, and
so would another spacing (the default hinge constant scales with a^2) or other rest angles.
"""

import meshio
import numpy as np
import pytest

import springfem
from springfem import io, lattices
from springfem.scene import load_scene, run_scene
from springfem.scene.parts import build

RTOL = 1e-12


def spring_set(lat):
    """The springs as a set of (lo, hi, rest length, stiffness, kind), order-free."""
    lo, hi = np.sort(lat.springs, axis=1).T
    return set(zip(lo.tolist(), hi.tolist(), lat.rest_length.tolist(), lat.stiffness.tolist(),
                   lat.spring_kind.tolist()))


def hinge_set(lat):
    return set(map(tuple, lat.hinges().tolist()))


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """A puckered sheet with edge springs, uneven stiffness and paper hinges of a
    non-default C and spacing, perturbed off its flat state and written."""
    lat = lattices.with_edge_springs(lattices.puckered(5, 5, a=1.3))
    lat.stiffness = np.random.default_rng(0).uniform(0.5, 2.0, lat.n_springs)
    model = springfem.Model(lat, "paper", C=2e-3)
    rng = np.random.default_rng(1)
    x = lat.points + rng.normal(0.0, 0.05, lat.points.shape)
    path = io.write_vtu(tmp_path_factory.mktemp("rt") / "state.vtu", lat, x,
                        gradient=model.gradient(x), model=model)
    return lat, model, x, path


def test_the_energy_differs_if_the_springs_are_rebuilt(written):
    """The check below can fail: the mesh edges at their current lengths give another
    energy, and the mesh has fewer springs than the sheet (no edge springs)."""
    lat, model, x, path = written
    rebuilt = lattices.from_mesh(meshio.Mesh(x, [("triangle", lat.triangles)]))
    e = springfem.Model(rebuilt, "paper", C=2e-3).energy(x)
    assert rebuilt.n_springs < lat.n_springs
    assert abs(e - model.energy(x)) > 1e-3 * model.energy(x)


@pytest.mark.parametrize("suffix", [".vtu", ".vtm"])
def test_from_mesh_gives_back_the_lattice_and_its_energy(written, suffix):
    lat, model, x, path = written
    back = lattices.from_mesh(path.with_suffix(suffix))
    np.testing.assert_array_equal(back.points, x)
    assert spring_set(back) == spring_set(lat)
    assert hinge_set(back) == hinge_set(lat)
    assert back.a == lat.a
    assert back.saved_bending == {"bending": "paper", "C": 2e-3, "offset": 1.1}
    assert set(back.point_data) == set(lat.point_data)  # the derived arrays are left out
    e = springfem.Model(back, **back.saved_bending).energy(back.points)
    assert e == pytest.approx(model.energy(x), rel=RTOL)
    # a model with the default C of the loaded spacing matches one of the written spacing
    assert (springfem.Model(back, "paper").C
            == pytest.approx(springfem.Model(lat, "paper").C, rel=RTOL))


@pytest.mark.parametrize("suffix", [".vtu", ".vtm"])
@pytest.mark.parametrize("energy", [{}, {"bending": "paper"}])
def test_a_mesh_scene_starts_from_the_state_with_its_energy(written, suffix, energy):
    """Without [energy], or with bending alone, the scene takes the file's hinges."""
    lat, model, x, path = written
    scene = load_scene({"lattice": {"type": "mesh", "file": str(path.with_suffix(suffix))},
                        "energy": energy, "start": {"noise": 0.0}})
    assert scene["lattice"]["a"] == lat.a and scene["energy"]["C"] == 2e-3
    back, m, _, x0 = build(scene)
    np.testing.assert_array_equal(x0, x)
    assert spring_set(back) == spring_set(lat)
    assert m.energy(x0) == pytest.approx(model.energy(x), rel=RTOL)


def test_a_scene_may_set_other_hinges_and_k(written):
    lat, model, x, path = written
    scene = load_scene({"lattice": {"type": "mesh", "file": str(path)},
                        "energy": {"k": 2.0, "bending": "paper", "C": 1e-2}})
    assert scene["energy"]["C"] == 1e-2
    back = build(scene)[0]
    np.testing.assert_allclose(sorted(back.stiffness), sorted(2.0 * lat.stiffness), rtol=RTOL)
    doubled = load_scene({"lattice": {"type": "mesh", "file": str(path)}, "energy": {"k": 2.0}})
    assert doubled["energy"]["C"] == pytest.approx(4e-3, rel=RTOL)  # C scales with k


def test_edge_springs_on_a_state_that_has_them_is_an_error(written):
    from springfem.errors import SceneError

    path = written[3]
    with pytest.raises(SceneError, match=r"^\[energy\] edge_springs: the mesh already has"):
        load_scene({"lattice": {"type": "mesh", "file": str(path)},
                    "energy": {"edge_springs": 0.1}})


def test_dihedral_rest_angles_and_per_hinge_stiffness_survive(tmp_path):
    """theta0 are the angles of the written model's reference, not those of the stored
    positions: a model rebuilt at the stored positions would have zero hinge energy."""
    lat = lattices.random(5, 5, seed=2)
    rng = np.random.default_rng(3)
    bumpy = lat.copy(lat.points + [0, 0, 1] * rng.normal(0, 0.1, (lat.n_nodes, 1)))
    k_theta = rng.uniform(1e-3, 3e-3, len(lat.hinges()))
    model = springfem.Model(bumpy, "dihedral", k_theta=k_theta)  # theta0 of the bumps
    x = lat.points + rng.normal(0, 0.03, lat.points.shape)
    path = io.write_vtu(tmp_path / "d.vtu", bumpy, x, model=model)
    back = lattices.from_mesh(path.with_suffix(".vtm"))
    saved = back.saved_bending
    assert saved["bending"] == "dihedral"
    np.testing.assert_array_equal(saved["k_theta"], k_theta)
    np.testing.assert_array_equal(saved["theta0"], model.theta0)
    assert springfem.Model(back, **saved).energy(x) == pytest.approx(model.energy(x), rel=RTOL)
    hinges_only = springfem.Model(back, "dihedral", k_theta=k_theta).energy(x)
    assert abs(hinges_only - model.energy(x)) > 1e-6


def test_scene_output_loads_back_with_the_same_energy(tmp_path):
    """The whole path: a scene writes [output] vtu, a mesh scene reads the .vtu and the
    .vtm at that state (maxiter = 0: no step) and reports the same energy."""
    first = {"lattice": {"type": "puckered", "rows": 5, "cols": 5},
             "energy": {"edge_springs": 0.1, "bending": "paper", "C": 1e-3},
             "start": {"noise": 0.05}, "solver": {"maxiter": 3},
             "output": {"vtu": "state.vtu"}}
    written = run_scene(first, out_dir=tmp_path)
    for name in ("state.vtu", "state.vtm"):
        again = run_scene({"lattice": {"type": "mesh", "file": str(tmp_path / name)},
                           "start": {"noise": 0.0}, "solver": {"maxiter": 0}},
                          out_dir=tmp_path)
        assert again["n_springs"] == written["n_springs"]
        assert again["n_hinges"] == written["n_hinges"]
        assert again["energy"] == pytest.approx(written["energy"], rel=RTOL)


def test_read_vtu_keeps_the_spacing_and_hinges(written):
    lat, model, x, path = written
    back, x_read, _ = io.read_vtu(path)
    assert back.a == lat.a and back.saved_bending["C"] == 2e-3
    np.testing.assert_array_equal(x_read, x)


def test_a_surface_without_its_springs_file_warns(written, tmp_path):
    lat, model, x, path = written
    lone = tmp_path / "lone.vtu"
    lone.write_bytes(path.read_bytes())
    with pytest.warns(lattices.LatticeWarning, match="without its springs file"):
        back = lattices.from_mesh(lone)
    assert back.n_springs < lat.n_springs and back.saved_bending is None


def test_the_springs_file_alone_says_which_file_to_give(written):
    path = written[3]
    with pytest.raises(ValueError, match="give state.vtu or state.vtm"):
        lattices.from_mesh(path.with_name("state_springs.vtu"))


def test_a_foreign_vtm_is_refused_with_what_to_do(tmp_path):
    vtm = tmp_path / "other.vtm"
    vtm.write_text('<VTKFile type="vtkMultiBlockDataSet"><vtkMultiBlockDataSet>'
                   '<DataSet index="0" file="a.vtu"/></vtkMultiBlockDataSet></VTKFile>')
    with pytest.raises(ValueError, match="not a multiblock written by springfem"):
        lattices.from_mesh(vtm)


def test_a_clashing_field_name_is_refused(tmp_path, written):
    lat = written[0]
    with pytest.raises(ValueError, match="'lattice_a' is a name springfem writes itself"):
        io.write_vtu(tmp_path / "c.vtu", lat, field_data={"lattice_a": 2.0})


def test_a_springs_file_of_another_write_is_refused(written, tmp_path):
    lat, model, x, path = written
    io.write_vtu(tmp_path / "s.vtu", lat, x + 0.5, model=model)
    io.write_vtu(tmp_path / "t.vtu", lat, x, model=model)
    (tmp_path / "t_springs.vtu").write_bytes((tmp_path / "s_springs.vtu").read_bytes())
    with pytest.raises(ValueError, match="t_springs.vtu has other points than the surface"):
        lattices.from_mesh(tmp_path / "t.vtu")


def test_series_frames_load_back_as_states(tmp_path, written):
    lat, model, x, _ = written
    frames = [lat.points, x]
    pvd = io.write_series(tmp_path / "run.pvd", lat, frames, model=model)
    back = lattices.from_mesh(pvd.with_name("run_0001.vtu"))
    assert spring_set(back) == spring_set(lat)
    e = springfem.Model(back, **back.saved_bending).energy(back.points)
    assert e == pytest.approx(model.energy(x), rel=RTOL)


def test_per_hinge_paper_constants_survive(tmp_path):
    """One C per hinge (weakened on a fold line, say) is written and read back as such."""
    lat = lattices.puckered(5, 5)
    C = np.random.default_rng(4).uniform(1e-4, 1e-3, len(lat.hinges()))
    model = springfem.Model(lat, "paper", C=C)
    x = lat.points + np.random.default_rng(5).normal(0, 0.05, lat.points.shape)
    path = io.write_vtu(tmp_path / "c.vtu", lat, x, model=model)
    back = lattices.from_mesh(path)
    np.testing.assert_array_equal(back.saved_bending["C"], C)
    e = springfem.Model(back, **back.saved_bending).energy(x)
    assert e == pytest.approx(model.energy(x), rel=RTOL)
    assert springfem.Model(back, "paper", C=float(C.mean())).energy(x) != pytest.approx(
        model.energy(x), rel=1e-6)
