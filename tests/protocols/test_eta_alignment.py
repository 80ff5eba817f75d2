"""eta's alignments: free of the length unit, and global (no start finds a better fit)."""

import numpy as np
import pytest
from scipy.optimize import least_squares

from springfem import lattices
from springfem.analysis.geometry import align
from springfem.protocols import eta as eta_mod
from springfem.protocols.eta import align_to_arc, row_profile
from springfem.protocols.goals import goal_profile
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


# -- the alignment to the arc is global ----------------------------------------------------


def brute_force_cost(p, R, angle, n_angles=72, shifts=((0.0, 0.0),)):
    """Lowest ``sum Z_i^2`` of least squares started from ``n_angles`` rotations of the
    profile about its centroid (placed on the arc's centroid, then shifted by each of
    ``shifts`` times R), none of them the package's own starts: scipy's trust-region least
    squares (default tolerances: a less converged fit only costs more) on the package's
    signed distance."""
    arc = goal_profile(len(p), R, angle)
    s = align(p, arc)
    c = s.mean(axis=0)
    best = np.inf
    for theta in (np.arange(n_angles) + 0.5) * 2 * np.pi / n_angles:
        def move(q, theta=theta):
            t = theta + q[0]
            rot = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
            return (s - c) @ rot.T + c + R * q[1:]

        for shift in shifts:
            q = least_squares(lambda q, move=move: eta_mod._arc_residual(move(q), R, angle),
                              np.r_[0.0, shift]).x
            best = min(best, float(np.sum(eta_mod.arc_distance(move(q), R, angle) ** 2)))
    return best


@pytest.fixture(scope="module")
def cylinder_states():
    """Shaped and flat row profiles of small sheets shaped onto cylinders, with their goals."""
    sheets = [(lattices.puckered(5, 5), 1.5 * np.pi), (lattices.random(5, 5, seed=1), np.pi),
              (lattices.puckered(6, 6), 1.9 * np.pi)]
    out = []
    for lat, angle in sheets:
        r = shape(lat, angle=angle, edge_springs=0.1, method="newton")
        rows = np.asarray(r["lattice"].point_data["row"])
        out += [(row_profile(x, rows), r["R"], angle) for x in (r["x"], r["x_flat"])]
    return out


def over_curled(n, angle, c, seed):
    """Row profile of a sheet curled c times tighter than the unit goal arc, with noise."""
    s = np.linspace(-angle / 2, angle / 2, n)
    noise = 0.02 * np.random.default_rng(seed).standard_normal((n, 2))
    return np.column_stack([np.sin(c * s), -np.cos(c * s)]) / c + noise


# the Kabsch starts alone stop in a local optimum on each of these (by up to 30 %)
OVER_CURLED = [(5, 1.5 * np.pi, 1.8), (7, 1.9 * np.pi, 1.8), (7, np.pi, 2.5)]


@pytest.mark.slow
def test_no_start_finds_a_better_alignment_than_align_to_arc(cylinder_states):
    cases = cylinder_states + [(over_curled(n, angle, c, k), 1.0, angle)
                               for k, (n, angle, c) in enumerate(OVER_CURLED)]
    for k, (p, R, angle) in enumerate(cases):
        _, Z = align_to_arc(p, R, angle)
        assert np.sum(Z**2) <= brute_force_cost(p, R, angle) * (1 + 1e-9), k


def test_a_profile_centred_on_a_full_circle_leaves_that_stationary_point():
    # curled beyond a full turn, centred on the goal's circle: every turn about the centre
    # is stationary there, a shift is not
    p, angle = over_curled(9, 2 * np.pi, 1.8, 0), 2 * np.pi
    _, Z = align_to_arc(p, 1.0, angle)
    shifts = [(dy, dz) for dy in (-0.6, 0.0, 0.6) for dz in (-0.6, 0.0, 0.6)]
    assert np.sum(Z**2) <= brute_force_cost(p, 1.0, angle, 8, shifts) * (1 + 1e-9)
