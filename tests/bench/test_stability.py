"""Stability suite, fast cases: stiff and extreme inputs converge and agree, or fail loudly."""

import csv

import numpy as np
import pytest

import springfem
from springfem.bench import stability as S
from springfem.bench import stability_cases as C
from springfem.commands import cli
from springfem.solvers import linalg

CASES = {c.name: c for c in S.CASES}
DIRECT = [("newton", "scipy")] + ([("newton", "cholmod")] if linalg.have_cholmod() else [])
BACKEND = "cholmod" if linalg.have_cholmod() else "scipy"
# No wall-time cap: a cap a busy machine can reach would stop a run early and change its
# outcome; the runs are bounded by their iteration limits.
NO_CAP = float("inf")


def _run(name, runs=None):
    return S.run_case(CASES[name], quick=True, runs=runs or DIRECT, cap=NO_CAP)


def _assert_converged_and_agreeing(verdict, rows, tol=S.AGREE_X):
    assert verdict == "ok", verdict
    for row in rows:
        assert row["outcome"] == "converged", row
        assert np.isfinite(row["energy"]) and np.isfinite(row["grad_norm"])
        assert row["n_neg"] == 0  # a minimum, not a saddle
        assert row["agree"] <= tol


@pytest.mark.slow
@pytest.mark.parametrize("name", [
    "bending C/(k a^2) = 1e-06",
    "edge springs ratio 1e-06",
    "edge springs ratio 1000",
    "bar stiffness over 8 decades",
    "rest lengths 1e-3 inside the triangle inequality",
    "hinge 1e-4 from folded shut, paper",
    "hinge 1e-4 from folded shut, dihedral",
    "dangling node (one spring), paper",
    "disconnected piece",
])
def test_extreme_sheets_converge_and_backends_agree(name):
    verdict, rows = _run(name)
    _assert_converged_and_agreeing(verdict, rows)


def test_stiff_bending_agrees_on_every_backend_and_with_the_flow():
    runs = DIRECT + [("newton", "krylov"), ("flow", BACKEND)]
    verdict, rows = _run("bending C/(k a^2) = 100", runs)
    _assert_converged_and_agreeing(verdict, rows)
    energies = [r["energy"] for r in rows]
    assert np.ptp(energies) <= 1e-10 * max(energies)
    assert rows[0]["cond"] > 1.0 and np.isfinite(rows[0]["cond"])


def test_broken_triangle_inequality_warns_and_converges():
    verdict, rows = _run("rest lengths 1e-3 beyond the triangle inequality")
    _assert_converged_and_agreeing(verdict, rows)
    assert all(any("triangle inequality" in w for w in r["warnings"]) for r in rows)
    assert rows[0]["energy"] > 0  # frustrated: the rest lengths cannot all be met


@pytest.mark.slow
@pytest.mark.parametrize("name", ["a = 1e-6, gtol 1e-10 a", "a = 1e6, gtol 1e-10 a"])
def test_scaled_sheets_keep_their_shape(name):
    # agree: distance of x / a from the a = 1 sheet's minimum, after alignment
    verdict, rows = _run(name, DIRECT + [("flow", BACKEND)])
    _assert_converged_and_agreeing(verdict, rows)


def test_loose_absolute_gtol_on_a_tiny_sheet_warns():
    lat = springfem.lattices.random(4, 4, a=1e-6)
    with pytest.warns(RuntimeWarning, match="0.0001 in units of k a"):
        springfem.relax(springfem.Model(lat), lat.points * (1 + 1e-3), gtol_abs=1e-10)


def test_translated_sheet_matches_to_round_off_and_says_why_it_stops():
    verdict, rows = _run("translated by 1e8 a")
    assert verdict in ("ok", "loud"), verdict
    for row in rows:
        assert any("below the round-off" in w for w in row["warnings"])
        assert row["agree"] <= 100 * np.finfo(float).eps * 1e8
        if row["outcome"] != "converged":
            assert row["note"].startswith("no further progress")


def test_float32_start_is_upcast_with_a_warning():
    verdict, rows = _run("float32 start")
    _assert_converged_and_agreeing(verdict, rows)
    assert all(any("float32 are upcast" in w for w in r["warnings"]) for r in rows)
    with pytest.warns(springfem.lattices.LatticeWarning, match="float32"):
        C.float32_lattice(True)


