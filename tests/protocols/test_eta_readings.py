"""The four readings of the cylinder's eta: nearest or corresponding distance, least-squares or
sum fit; closed forms, orderings between them, and the scene keys."""

import numpy as np
import pytest

from springfem import lattices
from springfem.protocols import eta as eta_mod
from springfem.protocols import shape as shape_mod
from springfem.protocols.eta import ETA_DISTANCES, ETA_FITS, align_to_arc
from springfem.protocols.goals import goal_profile
from springfem.scene import SceneError, load_scene, run_scene

READINGS = [(d, f) for d in ETA_DISTANCES for f in ETA_FITS]


def rotate(p, theta):
    c, s = np.cos(theta), np.sin(theta)
    return p @ np.array([[c, -s], [s, c]]).T


def noisy_profile(seed, n=9, R=1.7, angle=1.5 * np.pi):
    """Goal points, perturbed, rotated and shifted: a profile that does not fit exactly."""
    rng = np.random.default_rng(seed)
    p = goal_profile(n, R, angle) + 0.15 * R * rng.standard_normal((n, 2))
    return rotate(p, rng.uniform(-1, 1)) + rng.uniform(-1, 1, 2)


@pytest.mark.parametrize("distance, fit", READINGS)
def test_a_rigidly_moved_copy_of_the_goal_has_zero_distance(distance, fit):
    for n, R, angle in ((7, 1.3, 1.5 * np.pi), (12, 0.8, np.pi), (5, 2.0, 0.5 * np.pi)):
        p = rotate(goal_profile(n, R, angle), 2.1) + [0.4, -3.0]
        moved, Z = align_to_arc(p, R, angle, distance=distance, fit=fit)
        assert np.max(Z) < 1e-8 * R
        np.testing.assert_allclose(moved, goal_profile(n, R, angle), atol=1e-7 * R)


@pytest.mark.parametrize("distance, fit", READINGS)
def test_a_concentric_polygon_is_delta_away_in_every_reading(distance, fit):
    # Goal: the full circle of radius R, corresponding points the regular n-gon g_i = R u_i;
    # profile p_i = (R + delta) u_i, rotated and shifted. Lower bounds, each reached by the
    # identity alignment: for any rotation Q and translation t,
    # sum |p_i - Q g_i - t| >= sum u_i . (p_i - Q g_i - t) >= n (R + delta) - n R = n delta
    # (u . Q u <= 1, sum u_i = 0), and sum | |p_i - c| - R | >= sum |p_i - c| - n R >= n delta;
    # the least-squares sums are >= (sum Z)^2 / n = n delta^2. So every Z_i = delta.
    n, R, delta = 8, 1.5, 0.2
    u = np.stack([np.sin(2 * np.pi * np.arange(n) / n), -np.cos(2 * np.pi * np.arange(n) / n)],
                 axis=1)
    p = rotate((R + delta) * u, -0.7) + [2.0, 1.0]
    _, Z = align_to_arc(p, R, 2 * np.pi, distance=distance, fit=fit, goal=R * u)
    np.testing.assert_allclose(Z, delta, atol=1e-7)


def test_a_compressed_arc_nearest_zero_corresponding_analytic():
    # The profile lies on the goal arc at angles c phi_i (c < 1): every point is on the arc,
    # so the nearest readings are 0. With correspondence, the configuration is mirror
    # symmetric about the z axis, so the least-squares (Kabsch) rotation is 0 and the optimal
    # translation the mean offset: sum Z^2 = sum |d_i - mean d|^2, d_i = g_i - p_i.
    n, R, angle, c = 9, 1.2, 1.5 * np.pi, 0.8
    phi = np.linspace(-angle / 2, angle / 2, n)
    p = R * np.stack([np.sin(c * phi), -np.cos(c * phi)], axis=1)
    for fit in ETA_FITS:
        assert np.max(align_to_arc(p, R, angle, distance="nearest", fit=fit)[1]) < 1e-8
    d = goal_profile(n, R, angle) - p
    expect = np.sum((d - d.mean(axis=0)) ** 2)
    _, Z = align_to_arc(rotate(p, 0.9) + [1.0, 2.0], R, angle, distance="corresponding")
    assert np.sum(Z**2) == pytest.approx(expect, rel=1e-9)
    _, Zs = align_to_arc(p, R, angle, distance="corresponding", fit="sum")
    assert np.sum(Zs) <= np.sum(np.sqrt(np.sum((d - d.mean(axis=0)) ** 2, axis=1))) + 1e-12


