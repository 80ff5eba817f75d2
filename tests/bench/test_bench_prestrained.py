"""The prestrained cases of ``springfem bench prestrained``: the meshes and metrics they claim."""

import numpy as np
import pytest

from springfem.bench import prestrained as bench

pytest.importorskip("pyvista")


def _ratio(model):
    lat = model.lattice
    x = lat.points
    return lat.rest_length / np.linalg.norm(x[lat.springs[:, 1]] - x[lat.springs[:, 0]], axis=1)


@pytest.mark.parametrize("kind", ["plane", "disc", "cap"])
def test_rest_lengths_grow_towards_the_rim_as_stated(kind):
    model, x0 = bench.prestrained(kind, 6)
    lat = model.lattice
    mid = 0.5 * (lat.points[lat.springs[:, 0]] + lat.points[lat.springs[:, 1]])
    r = np.hypot(mid[:, 0], mid[:, 1]) / 5
    np.testing.assert_allclose(_ratio(model), 1 + bench.GROWTH * r ** 2, rtol=1e-6)
    assert np.all(np.abs(x0 - lat.points) < 0.1)  # a flat start with 1e-2 noise


def test_the_meshes_are_the_ones_named():
    plane = bench.prestrained("plane", 6)[0].lattice
    assert plane.n_nodes == 7 * 7 and np.ptp(plane.points[:, 0]) == pytest.approx(10)
    disc = bench.prestrained("disc", 6)[0].lattice
    assert disc.n_nodes == 6 * 54 + 1  # rings of 9 R nodes around one merged centre
    np.testing.assert_allclose(np.max(np.hypot(*disc.points[:, :2].T)), 5, rtol=1e-6)
    cap = bench.prestrained("cap", 6)[0].lattice
    # on the sphere of radius 8, over a base of radius 5
    np.testing.assert_allclose(np.linalg.norm(cap.points, axis=1), 8, rtol=1e-6)
    np.testing.assert_allclose(np.max(np.hypot(*cap.points[:, :2].T)), 5, rtol=1e-5)


def test_the_table_says_which_runs_did_not_converge():
    rec = {"case": "plane-35", "nodes": 1296, "run": "newton", "nit": 5000, "levels": [],
           "nfactor": 9, "cpu_s": 1.0, "energy": 0.1, "last_grad": [1e-3] * 4,
           "converged": False, "minimum": True}
    assert "not converged" in bench.table([rec]).splitlines()[-1]
    assert bench.table([{**rec, "converged": True}]).splitlines()[-1].endswith("| yes |")
