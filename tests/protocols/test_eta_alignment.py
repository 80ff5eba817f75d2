"""eta's alignments: free of the length unit, and global (no start finds a better fit)."""

import numpy as np
import pytest

from springfem import lattices
from springfem.protocols.shape import goal_eta, shape

GOALS = {"cylinder": {"angle": 1.5 * np.pi}, "sphere": {"surface": "sphere", "curvature": 0.25},
         "saddle": {"surface": "saddle", "curvature": 0.1}}


@pytest.fixture(scope="module")
def shaped_5x5():
    """One shaped puckered 5 x 5 sheet per goal surface (a = 1), by Newton (fast)."""
    return {name: shape(lattices.puckered(5, 5), edge_springs=0.1, method="newton", **goal)
            for name, goal in GOALS.items()}


def scaled_goal(goal, a):
    """The goal of :func:`goal_start` for the sheet scaled by ``a``."""
    out = dict(goal)
    if out.get("R") is not None:
        out["R"] = a * out["R"]
    out["curvature"] = out["curvature"] / a
    if "half_widths" in out:
        out["half_widths"] = a * np.asarray(out["half_widths"])
    return out


@pytest.mark.parametrize("surface", GOALS)
@pytest.mark.parametrize("a", [1e-9, 1e6])
def test_eta_does_not_depend_on_the_length_unit(shaped_5x5, surface, a):
    r = shaped_5x5[surface]
    rows = np.asarray(r["lattice"].point_data["row"])
    scaled = goal_eta(a * r["x"], a * r["x_flat"], rows, scaled_goal(r["goal"], a),
                      a * r["x_start"])
    assert scaled["eta"] == pytest.approx(r["eta"], rel=1e-9)
    np.testing.assert_allclose(scaled["Z"], a * r["Z"], rtol=1e-6, atol=1e-9 * a)
