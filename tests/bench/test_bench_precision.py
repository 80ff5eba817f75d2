"""``springfem bench precision``: reference, error measures, table and CSV on a 5 x 5 sheet."""

import csv
import json
import types

import numpy as np
import pytest

import springfem
from springfem.bench import precision, recorder
from springfem.commands.cli import main

# newton/cholmod is measured (and is the reference run) only where CHOLMOD is installed.
RUNS = (["newton/cholmod"] if springfem.solvers.linalg.have_cholmod() else []) + ["newton/scipy",
                                                                        "flow/scipy"]
NO_CAP = "1e9"  # seconds: a budget no machine reaches, so no run stops by the clock


@pytest.fixture(scope="module")
def softest():
    """Smallest non-zero Hessian eigenvalue (units of k) at the --quick sheet's minimum."""
    model, _, x0, _ = precision.prepare(precision.packaged_scene(precision.QUICK_SCENES[0]))
    x = springfem.relax(model, x0, method="newton", subproblem="exact", gtol=1e-13).x
    lam = np.linalg.eigvalsh(model.hessian(x).toarray())
    assert np.all(np.abs(lam[:6]) < 1e-9 * lam[6])  # the six rigid motions, then the rest
    return float(lam[6])


def within(softest, *grad_norms):
    """What the gradients guarantee: the rms distance (units of a) between two points whose
    gradient max-norms are ``grad_norms`` and that sit near the same minimum.

    Near a minimum, ``||x - x*|| <= ||g|| / lambda_min`` (the rigid motions aligned away),
    and ``||g|| <= sqrt(3 N) max|g|``, so the rms over N nodes is at most
    ``sqrt(3) max|g| / lambda_min`` per point; twice that for the model's curvature change.
    """
    return 2 * np.sqrt(3) * sum(grad_norms) / softest


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("precision")
    # the budget only caps a run that does not converge: a 5 x 5 sheet converges in about a
    # second, and a cap a slow or busy machine can reach would stop a run early
    status = main(["bench", "precision", "--quick", "--out", str(out), "--budget", NO_CAP,
                   "--runs", *RUNS, "--quiet"])
    summary = json.loads((out / "precision.json").read_text())
    return status, out, summary["scenes"][0]


@pytest.mark.slow
def test_reference_is_converged_to_round_off(quick, softest):
    status, _, scene = quick
    ref = scene["reference"]
    assert status == 0
    # converged: at gtol 1e-14 k a, or stopped improving below 1e-11 k a
    assert ref["converged"] and ref["grad_norm"] <= (1e-14 if ref["status"] == 0 else 1e-11)
    # x* perturbed by 1e-8 a and polished comes back to x* as closely as both gradients
    # allow (and far closer than the perturbation)
    assert ref["floor"] <= within(softest, ref["grad_norm"], ref["floor_grad_norm"]) < 1e-8
    assert ref["floor_energy"] < 1e-13  # k a^2: well above the energy's round-off


def test_backends_agree_on_the_minimum(quick, softest):
    _, _, scene = quick
    ref = scene["reference"]
    runs = {r["run"]: r for r in scene["runs"]}
    assert set(runs) == set(RUNS)
    for r in runs.values():
        assert r["measured_against"] == "A (reference)"
        bound = within(softest, r["grad_norm"], ref["grad_norm"])
        assert r["end_distance_to_reference"] <= bound < 1e-8, r["run"]
        assert r["reached"]["0.0001"] is not None and r["reached"]["1e-08"] is not None
        # a target below the bound may or may not be met; the table says so if the end is
        if r["final_position_error"] <= 1e-12:
            assert r["reached"]["1e-12"] is not None


def test_quick_keeps_an_explicit_budget(quick):
    _, out, scene = quick
    assert scene["budget_s"] == float(NO_CAP)
    assert json.loads((out / "precision.json").read_text())["meta"]["budget_s"] == 1e9
    assert not any(r["over_budget"] for r in scene["runs"])


def test_table_times_are_monotone_in_accuracy(quick):
    _, out, scene = quick
    for r in scene["runs"]:
        t = [r["reached"][k] for k in ("0.0001", "1e-08", "1e-12")]
        reached = [v for v in t if v is not None]
        assert reached == sorted(reached)
        assert all(v <= r["time_s"] + 1e-9 for v in reached)
    md = (out / "precision.md").read_text()
    assert all(f"| {run} |" in md for run in RUNS)
    ratios = [float(line.split("|")[3]) for line in md.splitlines()
              if line.startswith("| newton") or line.startswith("| flow")]
    assert min(ratios) == pytest.approx(1.0)  # the fastest run's ratio to itself


