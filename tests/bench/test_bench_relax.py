"""``springfem bench relax``: concurrent workers, per-size runs and caps, the ratio columns."""

from __future__ import annotations

import json
import subprocess

import pytest

from springfem.bench import relax as bench
from springfem.commands.cli import main
from springfem.solvers import linalg

needs_cholmod = pytest.mark.skipif(not linalg.have_cholmod(), reason="needs CHOLMOD")


def _cells(line):
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _tables(out):
    """The markdown tables of the output, each a list of rows {column: cell}."""
    tables = []
    for block in out.strip().split("\n\n"):
        lines = [line for line in block.splitlines() if line.startswith("|")]
        head = _cells(lines[0])
        tables.append([dict(zip(head, _cells(line), strict=True)) for line in lines[2:]])
    return tables


def _close(cell, q):
    """A cell printed with 3 significant digits holds q."""
    return abs(float(cell) - q) <= 0.51e-2 * q


@pytest.mark.slow
@needs_cholmod
def test_two_workers_record_themselves_and_the_final_table_has_every_ratio(tmp_path, capsys):
    jsonl = tmp_path / "r.jsonl"
    assert main(["bench", "relax", "--sizes", "3", "--runs", "newton/cholmod", "lbfgs",
                 "--workers", "2", "--cap", "1e9", "--jsonl", str(jsonl)]) == 0
    out = capsys.readouterr().out
    recs = {r["run"]: r for r in map(json.loads, jsonl.read_text().splitlines())}
    assert set(recs) == {"newton/cholmod", "lbfgs"}
    for r in recs.values():
        assert r["workers"] == 2 and r["nodes"] == 9
        assert r["converged"] and not r["capped"]  # a 1e9 s cap: no machine reaches it
    final = {row["run"]: row for row in _tables(out)[-1]}
    assert list(final) == ["lbfgs", "newton/cholmod"]  # the order of RUNS
    q = recs["newton/cholmod"]["time_s"] / recs["lbfgs"]["time_s"]
    assert _close(final["newton/cholmod"]["vs_lbfgs"], q)
    assert final["lbfgs"]["vs_lbfgs"] == "1"
    assert final["newton/cholmod"]["workers"] == "2"


def test_only_and_cap_at_reach_each_child_and_workers_limit_its_threads(monkeypatch, capsys):
    calls = []

    def fake_run(cmd, env=None, **kw):
        calls.append((cmd[cmd.index("--one") + 1:], env))
        side, run = int(cmd[cmd.index("--one") + 1]), cmd[cmd.index("--one") + 2]
        rec = {"nodes": side * side, "run": run, "time_s": 1.0, "capped": False}
        return subprocess.CompletedProcess(cmd, 0, json.dumps(rec), "")

    monkeypatch.setattr(bench.subprocess, "run", fake_run)
    monkeypatch.delenv("SPRINGFEM_THREADS", raising=False)
    monkeypatch.delenv("SPRINGFEM_BLAS_THREADS", raising=False)
    assert main(["bench", "relax", "--sizes", "3", "4", "--runs", "lbfgs", "fire", "--cap", "7",
                 "--only", "4=newton/scipy,fire", "--cap-at", "4=9", "--cap-at", "3/fire=5",
                 "--workers", "2"]) == 0
    capsys.readouterr()
    seen = sorted((args[0], args[1], float(args[3])) for args, _ in calls)
    assert seen == [("3", "fire", 5.0), ("3", "lbfgs", 7.0), ("4", "fire", 9.0),
                    ("4", "newton/scipy", 9.0)]
    for _, env in calls:
        assert env["SPRINGFEM_THREADS"] == "1" and env["SPRINGFEM_BLAS_THREADS"] == "1"
    calls.clear()
    assert main(["bench", "relax", "--sizes", "3", "--runs", "lbfgs", "--workers", "1"]) == 0
    (_, env), = calls
    assert "SPRINGFEM_THREADS" not in env  # one worker: the child's own thread counts


