"""``springfem bench modes`` on a tiny sheet: both methods run, agree and write their table."""

import csv
import json
from argparse import Namespace

from springfem.bench import modes


def test_bench_modes_runs_both_methods_and_writes_the_table(tmp_path):
    args = Namespace(nodes=[64], k=4, methods=["shift-invert", "lobpcg"], out=str(tmp_path),
                     timeout=300.0, mem_gb=8.0, worker=None)
    assert modes.run(args) == 0
    rows = json.loads((tmp_path / "modes.json").read_text())["rows"]
    assert [r["method"] for r in rows] == ["shift-invert", "lobpcg"]
    assert all(r["status"] == "ok" and r["n_rigid"] == 6 for r in rows)
    assert all(r["max_residual"] < 1e-8 for r in rows)
    assert rows[0]["rel_diff"] == 0.0 and rows[1]["rel_diff"] < 1e-8
    assert rows[1]["iterations"] >= 1 and rows[0]["iterations"] is None
    with open(tmp_path / "modes.csv") as f:
        assert len(list(csv.DictReader(f))) == 2
    assert "| 64 | 192 | lobpcg | pyamg | ok |" in (tmp_path / "modes.md").read_text()


def test_bench_modes_rejects_bad_sizes(tmp_path, capsys):
    args = Namespace(nodes=[4], k=4, methods=["lobpcg"], out=str(tmp_path), timeout=1.0,
                     mem_gb=1.0, worker=None)
    assert modes.run(args) == 2
    assert "nodes must be >= 16" in capsys.readouterr().err


def test_bench_modes_reuses_the_relaxed_sheets_of_its_cache(tmp_path):
    cache = tmp_path / "cache"
    first, second = tmp_path / "a", tmp_path / "b"
    for out in (first, second):
        args = Namespace(nodes=[64], k=4, methods=["shift-invert"], out=str(out),
                         timeout=300.0, mem_gb=8.0, worker=None, cache=str(cache))
        assert modes.run(args) == 0
    a, b = (json.loads((d / "modes.json").read_text()) for d in (first, second))
    assert "reused" not in a["relax"][0] and b["relax"][0]["reused"] is True
    assert b["relax"][0]["nit"] == a["relax"][0]["nit"]  # the first relaxation's own numbers
    assert b["rows"][0]["eigenvalues"] == a["rows"][0]["eigenvalues"]
    assert sorted(p.name for p in cache.iterdir()) == ["relax-64.json", "x-64.npy"]


def test_a_relaxation_stopped_at_maxiter_is_continued_from_its_state(tmp_path):
    import warnings

    import numpy as np

    import springfem
    from springfem.solvers.starts import flat_start

    lat, model = modes.sheet(64)
    fresh = springfem.relax(model, flat_start(lat, 1e-2, 0), gtol=1e-10)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        stopped = springfem.relax(model, flat_start(lat, 1e-2, 0), gtol=1e-10,
                                  maxiter=fresh.nit - 3)
    assert not stopped.converged
    np.save(tmp_path / "x-64.npy", stopped.x)
    before = {"nodes": 64, "relax_s": 1.5, "nit": int(stopped.nit), "converged": False}
    p = modes.prepare(64, tmp_path, before)
    assert p["converged"] and len(p["legs"]) == 2
    assert p["legs"][0] == {"relax_s": 1.5, "nit": stopped.nit}
    # started where the first leg stopped: a few iterations, not a relaxation from flat
    assert 1 <= p["legs"][1]["nit"] <= 10 < fresh.nit
    assert p["nit"] == stopped.nit + p["legs"][1]["nit"]
    assert p["relax_s"] == 1.5 + p["legs"][1]["relax_s"]
    assert np.max(np.abs(model.gradient(np.load(tmp_path / "x-64.npy")))) <= 1e-10 * 1.01