def test_csv_columns_are_consistent(quick):
    _, out, scene = quick
    with (out / "precision.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == precision.CSV_COLUMNS
    assert all(len(r) == len(rows[0]) for r in rows)
    data = [dict(zip(rows[0], r)) for r in rows[1:]]
    for run in RUNS:
        mine = [d for d in data if d["run"] == run]
        t = np.array([float(d["time_s"]) for d in mine])
        err = np.array([float(d["position_error"]) for d in mine])
        assert np.all(np.diff(t) >= 0) and np.all(err >= 0)
        # the CSV and the summary tell the same story
        summary = next(r for r in scene["runs"] if r["run"] == run)
        assert len(mine) == summary["samples"]
        assert precision.time_to(t, err, 1e-8) == pytest.approx(summary["reached"]["1e-08"],
                                                                rel=1e-5)
    assert {p.name for p in out.glob("*.png")} == {
        f"random-5x5-relax-{k}.png" for k in ("position", "energy", "gradient")}


@pytest.mark.slow
def test_a_different_minimum_is_measured_against_its_own_end(tmp_path, softest):
    # with --same-tol 0 every end point counts as "a different minimum"
    status = main(["bench", "precision", "--quick", "--out", str(tmp_path), "--runs",
                   "newton/scipy", "--same-tol", "0", "--budget", NO_CAP, "--no-plots",
                   "--quiet"])
    scene = json.loads((tmp_path / "precision.json").read_text())["scenes"][0]
    (r,) = scene["runs"]
    assert status == 0 and r["measured_against"].startswith("B")  # polished from its end
    (b,) = [m for m in scene["reference"]["minima"] if m["label"].startswith("B")]
    assert r["final_position_error"] <= within(softest, r["grad_norm"], b["grad_norm"])


def _record(clock, monkeypatch, calls=600, **kw):
    """Iterations kept by a Recorder fed ``calls`` results while ``clock()`` is the time."""
    monkeypatch.setattr(recorder, "time", types.SimpleNamespace(perf_counter=clock))
    x = springfem.lattices.random(3, 3, seed=0).points
    rec = precision.Recorder(budget=1e12, **kw)
    for i in range(calls):
        rec(springfem.solvers.result.RelaxResult(x=x + i, energy=1.0, grad_norm=1.0, nit=i))
    return [row[1] for row in rec.samples()[0]]


def test_samples_are_the_same_iterations_whatever_the_clock(monkeypatch):
    # a steady clock, and one that stalls and jumps as a busy machine's does
    steady = iter(np.arange(0.0, 1e6, 1e-3))
    rng = np.random.default_rng(0)
    busy = iter(np.cumsum(rng.exponential(1.0, 10**5) * (rng.random(10**5) < 0.1)))
    kept = _record(lambda: next(steady), monkeypatch, first=10, ratio=1.2)
    assert kept == _record(lambda: next(busy), monkeypatch, first=10, ratio=1.2)
    # every call at first, then on a geometric grid of calls, and the last call
    assert kept[:10] == list(range(1, 11)) and kept[-1] == 600
    gaps = np.diff(kept[10:-1]) / np.array(kept[10:-2])
    assert np.all(gaps >= 0.2 - 1e-12) and np.all(gaps < 0.2 + 1.0 / np.array(kept[10:-2]))


def test_time_to_and_recorder_thinning():
    t = np.array([0.1, 0.2, 0.3, 0.4])
    assert precision.time_to(t, [1.0, 1e-5, 1e-9, 1e-13], 1e-8) == 0.3
    assert precision.time_to(t, [1.0, 1e-5, 1e-9, 1e-13], 1e-14) is None
    lat = springfem.lattices.random(4, 4, seed=0)
    x = lat.points
    rec = precision.Recorder(budget=1e9, first=5, ratio=1.5, max_bytes=20 * x.nbytes)
    for i in range(2000):
        stop = rec(springfem.solvers.result.RelaxResult(x=x + i, energy=1.0 / (i + 1),
                                                grad_norm=1.0 / (i + 1), nit=i))
        assert not stop
    rows, xs = rec.samples()
    assert len(rows) == len(xs) <= 25  # memory cap respected
    assert rows[-1][1] == 2000 and np.array_equal(xs[-1], x + 1999)  # last call kept
    assert [r[1] for r in rows] == sorted(r[1] for r in rows)


def test_bad_input(tmp_path, capsys):
    assert main(["bench", "precision", "--out", str(tmp_path), "--budget", "-1"]) == 2
    assert main(["bench", "precision", str(tmp_path / "missing.toml"), "--out",
                 str(tmp_path)]) == 2
    assert "error" in capsys.readouterr().err


def test_every_run_has_its_own_colour_and_marker():
    from matplotlib.colors import to_rgb

    from springfem.bench import relax

    assert set(precision.RUNS) | set(relax.RUNS) <= set(precision.STYLES)
    looks = [precision.style(run) for run in precision.STYLES]
    colours = [to_rgb(c) for c, _ in looks]  # "tab:blue" and "#1f77b4" are the same colour
    assert len(set(colours)) == len(looks)
    assert len({m for _, m in looks}) == len(looks)
