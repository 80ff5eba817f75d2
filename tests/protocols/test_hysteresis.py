"""The hysteresis protocol: no loop without memory, a loop with it."""

import io
import xml.etree.ElementTree as ET

import meshio
import numpy as np
import pytest

from springfem import lattices
from springfem.energy.constraints import Constraints
from springfem.energy.problem import Problem
from springfem.protocols.hysteresis import (
    corner_frame,
    corner_nodes,
    find_jumps,
    find_plateaus,
    hysteresis,
    loop_area,
    schedule,
)
from springfem.runs.progress import Progress
from springfem.solvers.starts import relaxed_flat


@pytest.fixture(scope="module")
def equilateral_run(tmp_path_factory):
    """5 x 5 equilateral sheet with paper bending: its flat ground state is unique."""
    lat, model, flat = relaxed_flat(lattices.equilateral(5, 5), bending="paper", noise=0.0)
    path = tmp_path_factory.mktemp("hyst") / "loop.pvd"
    out = hysteresis(model, flat.x, amplitude=1.0, step=0.5, cycles=1, series=path)
    return {**out, "_model": model}


@pytest.fixture(scope="module")
def random_run():
    """5 x 5 random sheet with edge springs, relaxed from flat plus noise (buckled).

    Memory is a property of a realisation: this one (seed 1) has it, seed 0 has a single
    minimum within the loop's range.
    """
    lat, model, flat = relaxed_flat(lattices.random(5, 5, seed=1), bending="paper",
                                    edge_springs=0.1, noise=1e-3, seed=0)
    return hysteresis(model, flat.x, amplitude=1.0, step=0.5, cycles=2)


def test_schedule_is_a_triangle_wave():
    z = schedule(3.0, 0.25, 2)
    assert len(z) == 4 * 12 * 2 + 1
    assert z[0] == 0 and z[-1] == 0 and z.max() == 3.0 and z.min() == -3.0
    np.testing.assert_allclose(np.abs(np.diff(z)), 0.25)
    assert np.argmax(z) == 12 and np.argmin(z) == 36


def test_loop_area_and_jumps_on_known_curves():
    t = np.linspace(0, 2 * np.pi, 401)[:-1]
    assert loop_area(2 * np.cos(t), np.sin(t)) == pytest.approx(2 * np.pi, rel=1e-3)
    assert loop_area(t, 3 * t) == pytest.approx(0.0, abs=1e-12)  # a line encloses nothing
    z = np.r_[np.linspace(0, 0.1, 6), np.linspace(0.5, 0.6, 6)]
    assert find_jumps(z).tolist() == [6]
    assert find_jumps(np.zeros(10) + 1e-12 * np.arange(10)).size == 0
    assert find_plateaus(np.r_[np.zeros(4), np.ones(2), 2 * np.ones(3)]) == [(0, 4), (6, 9)]


def test_corner_frame_is_rigid_and_puts_corners_in_place():
    lat = lattices.random(4, 5, seed=3)
    rng = np.random.default_rng(1)
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    x = lat.points @ q.T + [1.0, -2.0, 0.5] + 0.05 * rng.standard_normal((lat.n_nodes, 3))
    c = corner_nodes(lat)
    assert c == (0, 4, 15)
    y = corner_frame(x, c)
    d = lambda p: np.linalg.norm(p[:, None] - p[None], axis=2)  # noqa: E731
    np.testing.assert_allclose(d(y), d(x), atol=1e-12)
    np.testing.assert_allclose(y[c[0]], 0, atol=1e-14)
    np.testing.assert_allclose(y[c[1], 1:], 0, atol=1e-14)
    assert abs(y[c[2], 2]) < 1e-14 and y[c[1], 0] > 0 and y[c[2], 1] > 0
    assert np.linalg.det(np.linalg.lstsq(x - x.mean(0), y - y.mean(0), rcond=None)[0]) > 0


def _stopping_slack(model, r, gtol=1e-10):
    """How far from the flat state a release may stop: |dx| <= |g|_2 / lambda_min <=
    sqrt(n) gtol / lambda_min, lambda_min the lowest eigenvalue of the corner-held Hessian."""
    c0, c1, c2 = r["corners"]
    prob = Problem(model, r["x_start"], Constraints([c0], {c1: [1.0, 0, 0]}, {c2: [0, 0, 1.0]}))
    lam = np.linalg.eigvalsh(prob.evaluate(np.zeros(prob.n))[2].toarray())[0]
    assert lam > 0
    return np.sqrt(prob.n) * gtol / lam


