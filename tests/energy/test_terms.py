"""The hinge defaults live in one place: Model, the periodic problem and scenes share them."""

import numpy as np
import pytest

import springfem
from springfem import scene
from springfem.analysis import periodic
from springfem.elements import hinges
from springfem.energy import model, terms
from springfem.lattices import cells, validation


def _recording(monkeypatch, module):
    """Record every call of ``module.sheet_terms`` (the builder the module imported)."""
    calls = []
    real = module.sheet_terms

    def spy(*args, **kwargs):
        calls.append(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(module, "sheet_terms", spy)
    return calls


def test_scene_defaults_are_the_builders_constants():
    assert scene.C_DEFAULT is terms.C_DEFAULT
    assert scene.K_THETA_DEFAULT is terms.K_THETA_DEFAULT
    # the reference study's values, written out independently
    assert terms.C_DEFAULT == pytest.approx(1 / 3000, rel=1e-15)
    assert terms.K_THETA_DEFAULT == pytest.approx(1e-3, rel=1e-15)


@pytest.mark.parametrize("bending", ["paper", "dihedral"])
def test_model_and_periodic_problem_build_hinges_through_one_helper(monkeypatch, bending):
    k, a = 5.0, 2.0
    seen_model = _recording(monkeypatch, model)
    seen_periodic = _recording(monkeypatch, periodic)
    m = springfem.Model(springfem.lattices.equilateral(4, 4, a=a, k=k), bending=bending)
    pr = periodic.PeriodicProblem(cells.equilateral_cell((2, 2), a=a, k=k), bending=bending)
    assert len(seen_model) == 1 and len(seen_periodic) == 1
    for seen in (seen_model, seen_periodic):
        assert seen[0]["bending"] == bending and seen[0]["k_ref"] == k and seen[0]["a"] == a
    if bending == "paper":
        assert m.C == pr.C == pytest.approx(k * a**2 / 3000, rel=1e-15)
    else:
        assert m.k_theta == pr.k_theta == pytest.approx(1e-3 * k * a**2, rel=1e-15)
        # a flat sheet: every default rest angle is the flat angle of the kernel
        flat = float(hinges.dihedral_angle(np.array([[[0, 1, 0], [0, 0, 0], [1, 0, 0],
                                                      [1, -1, 0]]], float))[0])
        assert np.allclose(m.theta0, flat) and np.allclose(pr.theta0, flat)


def test_scene_default_matches_the_models():
    k, a = 3.0, 1.5
    lat = {"type": "equilateral", "rows": 3, "cols": 3, "a": a}
    for bending, key in (("paper", "C"), ("dihedral", "k_theta")):
        s = scene.load_scene({"lattice": lat, "energy": {"k": k, "bending": bending}})
        m = springfem.Model(springfem.lattices.equilateral(3, 3, a=a, k=k), bending=bending)
        assert s["energy"][key] == pytest.approx(getattr(m, key), rel=1e-15)


def test_hinge_parameters_are_checked_for_the_periodic_problem_too():
    cell = cells.equilateral_cell()
    with pytest.raises(ValueError, match="C must be positive"):
        periodic.PeriodicProblem(cell, bending="paper", C=-1.0)
    with pytest.raises(ValueError, match="k_theta must be positive"):
        periodic.PeriodicProblem(cell, bending="dihedral", k_theta=0.0)


def test_stiffness_bounds_follow_the_spacing_and_refuse_overflowing_constants():
    # hinge constants are bounded relative to a^2, so a sheet in any length unit of the
    # spacing range is accepted and its energy is the unit sheet's times a^2
    rng = np.random.default_rng(0)
    unit = springfem.lattices.equilateral(3, 3)
    x = unit.points + 0.05 * rng.standard_normal(unit.points.shape)
    E1 = springfem.Model(unit, bending="paper").energy(x)
    for a in (1e-30, 1e30):
        lat = springfem.lattices.equilateral(3, 3, a=a)
        assert springfem.Model(lat, bending="paper").energy(a * x) / a**2 == pytest.approx(
            E1, rel=1e-12)
    with pytest.raises(ValueError, match=r"C / a\^2 must lie in \[3.33333e-54, 1e\+50\]"):
        springfem.Model(unit, bending="paper", C=1e80)
    # the hinge defaults hold at both ends of the stiffness range
    lo, hi = validation.STIFFNESS_RANGE
    for k in (lo, hi):
        for bending in ("paper", "dihedral"):
            springfem.Model(springfem.lattices.equilateral(3, 3, k=k), bending=bending)
    with pytest.raises(ValueError, match=r"k_theta / a\^2 must lie"):
        springfem.Model(unit, bending="dihedral", k_theta=1e-60)
    with pytest.raises(ValueError, match=r"stiffnesses outside \[1e-50, 1e\+50\]"):
        springfem.lattices.Lattice(unit.points, unit.triangles, unit.springs, unit.rest_length,
                                   1e300)


@pytest.mark.parametrize("energy,message", [
    ({"k": 1e300}, r"\[energy\] k: expected a stiffness in \[1e-50, 1e\+50\]"),
    ({"k": 1e-4, "edge_springs": 1e-50}, r"\[energy\] edge_springs: .* \(ratio x k\)"),
    ({"bending": "paper", "C": 1e-60}, r"\[energy\] C: expected a value whose ratio to a\^2"),
])
def test_scene_stiffnesses_out_of_range_name_their_key(energy, message):
    with pytest.raises(scene.SceneError, match=message):
        scene.load_scene({"lattice": {"type": "equilateral", "rows": 3, "cols": 3},
                          "energy": energy})
    # a hinge constant is bounded relative to a^2: 1e-62 is ordinary for a = 1e-30
    lat = {"type": "equilateral", "rows": 3, "cols": 3, "a": 1e-30}
    if "C" in energy:
        scene.load_scene({"lattice": lat, "energy": dict(energy, C=1e-62)})