def test_a_benchmark_whose_runs_failed_exits_1(monkeypatch, capsys):
    def fake_run(cmd, env=None, **kw):
        run = cmd[cmd.index("--one") + 2]
        if run == "fire":
            return subprocess.CompletedProcess(cmd, 1, "", "MemoryError\n")
        rec = {"nodes": 9, "run": run, "time_s": 1.0, "capped": False}
        return subprocess.CompletedProcess(cmd, 0, json.dumps(rec), "")

    monkeypatch.setattr(bench.subprocess, "run", fake_run)
    assert main(["bench", "relax", "--sizes", "3", "--runs", "lbfgs", "fire"]) == 1
    assert "failed: MemoryError" in capsys.readouterr().out
    assert main(["bench", "relax", "--sizes", "3", "--runs", "fire"]) == 1
    assert main(["bench", "relax", "--sizes", "3", "--runs", "lbfgs"]) == 0


def test_the_table_of_records_from_before_workers(tmp_path, capsys):
    # records without "workers" (all ran one at a time); the newton run was capped
    path = tmp_path / "old.jsonl"
    recs = [{"nodes": 9, "run": "newton/cholmod", "time_s": 2.0, "capped": True},
            {"nodes": 9, "run": "lbfgs", "time_s": 8.0, "capped": False},
            {"nodes": 16, "run": "newton/cholmod", "time_s": 3.0, "capped": False}]
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    assert main(["bench", "relax", "--table", str(path)]) == 0
    (table,) = _tables(capsys.readouterr().out)
    assert [(row["nodes"], row["run"]) for row in table] == [
        ("9", "lbfgs"), ("9", "newton/cholmod"), ("16", "newton/cholmod")]
    assert [row["workers"] for row in table] == ["1", "1", "1"]
    assert table[1]["vs_lbfgs"] == ">0.25"  # capped: its ratio is a lower bound
    assert table[0]["vs_lbfgs"] == "1"
    assert table[2]["vs_lbfgs"] == "-"  # no lbfgs run of that size


@pytest.mark.parametrize(("argv", "message"), [
    (["--only", "3=bogus"], "run 'bogus': unknown method"),
    (["--only", "3=lbfgs,newton/cholmd"], "unknown backend 'cholmd'"),
    (["--only", "5=lbfgs"], "size 5 is not one of --sizes"),
    (["--cap-at", "3=-1"], "expected a number of seconds > 0"),
    (["--cap-at", "3"], "expected SIZE=SECONDS"),
    (["--cap-at", "3/bogus=5"], "run 'bogus': unknown method"),
    (["--workers", "0"], "--workers: expected an integer >= 1"),
    (["--runs", "fire-direct"], "'-direct' applies only to flow"),
    (["--runs", "newton-rodas3"], "'-rodas3' applies only to flow"),
    (["--runs", "lbfgs-projected-bars"], "'-projected' applies only to newton and flow"),
])
def test_bad_options_exit_2_naming_them(argv, message, capsys):
    assert main(["bench", "relax", "--sizes", "3", *argv]) == 2
    assert message in capsys.readouterr().err


def test_projected_runs_reach_relax_with_their_preconditioner(method_calls):
    from springfem.bench.relax import one

    for run, kind in (("newton-projected/scipy", "projected"),
                      ("newton-projected-bars/scipy", "projected-bars"),
                      ("newton/scipy", None)):
        r = one(3, run, cap=60)
        assert r["converged"] and r["minimum"]
        assert method_calls[-1].get("preconditioner") == kind
        assert (r["projection_s"] > 0) == (kind is not None)


def test_flow_runs_reach_relax_with_their_scheme(method_calls):
    from springfem.bench.relax import one

    for run, scheme in (("flow-rodas3/scipy", "rodas3"), ("flow-euler/scipy", "euler"),
                        ("flow/scipy", "rodas4")):
        r = one(3, run, cap=60)
        assert r["converged"] and r["minimum"]
        assert method_calls[-1].get("scheme") == scheme