@pytest.mark.parametrize("seed", range(6))
def test_orderings_between_the_readings(seed):
    R, angle = 1.7, 1.5 * np.pi
    p = noisy_profile(seed, R=R, angle=angle)
    Z = {(d, f): align_to_arc(p, R, angle, distance=d, fit=f)[1] for d, f in READINGS}
    for d in ETA_DISTANCES:
        # each fit is optimal for its own objective
        assert np.sum(Z[d, "sum"]) <= np.sum(Z[d, "least-squares"]) + 1e-12
        assert np.sum(Z[d, "least-squares"] ** 2) <= np.sum(Z[d, "sum"] ** 2) + 1e-12
    # for any alignment the corresponding point is no nearer than the nearest point, so the
    # minimum over alignments is no smaller either
    assert np.sum(Z["corresponding", "least-squares"] ** 2) >= np.sum(
        Z["nearest", "least-squares"] ** 2) - 1e-12
    assert np.sum(Z["corresponding", "sum"]) >= np.sum(Z["nearest", "sum"]) - 1e-12
    # the sum fit is a real minimum: no small rigid move lowers sum Z
    moved, Zs = align_to_arc(p, R, angle, distance="corresponding", fit="sum")
    goal = goal_profile(len(p), R, angle)
    rng = np.random.default_rng(seed)
    for _ in range(50):
        q = 1e-4 * rng.standard_normal(3)
        trial = rotate(moved - moved.mean(axis=0), q[0]) + moved.mean(axis=0) + q[1:]
        assert np.sum(np.linalg.norm(trial - goal, axis=1)) >= np.sum(Zs) - 1e-12


def test_sum_fit_is_deterministic():
    p = noisy_profile(3)
    a = align_to_arc(p, 1.7, 1.5 * np.pi, distance="nearest", fit="sum")
    b = align_to_arc(p, 1.7, 1.5 * np.pi, distance="nearest", fit="sum")
    np.testing.assert_array_equal(a[0], b[0])


def test_rows_are_wrapped_onto_their_corresponding_goal_points():
    # the correspondence of the "corresponding" reading is where the wrap put each row
    lat = lattices.random(7, 7, seed=2)
    x_flat = lat.points + [0.0, 0.0, 0.01]
    x, R = shape_mod.wrapped_start(lat, x_flat, 1.5 * np.pi)
    rows = lat.point_data["row"]
    np.testing.assert_allclose(eta_mod.row_profile(x, rows), goal_profile(7, R, 1.5 * np.pi),
                               atol=1e-12)
    out = eta_mod.eta(x, x_flat, rows, R, 1.5 * np.pi, distance="corresponding", fit="sum")
    assert out["eta"] < 1e-12 and (out["distance"], out["fit"]) == ("corresponding", "sum")
    with pytest.raises(ValueError, match="distance"):
        eta_mod.eta(x, x_flat, rows, R, 1.0, distance="closest")
    with pytest.raises(ValueError, match="fit"):
        align_to_arc(x[:3, 1:], R, 1.0, fit="l1")


SHAPE = {"lattice": {"type": "random", "rows": 4, "cols": 4, "seed": 1},
         "energy": {"edge_springs": 0.1}}


@pytest.mark.slow
def test_scene_keys_reach_the_eta_computation(monkeypatch):
    seen = []
    real = eta_mod.eta
    monkeypatch.setattr(eta_mod, "eta", lambda *a, **kw: seen.append(kw) or real(*a, **kw))
    results = {}
    for d, f in (("nearest", "least-squares"), ("corresponding", "sum")):
        scene = {**SHAPE, "protocol": {"type": "shape", "eta": d, "fit": f}}
        results[d, f] = run_scene(scene)
        assert seen[-1] == {"distance": d, "fit": f}
        assert (results[d, f]["eta_distance"], results[d, f]["eta_fit"]) == (d, f)
    assert load_scene({**SHAPE, "protocol": {"type": "shape"}})["protocol"]["eta"] == "nearest"
    assert results["nearest", "least-squares"]["eta"] != results["corresponding", "sum"]["eta"]


@pytest.mark.parametrize("protocol, message", [
    ({"type": "shape", "eta": "closest"}, "[protocol] eta: expected one of 'nearest', "),
    ({"type": "shape", "fit": "l1"}, "[protocol] fit: expected one of "),
    ({"type": "shape", "surface": "sphere", "curvature": 0.1, "eta": "corresponding"},
     "[protocol] eta: 'corresponding' is implemented for the cylinder only"),
    ({"type": "shape", "surface": "saddle", "curvature": 0.1, "fit": "sum"},
     "[protocol] fit: 'sum' is implemented for the cylinder only"),
    ({"type": "relax", "eta": "nearest"}, "[protocol] eta: applies only to protocol type"),
])
def test_eta_scene_errors(protocol, message):
    with pytest.raises(SceneError) as err:
        load_scene({**SHAPE, "protocol": protocol})
    assert str(err.value).startswith(message), str(err.value)


def test_shape_refuses_other_readings_off_the_cylinder():
    with pytest.raises(shape_mod.GoalError, match="cylinder only"):
        shape_mod.shape(lattices.puckered(4, 4), surface="sphere", curvature=0.1,
                        eta_fit="sum")


@pytest.mark.slow
def test_eta_size_task_reports_the_four_readings():
    from springfem.reproduce.shaping import ETA_READINGS, shape_task

    row = shape_task({"sheet": "random", "n": 4, "seed": 0, "readings": True})
    assert set(ETA_READINGS) <= set(row)
    assert set(ETA_READINGS.values()) == set(READINGS)
    assert row["eta_nearest_lsq"] == pytest.approx(row["eta"], rel=1e-12)  # the headline
    assert all(np.isfinite(row[k]) and row[k] >= 0 for k in ETA_READINGS)
    assert "eta_nearest_sum" not in shape_task({"sheet": "random", "n": 4, "seed": 0})
