"""Pseudo-arc-length continuation: the von Mises truss snap-through in closed form."""

import io

import numpy as np
import pytest

import springfem
from springfem.lattices import Lattice
from springfem.protocols.continuation import continuation
from springfem.runs.progress import Progress
from springfem.scene import SceneError, load_scene, run_scene

pv = pytest.importorskip("pyvista")

L, h, k = 1.0, 0.5, 1.0


def _truss():
    """Two bars from supports at (-L, 0, 0) and (L, 0, 0) to an apex at (0, 0, h)."""
    points = np.array([[-L, 0.0, 0.0], [L, 0.0, 0.0], [0.0, 0.0, h]])
    springs = np.array([[0, 2], [1, 2]])
    l0 = np.hypot(L, h)
    lat = Lattice(points, np.array([[0, 1, 2]]), springs, np.full(2, l0), np.full(2, k))
    c = springfem.Constraints(fixed=[0, 1], lines={2: [0.0, 0.0, 1.0]})
    return lat, c, l0


def _closed_form(z, l0):
    """Downward load that holds the apex at height z: P = 2 k z (l0 / l - 1)."""
    return 2 * k * z * (l0 / np.hypot(L, z) - 1)


def test_von_mises_truss_path_and_limit_load():
    lat, c, l0 = _truss()
    model = springfem.Model(lat)
    out = continuation(model, lat.points, [2], [0.0, 0.0, -1.0], constraints=c, ds=0.02,
                       steps=400, max_displacement=2 * h + 0.05)
    assert out["converged"]
    z = out["x"][:, 2, 2]
    assert z[-1] < -h  # snapped through to the inverted side, past the limit points
    np.testing.assert_allclose(out["load"], _closed_form(z, l0), atol=1e-9)
    l_star = (l0 * L**2) ** (1 / 3)
    z_star = np.sqrt(l_star**2 - L**2)
    p_max = 2 * k * z_star * (l0 / l_star - 1)
    limits = out["limit_loads"]
    assert len(limits) == 2  # the maximum (snap-through) and the minimum on the way back
    assert limits.max() == pytest.approx(p_max, rel=2e-4)
    assert limits.min() == pytest.approx(-p_max, rel=2e-4)
    # The stiffness along the path vanishes at the limit points and is negative between.
    lo = out["lowest_eigenvalue"]
    i, j = out["limit_points"]
    assert np.all(lo[i + 1:j - 1] < 0) and lo[0] > 0 and lo[-1] > 0


def test_rejects_a_start_that_is_not_an_equilibrium():
    lat, c, _ = _truss()
    x = lat.points.copy()
    x[2, 2] += 0.1
    with pytest.raises(ValueError, match="not an equilibrium"):
        continuation(springfem.Model(lat), x, [2], [0, 0, -1], constraints=c)


def _read_series(path):
    """(points, displacement, applied_force) of every frame of a PVD series, read by VTK."""
    reader = pv.get_reader(path)
    frames = []
    for t in reader.time_values:
        reader.set_active_time_value(t)
        block = reader.read()[0]
        frames.append([np.asarray(block.points)] + [np.asarray(block.point_data[name])
                                                    for name in ("displacement",
                                                                 "applied_force")])
    return [np.array(a) for a in zip(*frames)]


def test_series_has_every_path_point_and_a_resumed_run_writes_it_whole(tmp_path):
    lat, c, _ = _truss()
    args = (springfem.Model(lat), lat.points, [2], [0.0, 0.0, -1.0])
    kw = dict(constraints=c, ds=0.05)
    whole = continuation(*args, steps=40, series=tmp_path / "whole.pvd", **kw)
    assert whole["series"] == tmp_path / "whole.pvd"
    x, d, f = _read_series(whole["series"])
    assert len(x) == len(whole["load"]) == 41  # the start and one point per step
    np.testing.assert_allclose(x, whole["x"], atol=1e-12)
    np.testing.assert_allclose(d[:, 2], whole["displacement"][:, 0], atol=1e-12)
    np.testing.assert_allclose(f[:, 2, 2], -whole["load"], atol=1e-12)
    assert np.all(f[:, :2] == 0)  # only the apex is loaded
    # Killed after 10 steps, then run to 40: the series still holds the whole path.
    ck = tmp_path / "ck"
    continuation(*args, steps=10, checkpoint=ck, **kw)
    longer = continuation(*args, steps=40, checkpoint=ck, series=tmp_path / "longer.pvd", **kw)
    assert len(list(tmp_path.glob("longer_*[0-9].vtu"))) == 41  # and as many springs files
    # the PVD time of each frame is its arc length along the path
    np.testing.assert_allclose(pv.get_reader(longer["series"]).time_values,
                               longer["arc_length"], rtol=1e-12)
    np.testing.assert_allclose(_read_series(longer["series"])[0], x, atol=1e-12)


def test_progress_shows_step_and_load_and_a_callback_can_stop_the_path():
    lat, c, _ = _truss()
    args = (springfem.Model(lat), lat.points, [2], [0.0, 0.0, -1.0])
    log = io.StringIO()
    with Progress(stream=log, every=4) as progress:
        out = continuation(*args, constraints=c, ds=0.05, steps=12, callback=progress)
    assert progress.calls == 12
    assert f"step: step 12  load = {out['load'][-1]:.6g}" in log.getvalue()
    stopped = continuation(*args, constraints=c, ds=0.05, steps=12,
                           callback=lambda step: step.nit == 5)
    np.testing.assert_array_equal(stopped["load"], out["load"][:6])


def test_continuation_scene_writes_its_path_as_a_series(tmp_path):
    scene = {"lattice": {"type": "equilateral", "rows": 4, "cols": 4},
             "energy": {"bending": "paper"},
             "constraints": {"fixed": [0, 1, 2, 3]},
             "protocol": {"type": "continuation", "nodes": [14], "ds": 0.05, "steps": 6},
             "output": {"pvd": "path.pvd"}}
    result = run_scene(scene, out_dir=tmp_path)
    assert result["series"] == str(tmp_path / "path.pvd")
    x, d, f = _read_series(tmp_path / "path.pvd")
    assert len(x) == len(result["load"]) == 7
    np.testing.assert_allclose(d[:, 14], np.asarray(result["displacement"])[:, 0], atol=1e-12)
    np.testing.assert_allclose(f[:, 14, 2], -np.asarray(result["load"]), atol=1e-12)  # -z
    assert abs(result["load"][-1]) > 0
    with pytest.raises(SceneError, match=r"\[output\] pvd"):
        load_scene({"protocol": {"type": "shape"}, "output": {"pvd": "s.pvd"}})