@pytest.mark.slow
def test_equilateral_sheet_has_no_hysteresis(equilateral_run):
    r = equilateral_run
    assert r["converged"]
    assert len(r["z_mid"]) == 9 and np.ptp(r["z_mid"]) == pytest.approx(2.0)
    # the held states do leave the plane: the test probes a real deformation ...
    assert np.max(np.abs(r["z_held"])) > 0.2
    # ... and every release falls back to the flat state, to within what the stopping test
    # allows along the softest mode
    np.testing.assert_allclose(r["z_avg"], 0.0, atol=_stopping_slack(r["_model"], r))
    assert r["loop_area"] < 1e-3 * 1.0**2
    assert r["n_jumps"] == 0


def test_bad_options_are_rejected():
    lat, model, flat = relaxed_flat(lattices.equilateral(3, 3), noise=0.0)
    for kw in ({"hold": "force"}, {"carry": "both"}, {"mid": 0}, {"step": 0.0}, {"cycles": 0}):
        with pytest.raises(ValueError):
            hysteresis(model, flat.x, **kw)


def _assert_constraints_hold(r):
    c0, c1, c2 = r["corners"]
    x0 = r["x_start"]
    for states in (r["x_held"], r["x_released"]):
        np.testing.assert_array_equal(states[:, c0], np.broadcast_to(x0[c0], states[:, c0].shape))
        np.testing.assert_array_equal(states[:, c1, 1:], np.broadcast_to(x0[c1, 1:],
                                                                         states[:, c1, 1:].shape))
        np.testing.assert_array_equal(states[:, c2, 2], x0[c2, 2])
    np.testing.assert_array_equal(r["x_held"][:, r["mid"], 2], r["z_mid"])
    # and the frame is the corner frame: c0 at the origin, c1 on x, c2 in z = 0
    assert np.abs(x0[c0]).max() < 1e-14 and np.abs(x0[c1, 1:]).max() < 1e-14
    assert abs(x0[c2, 2]) < 1e-14


@pytest.mark.slow
def test_corner_constraints_hold_exactly(equilateral_run, random_run):
    _assert_constraints_hold(equilateral_run)
    _assert_constraints_hold(random_run)


@pytest.mark.slow
def test_series_has_one_frame_per_step(equilateral_run):
    r = equilateral_run
    root = ET.parse(r["series"]).getroot()
    files = [d.get("file") for d in root.iter("DataSet") if d.get("part") == "0"]
    assert len(files) == len(r["z_mid"])  # part 0 the surface, part 1 the springs
    last = meshio.read(r["series"].parent / files[-1])
    np.testing.assert_allclose(last.points, r["x_released"][-1])


@pytest.mark.slow
def test_random_sheet_with_edge_springs_remembers(random_run):
    r = random_run
    assert r["converged"]
    z_mid, z_avg = r["z_mid"], r["z_avg"]
    # at some imposed height the released sheet sits elsewhere on another pass
    spread = max(np.ptp(z_avg[np.isclose(z_mid, v)]) for v in np.unique(z_mid))
    assert spread > 0.05
    assert r["n_jumps"] >= 1
    assert r["loop_area"] > 0.01  # the equilateral sheet's is < 1e-3
    # released states are a few discrete minima: plateaus between the jumps
    assert r["n_plateaus"] >= 2



@pytest.mark.slow
def test_height_hold_and_released_carry_with_progress():
    lat, model, flat = relaxed_flat(lattices.equilateral(4, 4), bending="paper", noise=0.0)
    with Progress(stream=io.StringIO()) as progress:
        r = hysteresis(model, flat.x, amplitude=0.5, step=0.5, cycles=1, hold="height",
                       carry="released", callback=progress)
    assert progress.calls == r["nit"] > 0 and progress.stage > 1
    np.testing.assert_array_equal(r["x_held"][:, r["mid"], 2], r["z_mid"])
    np.testing.assert_allclose(r["z_avg"], 0.0, atol=_stopping_slack(model, r))
    _assert_constraints_hold(r)
