"""The table of methods: one entry adds a minimiser everywhere; defaults, checks and the
callback rule are the same for every method."""

import inspect
from pathlib import Path

import numpy as np
import pytest

import springfem
from springfem import lattices
from springfem.errors import InputError
from springfem.protocols.base import relax_options
from springfem.scene import SceneError, load_scene, run_scene
from springfem.scene.reference import solver_table
from springfem.solvers.baselines import fire, lbfgs
from springfem.solvers.flow import flow
from springfem.solvers.methods import METHODS, Method, Option, positive, register, unregister
from springfem.solvers.newton import newton
from springfem.solvers.plbfgs import plbfgs
from springfem.solvers.record import Recorder, maxnorm
from springfem.solvers.starts import flat_start

DOCS = Path(__file__).resolve().parents[2] / "docs"


def descent(problem, u0, *, gtol_abs, maxiter, callback, backend, step):
    """Steepest descent with a fixed step (units of 1/k): the toy minimiser."""
    rec = Recorder(problem, "descent", "none", gtol_abs, callback)
    u = u0.copy()
    E, g, _ = problem.evaluate(u, 1)
    gn, nit, status = maxnorm(g), 0, None
    rec.start(E, gn)
    while status is None:
        if gn <= gtol_abs:
            status = 0
        elif nit >= maxiter:
            status = 1
        else:
            u = u - step * g
            E, g, _ = problem.evaluate(u, 1)
            gn, nit = maxnorm(g), nit + 1
            rec.row(E, gn)
            if rec.stop_requested(u, E, gn, nit):
                status = 3
    return rec.result(u, E, gn, nit, status)


@pytest.fixture
def toy():
    register(Method("descent", descent, 5000, "steepest descent with a fixed step",
                    options=(Option("step", positive, 0.05, "step length (units of 1/k)"),)))
    yield METHODS["descent"]
    unregister("descent")


def _sheet(in_plane=False):
    lat = lattices.equilateral(4, 4)
    if in_plane:  # no zero-stiffness directions: steepest descent converges geometrically
        x0 = lat.points.copy()
        x0[:, :2] += 1e-2 * np.random.default_rng(3).standard_normal((lat.n_nodes, 2))
        return springfem.Model(lat), x0
    return springfem.Model(lat), flat_start(lat, noise=1e-2, seed=3)


def test_one_registry_entry_adds_a_minimiser_to_relax_scenes_and_the_reference(toy):
    model, x0 = _sheet(in_plane=True)
    res = springfem.relax(model, x0, "descent", gtol=1e-8, step=0.2)
    reference = springfem.relax(model, x0, "newton", gtol=1e-8)
    assert res.converged and res.method == "descent" and res.nit > 10
    assert len(res.history) == res.nit + 1
    assert abs(res.energy - reference.energy) < 1e-12  # both at the unstrained sheet
    scene = load_scene({"lattice": {"type": "equilateral", "rows": 4, "cols": 4},
                        "solver": {"method": "descent", "step": 0.1, "gtol": 1e-8}})
    assert scene["solver"]["step"] == 0.1 and "backend" not in scene["solver"]
    assert relax_options(scene)["step"] == 0.1
    assert run_scene(scene)["converged"]
    with pytest.raises(SceneError) as info:
        load_scene({"solver": {"method": "descent", "step": -1}})
    assert info.value.key == "[solver] step"
    with pytest.raises(SceneError, match="applies only to method 'descent'"):
        load_scene({"solver": {"step": 0.1}})
    assert "| `step` | number > 0 | `0.05` | `descent` only: step length" in solver_table()


def test_the_reference_table_in_the_docs_is_current():
    assert solver_table() in DOCS.joinpath("scenes.md").read_text()


FUNCTIONS = {"newton": newton, "flow": flow, "lbfgs": lbfgs, "fire": fire, "plbfgs": plbfgs}


@pytest.mark.parametrize("name", FUNCTIONS)
def test_table_defaults_are_those_of_the_functions(name):
    # a method called directly and through relax behaves the same
    params = inspect.signature(FUNCTIONS[name]).parameters
    checked = 0
    for option in METHODS[name].options:
        if option.default is not None and option.name in params:
            assert params[option.name].default == option.default, option.name
            checked += 1
    assert checked == sum(o.default is not None for o in METHODS[name].options)


@pytest.mark.parametrize("name", list(FUNCTIONS))
@pytest.mark.parametrize("stop", ["truthy", "raise"])
def test_every_method_stops_on_the_same_callback_rule(name, stop):
    model, x0 = _sheet()
    seen = []

    def callback(r):
        seen.append((r.nit, r.status, r.method))
        if stop == "raise":
            raise StopIteration
        return 1  # true, but not True

    res = springfem.relax(model, x0, name, callback=callback)
    assert (res.status, res.converged, res.nit) == (3, False, 1)
    assert seen == [(1, None, name)]
    assert res.message == "stopped by callback"


@pytest.mark.parametrize("name", list(FUNCTIONS))
def test_every_result_has_the_same_fields(name):
    model, x0 = _sheet()
    res = springfem.relax(model, x0, name, gtol=1e-8)
    fields = {"x", "u", "energy", "grad_norm", "nit", "nfactor", "nsolve", "converged",
              "status", "message", "success", "method", "backend", "history"}
    assert fields <= set(res)
    assert res.converged and res.success and res.status == 0
    assert res.grad_norm == pytest.approx(np.max(np.abs(res.history["grad_norm"][-1])))
    assert (res.nfactor > 0) == bool(METHODS[name].backends)


def test_options_are_checked_by_the_table():
    model, x0 = _sheet()
    with pytest.raises(TypeError, match=r"unknown options for fire: \['radius'\]"):
        springfem.relax(model, x0, "fire", radius=1.0)
    with pytest.raises(InputError, match="maxcor: expected an integer >= 1, got 0"):
        springfem.relax(model, x0, "plbfgs", maxcor=0)
    with pytest.raises(ValueError, match="uses no linear-algebra backend"):
        springfem.relax(model, x0, "lbfgs", backend="scipy")
    # a scene takes what relax takes: plbfgs on a named backend
    scene = {"lattice": {"type": "equilateral", "rows": 3, "cols": 3},
             "solver": {"method": "plbfgs", "backend": "scipy", "maxcor": 5}}
    assert relax_options(load_scene(scene))["backend"] == "scipy"
    assert run_scene(scene)["backend"] == "scipy"
