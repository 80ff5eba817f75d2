"""Every relaxation a scene causes takes the scene's [solver] table; a scene is resolved once.

Each protocol runs a tiny scene with a non-default ``[solver]`` table while every ``relax``
call (and the ``newton`` calls of the periodic cells, the corrector tolerance of the
continuation) is recorded: each must carry the scene's gtol, maxiter, backend, method, trust
radius, subproblem, preconditioner and multilevel start (newton), and tol, subproblem,
preconditioner and steps (flow).
"""

from pathlib import Path

import pytest

import springfem
import springfem.protocols.continuation
from springfem import lattices
from springfem.commands import cli
from springfem.energy.problem import Problem
from springfem.scene import SceneError, load_scene, run_scene
from springfem.solvers.methods import factor_and_subproblem
from springfem.solvers.relaxation import force_unit

ROOT = Path(__file__).resolve().parents[2]
TRUSS = ROOT / "meshes" / "truss.vtu"
DISK_SCENE = ROOT / "examples" / "relax-mesh-disk.toml"

NEWTON = {"method": "newton", "gtol": 3e-9, "maxiter": 321, "backend": "scipy", "radius": 0.7,
          "subproblem": "exact", "multilevel": True}
# the lagged CG subproblem with the projected-element preconditioner, on every relaxation
NEWTON_CG = {**NEWTON, "subproblem": "cg", "preconditioner": "projected"}
FLOW = {"method": "flow", "gtol": 2e-9, "maxiter": 4321, "backend": "scipy", "tol": 2e-5,
        "scheme": "euler", "subproblem": "exact", "steps": "direct"}
FLOW_CG = {**FLOW, "subproblem": "cg", "preconditioner": "projected"}
SHEET = {"type": "puckered", "rows": 5, "cols": 5}
PAPER = {"bending": "paper"}

SCENES = {
    "relax": {"lattice": {"type": "random", "rows": 4, "cols": 4},
              "energy": {"edge_springs": 0.1, "bending": "paper"}, "solver": NEWTON_CG},
    "modes": {"lattice": {"type": "random", "rows": 4, "cols": 4}, "solver": NEWTON,
              "protocol": {"type": "modes"}},
    "shape": {"lattice": SHEET, "energy": PAPER, "solver": FLOW,
              "protocol": {"type": "shape", "angle": 1.0}},
    "springback": {"lattice": SHEET, "energy": PAPER, "solver": FLOW,
                   "protocol": {"type": "springback", "angle": 1.0, "strengths": [1e-3]}},
    "hysteresis": {"lattice": {"type": "random", "rows": 4, "cols": 4}, "energy": PAPER,
                   "solver": FLOW_CG, "protocol": {"type": "hysteresis", "amplitude": 0.5,
                                                "step": 0.5, "cycles": 1}},
    "bistability": {"lattice": SHEET, "energy": PAPER, "solver": FLOW,
                    "protocol": {"type": "bistability", "trials": 1}},
    "flip": {"lattice": SHEET, "energy": PAPER, "solver": FLOW, "protocol": {"type": "flip"}},
    "continuation": {"lattice": {"type": "mesh", "file": str(TRUSS)}, "start": {"noise": 0.0},
                     "constraints": {"fixed": [0, 1], "lines": [{"node": 2,
                                                                  "direction": [0, 0, 1]}]},
                     "solver": NEWTON,
                     "protocol": {"type": "continuation", "nodes": [2], "steps": 3}},
}


def test_every_protocol_has_a_scene_under_test():
    from springfem.scene import protocol_names

    assert set(protocol_names()) == set(SCENES) | {"bulk-modulus"}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SCENES))
def test_every_relaxation_takes_the_scene_solver_table(name, method_calls):
    scene = SCENES[name]
    result = run_scene(scene)
    assert result["protocol"] == name
    # one relaxation at least; the protocols that relax again must do so with the same table
    least = {"relax": 2, "shape": 2, "springback": 4, "hysteresis": 4, "flip": 2,
             "bistability": 2}.get(name, 1)
    assert len(method_calls) >= least, method_calls
    for call in method_calls:
        for key, value in scene["solver"].items():
            want = pytest.approx(value, rel=1e-12) if key == "gtol" else value
            assert call.get(key) == want, (name, key, call)
    summary = cli._summary(load_scene(scene), {"scene": "s.toml", **result})
    assert summary.splitlines()[1].startswith(name[:9])


def test_continuation_corrector_stops_at_the_scene_gtol(monkeypatch):
    seen = []
    real = springfem.protocols.continuation.continuation

    def recording(model, *args, tol, **kw):
        seen.append((tol, force_unit(model)))
        return real(model, *args, tol=tol, **kw)

    monkeypatch.setattr(springfem.protocols.continuation, "continuation", recording)
    run_scene(SCENES["continuation"])
    (tol, unit), = seen
    assert tol == pytest.approx(NEWTON["gtol"] * unit, rel=1e-12)
    absolute = {**SCENES["continuation"], "solver": {"gtol_abs": 1e-13}}
    run_scene(absolute)
    assert seen[1][0] == 1e-13


def test_bulk_modulus_cells_relax_with_the_scene_solver(method_calls):
    solver = {"gtol": 3e-10, "maxiter": 77, "backend": "scipy"}
    scene = {"lattice": {"type": "equilateral", "periodic": True},
             "protocol": {"type": "bulk-modulus", "route": "strain", "n_points": 4},
             "solver": solver}
    run_scene(scene)
    assert len(method_calls) >= 4
    for kw in method_calls:
        assert (kw["method"], kw["maxiter"], kw["backend"]) == ("newton", 77, "scipy")
        assert kw["gtol"] == pytest.approx(3e-10, rel=1e-12)


