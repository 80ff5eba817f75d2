"""The proposals' experiments: goals, fold lines and options reach every shaping run."""

import numpy as np
import pytest

from springfem.commands.cli import main
from springfem.reproduce import proposals, run_experiment
from springfem.reproduce.proposals import ANGLE, WEAKENING, cylinder_width, proposal_task


def test_fixed_curvature_reading_holds_the_radius_at_every_size(tmp_path):
    report = run_experiment("scalability", tmp_path, quick=True)
    kappa = ANGLE / cylinder_width(6)
    by_goal = {}
    for r in report.rows:
        by_goal.setdefault(r["goal"], []).append(r)
    # the protocol wraps the relaxed sheet's own width, close to (n - 1) sqrt(3) / 2 a
    for r in by_goal["curvature"]:
        assert r["R"] * kappa == pytest.approx(1.0, rel=0.1)
    for r in by_goal["angle"]:
        assert r["R"] * ANGLE / cylinder_width(r["n"]) == pytest.approx(1.0, rel=0.1)
    assert {r["n"] for r in by_goal["curvature"]} == {5, 6}
    # every group of the table holds its realisations (2 start or lattice seeds)
    assert {s["count"] for s in report.summary} == {2}


def test_fold_lines_reach_the_hinges_of_both_relaxations(monkeypatch):
    seen, seen_lattices = [], []
    real = proposals.shape

    def recording(lattice, **kw):
        seen.append(kw.get("C"))
        seen_lattices.append(lattice)
        return real(lattice, **kw)

    monkeypatch.setattr(proposals, "shape", recording)
    plain = proposal_task({"sheet": "puckered", "n": 7, "seed": 0, "surface": "sphere",
                           "curvature": 0.2})
    folded = proposal_task({"sheet": "puckered", "n": 7, "seed": 0, "surface": "sphere",
                            "curvature": 0.2, "folds": "hinges"})
    soft = proposal_task({"sheet": "puckered", "n": 7, "seed": 0, "surface": "sphere",
                          "curvature": 0.2, "folds": "springs"})
    assert seen[0] is None and seen[2] is None
    C = np.asarray(seen[1])
    base = C.max()
    weak = np.isclose(C, WEAKENING * base)
    assert 0 < weak.sum() < len(C) and np.all(weak | np.isclose(C, base))
    k = seen_lattices[2].stiffness
    assert 0 < np.isclose(k, WEAKENING).sum() < len(k) and np.all(np.isclose(k, WEAKENING)
                                                                   | np.isclose(k, 1.0))
    assert len({plain["eta"], folded["eta"], soft["eta"]}) == 3
    with pytest.raises(ValueError, match="folds"):
        proposal_task({"sheet": "puckered", "n": 7, "seed": 0, "folds": "creases"})


def test_sizes_and_realisations_reach_the_scalability_runs(tmp_path):
    report = run_experiment("scalability", tmp_path, quick=True, sizes=[4, 5],
                            realisations=1)
    assert {r["n"] for r in report.rows} == {4, 5}
    assert {s["count"] for s in report.summary} == {1}
    with pytest.raises(ValueError, match="takes no option"):
        run_experiment("compound", tmp_path, quick=True, sizes=[4])


@pytest.mark.parametrize("argv", [
    ["reproduce", "compound", "--sizes", "8"],
    ["reproduce", "scalability", "--sizes", "2"],
    ["reproduce", "scalability", "--realisations", "0"],
])
def test_bad_proposal_options_exit_2(argv, tmp_path):
    assert main([*argv, "--out", str(tmp_path)]) == 2


def test_a_proposal_experiment_resumes_from_its_results_directory(tmp_path, monkeypatch):
    calls = []
    real = proposals.proposal_task

    def recording(params):
        calls.append(params)
        return real(params)

    monkeypatch.setattr(proposals, "proposal_task", recording)
    first = run_experiment("weak-curvature", tmp_path, quick=True)
    n = len(calls)
    assert n >= 2 and (tmp_path / "weak-curvature" / "runs" / "manifest.json").is_file()
    again = run_experiment("weak-curvature", tmp_path, quick=True)
    assert len(calls) == n  # every shaping read back
    assert [r["eta"] for r in again.rows] == [r["eta"] for r in first.rows]
    assert again.table == first.table
    fresh = run_experiment("weak-curvature", tmp_path, quick=True, fresh=True)
    assert len(calls) == 2 * n and [r["eta"] for r in fresh.rows] == [r["eta"] for r in
                                                                       first.rows]