@pytest.mark.parametrize("name", ["node in no triangle", "two coincident nodes",
                                  "NaN in positions"])
def test_invalid_input_is_a_clear_value_error(name):
    verdict, rows = _run(name)
    assert verdict == "rejected", verdict
    assert all(r["outcome"] == "ValueError" and r["note"] for r in rows)


def test_huge_start_energy_converges_back_to_the_sheets_scale():
    # Newton's largest trust radius follows the start's extent, so the defaults suffice.
    lat = C.sheet(True)
    own = springfem.relax(springfem.Model(lat, bending="paper"), C.noisy(lat)).energy
    verdict, rows = _run("start energy 1e12", [("newton", BACKEND)])
    assert rows[0]["outcome"] == "converged"
    assert rows[0]["energy"] < 10 * own  # back to the sheet's own scale, from 1e12
    verdict, rows = _run("start energy 1e12, max_radius 1e8 a (flow rtol 1e-2)")
    _assert_converged_and_agreeing(verdict, rows)
    assert rows[0]["energy"] < 10 * own


def test_exactly_flat_start_leaves_the_saddle():
    verdict, rows = _run("exactly flat random sheet", [("newton", BACKEND)])
    assert rows[0]["n_neg"] == 0, rows[0]["note"]


def _flat_saddle(loose):
    """A case whose runs all report convergence at a saddle: the random sheet relaxed within
    its plane (compressed bars, free to buckle: negative Hessian eigenvalues)."""
    def build(quick):
        lat = C.sheet(quick)
        model = springfem.Model(lat, bending="paper")
        planes = springfem.Constraints(planes={i: [0, 0, 1] for i in range(lat.n_nodes)})
        return C.Setup(model, springfem.relax(model, lat.points.copy(), constraints=planes).x)
    return C.Case("flat saddle", "test", build, quick=True, loose=loose)


def test_a_run_that_stops_at_a_saddle_is_never_ok(monkeypatch):
    def stop_at_the_start(model, x0, **kw):  # what a run that meets its gtol there returns
        return springfem.solvers.result.RelaxResult(
            x=x0, energy=model.energy(x0), grad_norm=0.0, nit=0, converged=True, status=0,
            message="converged")

    monkeypatch.setattr(S.springfem, "relax", stop_at_the_start)
    verdict, rows = S.run_case(_flat_saddle(loose=True), runs=DIRECT, cap=NO_CAP)
    assert all(r["n_neg"] > 0 and r["outcome"] == "saddle" for r in rows), rows
    assert verdict.startswith("saddle: ") and all(r["run"] in verdict for r in rows)
    # with a tolerance that is not loose on purpose, a saddle reported converged is a bug
    verdict, rows = S.run_case(_flat_saddle(loose=False), runs=DIRECT, cap=NO_CAP)
    assert verdict.startswith("FAIL: ") and "saddle reported converged" in verdict


def test_loose_default_gtol_case_shows_its_saddles(tmp_path):
    assert cli.main(["bench", "stability", "--quick", "--only", "a = 1e-6, default gtol",
                     "--cap", "inf", "--out", str(tmp_path)]) == 0
    with open(tmp_path / "stability.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert rows and all((int(r["n_neg"]) > 0) == (r["outcome"] == "saddle") for r in rows)
    cases = (tmp_path / "STABILITY.md").read_text().split("## Cases")[1].split("## Runs")[0]
    (line,) = [x for x in cases.splitlines() if x.startswith("| a = 1e-6, default gtol")]
    saddles = [r["run"] for r in rows if r["outcome"] == "saddle"]
    assert ("| saddle: " in line) == bool(saddles) and all(run in line for run in saddles)
    assert "| ok |" not in line or not saddles


def test_cli_writes_table_and_csv(tmp_path, capsys):
    status = cli.main(["bench", "stability", "--quick", "--only", "NaN", "--out", str(tmp_path)])
    assert status == 0
    table = (tmp_path / "STABILITY.md").read_text()
    assert "springfem bench stability" in table and "| NaN in positions | bad start | rejected |" \
        in table
    with open(tmp_path / "stability.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert rows and all(r["outcome"] == "ValueError" and "nodes [3]" in r["note"] for r in rows)
    assert cli.main(["bench", "stability", "--only", "no such case", "--out", str(tmp_path)]) == 2