@pytest.mark.parametrize(("solver", "key"), [({"method": "flow"}, "[solver] method"),
                                             ({"gtol_abs": 1e-9}, "[solver] gtol_abs"),
                                             ({"radius": 0.5}, "[solver] radius"),
                                             ({"subproblem": "cg"}, "[solver] subproblem")])
def test_bulk_modulus_refuses_solver_keys_it_cannot_honour(solver, key):
    scene = {"lattice": {"type": "equilateral", "periodic": True},
             "protocol": {"type": "bulk-modulus"}, "solver": solver}
    with pytest.raises(SceneError) as info:
        load_scene(scene)
    assert info.value.key == key


def test_the_subproblem_reaches_the_newton_solver(method_calls):
    for sub in ("exact", "cg", None):
        solver = {"backend": "scipy", **({"subproblem": sub} if sub else {})}
        run_scene({"lattice": {"type": "random", "rows": 3, "cols": 3}, "solver": solver})
    assert [c.get("subproblem") for c in method_calls] == ["exact", "cg", None]


@pytest.mark.parametrize(("backend", "sub", "kind"), [
    ("scipy", "exact", "DirectSubproblem"), ("scipy", "cg", "LaggedNewtonCG"),
    ("scipy", None, "LaggedNewtonCG"), ("krylov", "exact", "SteihaugSubproblem"),
    ("krylov", None, "LaggedNewtonCG")])
def test_each_subproblem_name_makes_its_solver(backend, sub, kind):
    # the exact subproblem factorises H + lambda I; cg (the default) runs PCG on a lagged factor
    model = springfem.Model(lattices.random(3, 3, seed=0))
    problem = Problem(model, model.lattice.points)
    factor, made = factor_and_subproblem(backend, {"subproblem": sub}, problem)
    assert type(made).__name__ == kind and factor.name == backend


@pytest.mark.parametrize(("solver", "message"), [
    ('method = "newton"\nsubproblem = "exakt"', "[solver] subproblem: expected one of 'cg', "
                                                "'exact', got 'exakt' (did you mean 'exact'?)"),
    ('method = "flow"\nsubproblem = 1', "[solver] subproblem: expected one of"),
    ('method = "flow"\nsteps = "cholesky"', "[solver] steps: expected one of 'auto', 'pcg', "
                                            "'direct', got 'cholesky'"),
    ('method = "newton"\nsteps = "direct"', "[solver] steps: applies only to"),
    ('method = "lbfgs"\nsubproblem = "exact"', "[solver] subproblem: applies only to"),
])
def test_a_bad_subproblem_or_steps_exits_2_naming_the_key(solver, message, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(f"[lattice]\nrows = 3\ncols = 3\n\n[solver]\n{solver}\n")
    assert cli.main(["run", str(path), "--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("typ", ["flip", "bistability"])
def test_the_old_flip_threshold_key_names_the_new_one(typ, tmp_path, capsys):
    with pytest.raises(SceneError) as info:
        load_scene({"protocol": {"type": typ, "tol": 0.05}})
    assert str(info.value).startswith("[protocol] tol: renamed")
    assert "[protocol] flip_tol" in str(info.value)
    path = tmp_path / "old.toml"
    path.write_text(f'[protocol]\ntype = "{typ}"\ntol = 0.05\n')
    assert cli.main(["run", str(path)]) == 2
    assert "[protocol] flip_tol" in capsys.readouterr().err
    assert load_scene({"protocol": {"type": typ, "flip_tol": 0.1}})["protocol"]["flip_tol"] == 0.1


def test_a_mesh_file_is_read_once_per_run(monkeypatch, tmp_path, capsys):
    reads, real = [], lattices.from_mesh

    def from_mesh(path, *args, **kw):
        reads.append(path)
        return real(path, *args, **kw)

    monkeypatch.setattr(lattices, "from_mesh", from_mesh)
    assert cli.main(["run", str(DISK_SCENE), "--json", "--quiet", "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    assert len(reads) == 1
    scene = load_scene(DISK_SCENE)
    result = run_scene(scene, out_dir=tmp_path)
    assert len(reads) == 2 and result["converged"]
    assert load_scene(scene) is scene  # a resolved scene is not resolved again


def test_every_protocol_module_describes_itself():
    from springfem.scene import protocol, protocol_names

    docs = (ROOT / "docs" / "scenes.md").read_text()
    for name in protocol_names():
        module = protocol(name)
        for attr in ("KEYS", "resolve", "run", "summary"):
            assert hasattr(module, attr), (name, attr)
        assert f'`"{name}"`' in docs, name
        resolved = load_scene({**SCENES.get(name, {}), "protocol": {"type": name, **(
            {"nodes": [2]} if name == "continuation" else {})}, **(
            {"lattice": {"type": "equilateral", "periodic": True}} if name == "bulk-modulus"
            else {})})
        # every key it resolves is declared (shape: angle or curvature, by the surface)
        assert set(resolved["protocol"]) <= {"type", *module.KEYS}, name


@pytest.mark.parametrize("maxiter", [10**7 + 1, 10**12])
def test_maxiter_is_bounded(maxiter):
    scene = {"lattice": {"type": "random", "rows": 4, "cols": 4},
             "solver": {"method": "fire", "maxiter": maxiter}}
    with pytest.raises(SceneError, match=r"\[solver\] maxiter: .* more than the 10000000"):
        load_scene(scene)
    assert load_scene({**scene, "solver": {"method": "fire", "maxiter": 10**7}})
