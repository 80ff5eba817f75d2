"""Scale-free tolerances: ``gtol`` is in units of k a, so a sheet relaxes the same at any scale.

Independent argument: the energy of a spring network with bending C = k a^2 / 3000 is
k a^2 times a function of x / a; so is its minimum. A tolerance that is scale-free stops the
same sheet, scaled by a and k, at the same x / a and E / (k a^2), with the same status.
"""

import warnings

import numpy as np
import pytest
from scipy.spatial.distance import pdist

import springfem
from springfem.scene import run_scene

SCALES = [(a, k) for a in (1e-9, 1.0, 1e6) for k in (1e-12, 1.0, 1e12)]


def _sheet(a, k):
    lat = springfem.lattices.random(5, 5, a=a, k=k, seed=3)
    model = springfem.Model(lat, bending="paper", C=k * a**2 / 3000)
    rng = np.random.default_rng(0)
    x0 = lat.points + a * 1e-2 * rng.standard_normal(lat.points.shape)
    return model, x0


def _reference(method, gtol=1e-13):
    model, x0 = _sheet(1.0, 1.0)
    return springfem.relax(model, x0, method=method, gtol=gtol)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["newton", "flow"])
def test_default_gtol_means_the_same_at_every_scale(method):
    ref = _reference(method)
    # the same run at a = k = 1: a scale-free stop takes the same steps at every scale, so
    # the end points agree to round-off, closer than a stop at gtol can place them
    same = _reference(method, gtol=1e-10)
    for a, k in SCALES:
        model, x0 = _sheet(a, k)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no tolerance warning at any scale
            res = springfem.relax(model, x0, method=method)
        assert res.converged and res.status == 0, (a, k, res.message)
        assert res.grad_norm <= 1e-10 * k * a * 1.0000001
        e_rel = res.energy / (k * a**2)
        assert abs(e_rel - ref.energy) <= 1e-8 * ref.energy, (a, k)
        # positions up to a rigid motion (the free sheet's zero modes): all distances
        assert np.max(np.abs(pdist(res.x / a) - pdist(same.x))) <= 1e-6, (a, k)


def test_absolute_gtol_is_used_as_given():
    """``gtol_abs`` is a force: on a sheet with k a = 1e-9 a loose absolute 1e-10 stops
    early (and warns), the relative default does not."""
    model, x0 = _sheet(1e-9, 1.0)
    with pytest.warns(RuntimeWarning, match="absolute gradient max-norm"):
        loose = springfem.relax(model, x0, gtol_abs=1e-10)
    tight = springfem.relax(model, x0)
    assert loose.grad_norm <= 1e-10 and tight.grad_norm <= 1e-19
    assert loose.nit < tight.nit


def test_scene_reports_the_tolerance_and_its_unit():
    base = {"lattice": {"type": "random", "size": 4, "a": 1e-9}, "energy": {"k": 1e12}}
    r = run_scene(base)
    assert r["gtol_unit"] == "k a" and r["gtol"] == 1e-10
    assert r["force_unit"] == pytest.approx(1e3) and r["gtol_abs"] == pytest.approx(1e-7)
    assert r["grad_norm_rel"] == pytest.approx(r["grad_norm"] / 1e3)
    r = run_scene({**base, "solver": {"gtol_abs": 1e-5}})
    assert r["gtol_unit"].startswith("absolute") and r["gtol_abs"] == 1e-5


@pytest.mark.parametrize("a,k", [(1e-9, 1.0), (1e6, 1e12)])
def test_scene_relaxes_to_the_same_relative_state(a, k):
    sc = {"lattice": {"type": "random", "size": 5, "seed": 2}, "energy": {"bending": "paper"}}
    one = run_scene(sc)
    scaled = run_scene({"lattice": {**sc["lattice"], "a": a},
                        "energy": {**sc["energy"], "k": k}})
    assert one["converged"] and scaled["converged"] and one["status"] == scaled["status"]
    assert scaled["energy"] / (k * a**2) == pytest.approx(one["energy"], rel=1e-8)


SHAPE = {"lattice": {"type": "puckered", "rows": 5, "cols": 5},
         "energy": {"bending": "paper", "edge_springs": 0.1},
         "protocol": {"type": "shape", "angle": 1.5 * np.pi}}


@pytest.fixture(scope="module")
def shaped_at_unit_scale():
    return run_scene(SHAPE)


@pytest.mark.slow
@pytest.mark.parametrize("a,k", [(1e-9, 1.0), (1e6, 1e12)])
def test_shape_scene_gives_the_same_eta_at_every_scale(shaped_at_unit_scale, a, k):
    # the flow (the shape protocol's default) ends at the same x / a at every scale, so
    # everything measured on it must agree to round-off: eta is a ratio of lengths squared
    one = shaped_at_unit_scale
    scaled = run_scene({**SHAPE, "lattice": {**SHAPE["lattice"], "a": a},
                        "energy": {**SHAPE["energy"], "k": k}})
    assert one["converged"] and scaled["converged"]
    assert scaled["energy"] / (k * a**2) == pytest.approx(one["energy"], rel=1e-8)
    assert scaled["R"] / a == pytest.approx(one["R"], rel=1e-12)
    assert scaled["eta"] == pytest.approx(one["eta"], rel=1e-9)
