"""Springback of a shaped, nearly closed puckered cylinder."""

import numpy as np
import pytest

import springfem
from springfem.io.checkpoint import Checkpoint
from springfem.lattices import spring_lengths
from springfem.protocols import goals
from springfem.protocols.shape import shape
from springfem.protocols.springback import fit_axis, springback

pv = pytest.importorskip("pyvista")

STRENGTHS = [1e-5, 1e-3, 0.3]


@pytest.fixture(scope="module")
def shaped():
    return shape(springfem.lattices.puckered(7, 7), angle=1.9 * np.pi, edge_springs=0.1)


@pytest.fixture(scope="module")
def run(shaped, tmp_path_factory):
    """Three squeezes of growing strength, with a series and a checkpoint."""
    tmp = tmp_path_factory.mktemp("springback")
    out = springback(shaped["model"], shaped["x"], strengths=STRENGTHS, series=tmp / "sb.pvd",
                     checkpoint=tmp / "ck")
    return out, tmp


def _frames(path):
    """Positions and displacements of every frame of a PVD series, read by VTK."""
    reader = pv.get_reader(path)
    x, d = [], []
    for t in reader.time_values:
        reader.set_active_time_value(t)
        block = reader.read()[0]
        x.append(np.asarray(block.points))
        d.append(np.asarray(block.point_data["displacement"]))
    return np.array(x), np.array(d)


def test_fit_axis_recovers_a_cylinder():
    lat = springfem.lattices.equilateral(5, 6)
    x, R = goals.wrap_on_cylinder(lat.points, 1.5 * np.pi)
    x = x + np.array([0.0, 0.3, -0.7])
    point, radius = fit_axis(x)
    np.testing.assert_allclose(point[1:], [0.3, -0.7], atol=1e-12)
    assert radius == pytest.approx(R, rel=1e-12)


@pytest.mark.slow
def test_weak_squeezes_return_and_a_strong_one_does_not(shaped, run):
    out = run[0]
    weak, mid, strong = out["steps"]
    assert all(s["converged"] for s in out["steps"])
    assert 0 < weak["deformation"] < mid["deformation"] < strong["deformation"]
    assert weak["returned"] and weak["residual_strain"] < 1e-8
    assert not strong["returned"] and strong["residual_strain"] > 1e-3
    returned = [s["deformation"] for s in out["steps"] if s["returned"]]
    assert out["max_recovered"] == pytest.approx(max(returned))
    # The irreversible change is localised: far fewer hinges carry it than there are.
    n_hinges = len(shaped["lattice"].hinges())
    assert 1 <= out["ipr"] < n_hinges / 2
    assert len(out["moved_most"]) == 5


def test_bad_strengths_are_rejected():
    # refused before any relaxation: a flat sheet will do
    lat = springfem.lattices.puckered(4, 4)
    with pytest.raises(ValueError, match="increasing"):
        springback(springfem.Model(lat), lat.points, strengths=[1e-2, 1e-3])


@pytest.mark.slow
def test_series_holds_the_squeezed_and_released_state_of_every_step(shaped, run):
    out, tmp = run
    assert out["series"] == tmp / "sb.pvd"
    x, d = _frames(out["series"])
    assert len(x) == 2 * len(out["steps"]) == 2 * len(STRENGTHS)
    np.testing.assert_allclose(d, x - shaped["x"], atol=1e-12)  # displacement from the shape
    # The squeezed frames reach each step's deformation (mean radius about the fitted axis).
    point, _ = fit_axis(shaped["x"])
    r0 = np.linalg.norm(shaped["x"][:, 1:] - point[1:], axis=1).mean()
    radius = np.linalg.norm(x[0::2, :, 1:] - point[1:], axis=2).mean(axis=1)
    np.testing.assert_allclose(1 - radius / r0, [s["deformation"] for s in out["steps"]],
                               rtol=1e-9)
    # The released frames carry each step's residual strain; the first irreversible one is
    # the returned x_released.
    springs = shaped["lattice"].springs
    L0 = spring_lengths(springs, shaped["x"])
    strain = [np.sqrt(np.mean(((spring_lengths(springs, y) - L0) / L0) ** 2)) for y in x[1::2]]
    np.testing.assert_allclose(strain, [s["residual_strain"] for s in out["steps"]],
                               rtol=1e-6, atol=1e-12)
    first = next(k for k, s in enumerate(out["steps"]) if not s["returned"])
    np.testing.assert_allclose(x[2 * first + 1], out["x_released"], atol=1e-12)


@pytest.mark.slow
def test_a_resumed_run_writes_the_complete_series(shaped, run, method_calls):
    out, tmp = run
    whole, _ = _frames(out["series"])
    ck = Checkpoint(tmp / "ck")
    # The last step as a run killed in it (or one from before the squeezed state was kept)
    # left it: steps 0 and 1 come from the checkpoint, step 2 is redone.
    last = sorted(ck.path.glob("step-*.npz"))[-1]
    with np.load(last) as data:
        old = {k: data[k] for k in data if k != "x_squeezed"}
    np.savez(last, **old)
    calls = method_calls
    calls.clear()
    resumed = springback(shaped["model"], shaped["x"], strengths=STRENGTHS,
                         series=tmp / "again.pvd", checkpoint=ck)
    assert len(calls) == 2  # the squeeze and the release of step 2
    assert resumed["steps"] == out["steps"]
    again, _ = _frames(resumed["series"])
    assert again.shape == whole.shape
    np.testing.assert_allclose(again, whole, atol=1e-12)


@pytest.mark.slow
def test_contact_keeps_the_squeezed_cylinder_from_passing_through_itself(shaped):
    # The nearly closed 1.9 pi cylinder squeezed at 0.01 k: without contact its ends slide
    # through each other (triangles of the two ends intersect); with the default contact
    # they cannot. Both start from the same shaped sheet, which does not intersect itself.
    from springfem.analysis.intersection import self_intersects

    assert not self_intersects(shaped["x"], shaped["lattice"].triangles)
    free = springback(shaped["model"], shaped["x"], strengths=[1e-2], contact=False)
    held = springback(shaped["model"], shaped["x"], strengths=[1e-2])
    assert free["contact"] is None and held["contact"] == {"range": 0.9, "stiffness": 10.0}
    assert free["steps"][0]["self_intersecting_squeezed"] and free["self_intersecting"]
    assert not held["self_intersecting"]
    assert not held["steps"][0]["self_intersecting_released"]
    assert held["steps"][0]["converged"]


@pytest.mark.slow
def test_strains_are_those_of_the_springs(shaped, run):
    # max_strain: largest |L / L0 - 1| over springs in the squeezed state, recomputed from
    # the series frames; max_residual_strain bounds the rms residual strain from above.
    out, _ = run
    x, _ = _frames(out["series"])
    springs = shaped["lattice"].springs
    L0 = spring_lengths(springs, shaped["x"])
    for k, step in enumerate(out["steps"]):
        squeezed = np.abs(spring_lengths(springs, x[2 * k]) / L0 - 1).max()
        released = np.abs(spring_lengths(springs, x[2 * k + 1]) / L0 - 1).max()
        assert step["max_strain"] == pytest.approx(squeezed, rel=1e-6, abs=1e-12)
        assert step["max_residual_strain"] == pytest.approx(released, rel=1e-6, abs=1e-12)
        assert step["max_residual_strain"] >= step["residual_strain"]
