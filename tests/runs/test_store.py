"""The result store: atomic records, the manifest, resume after SIGKILL, protocol checkpoints."""

import csv
import io
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import springfem
from springfem.commands.cli import main
from springfem.io.atomic import TMP_PREFIX, write_atomic
from springfem.io.checkpoint import Checkpoint
from springfem.protocols.continuation import continuation
from springfem.protocols.hysteresis import hysteresis
from springfem.runs.store import TIMING_FIELDS, Store, task_id
from springfem.scene import dumps_toml
from springfem.solvers.starts import relaxed_flat

SCENE = {"lattice": {"type": "random", "size": 5}, "energy": {"bending": "paper"}}


def scene_file(tmp_path, scene=SCENE, name="scene.toml"):
    path = tmp_path / name
    path.write_text(dumps_toml(scene))
    return str(path)


def comparable(records):
    """Records without the fields that say when and where a task ran, by task id."""
    return {r["task"]: {k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in records}


# --------------------------------------------------------------------------------------
# atomic writes and records
# --------------------------------------------------------------------------------------


def test_write_atomic_leaves_the_old_file_when_the_write_fails(tmp_path, monkeypatch):
    path = tmp_path / "r.parquet"
    write_atomic(path, b"old")

    def broken(fd, data):
        os.write(fd, data[:2])  # half of it reaches the disk, then the write fails
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(springfem.io.atomic, "_write_fd", broken)
    with pytest.raises(OSError):
        write_atomic(path, b"new!")
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.parquet"]


def test_a_half_written_temporary_is_never_read_as_a_record(tmp_path):
    store = Store.open(tmp_path / "r", SCENE, params={"lattice.seed": [0, 1]},
                       tasks=[{"lattice.seed": 0}, {"lattice.seed": 1}])
    store.write_record({"lattice.seed": 0}, {"energy": 2.0, "converged": True, "time_s": 0.1})
    # what a kill in the middle of write_atomic leaves behind: a truncated temporary file
    full = (store.path / "records" / f"{task_id({'lattice.seed': 0})}.parquet").read_bytes()
    crash = store.path / "records" / f".tmp-{task_id({'lattice.seed': 1})}.parquet.dead"
    crash.write_bytes(full[: len(full) // 2])
    again = Store.open(tmp_path / "r", SCENE, params={"lattice.seed": [0, 1]})
    assert [r["lattice.seed"] for r in again.records()] == [0]
    assert again.missing() == [{"lattice.seed": 1}]
    assert not crash.exists()  # cleaned up on open


def test_records_keep_types_params_and_the_whole_result(tmp_path):
    store = Store.open(tmp_path / "r", SCENE, params={"lattice.size": [4], "energy.bending":
                                                      ["paper"]})
    result = {"energy": 1.25, "converged": False, "nit": 7, "eta": None, "z_mid": [0.0, 0.5],
              "files": {"vtu": "tasks/x/a.vtu"}, "time_s": 3.5}
    store.write_record({"lattice.size": 4, "energy.bending": "paper"}, result)
    (rec,), params = store.records(with_params=True)
    assert params == ["lattice.size", "energy.bending"]
    assert (rec["lattice.size"], rec["energy.bending"], rec["energy"], rec["converged"],
            rec["nit"], rec["eta"], rec["time_s"]) == (4, "paper", 1.25, False, 7, None, 3.5)
    assert "z_mid" not in rec and json.loads(rec["result_json"])["z_mid"] == [0.0, 0.5]
    manifest = json.loads((store.path / "manifest.json").read_text())
    assert manifest["springfem"] == springfem.__version__
    assert manifest["machine"]["cpu_count"] == os.cpu_count()


# --------------------------------------------------------------------------------------
# SIGKILL in the middle of a sweep, then resume
# --------------------------------------------------------------------------------------


@pytest.mark.slow
def test_sigkill_in_the_middle_then_resume_equals_an_uninterrupted_sweep(tmp_path, capsys):
    """Kill a sweep (its own process) once two records exist; the re-run completes it:
    the same records as a sweep that was never interrupted, none missing, none doubled."""
    scene = scene_file(tmp_path)
    argv = ["sweep", scene, "--param", "start.seed=0:8", "--scheduler", "none", "-q"]
    killed = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "springfem", *argv, "--out", str(killed)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    records = killed / "records"

    def finished():  # not the temporary of a record being written when the kill lands
        return [p for p in records.glob("*.parquet") if not p.name.startswith(TMP_PREFIX)]

    try:
        deadline = time.monotonic() + 120  # a guard against a hang, not a timing claim
        while proc.poll() is None and time.monotonic() < deadline:
            if records.is_dir() and len(finished()) >= 2:
                proc.send_signal(signal.SIGKILL)
                break
            time.sleep(0.01)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
    n_at_kill = len(finished())
    assert 2 <= n_at_kill < 8  # really killed in the middle

    assert main([*argv, "--out", str(killed)]) == 0
    assert f"8 tasks: {n_at_kill} already done, {8 - n_at_kill} run" in capsys.readouterr().out
    assert main([*argv, "--out", str(tmp_path / "whole")]) == 0

    resumed = Store.read(killed).records()
    whole = Store.read(tmp_path / "whole").records()
    assert len(resumed) == len(whole) == 8
    assert sorted(r["start.seed"] for r in resumed) == list(range(8))  # none missing or doubled
    assert comparable(resumed) == comparable(whole)
    assert not [p for p in killed.rglob("*") if p.name.startswith(".tmp-")]


# --------------------------------------------------------------------------------------
# springfem run --results, springfem results
# --------------------------------------------------------------------------------------


def test_run_results_keeps_the_result_and_a_rerun_reads_it_back(tmp_path, capsys):
    scene = scene_file(tmp_path, {**SCENE, "output": {"vtu": "relaxed.vtu"}})
    out = tmp_path / "res"
    assert main(["run", scene, "--results", str(out), "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert main(["run", scene, "--results", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    again = json.loads(captured.out)
    assert "already done" in captured.err
    assert again["energy"] == first["energy"] and again["nit"] == first["nit"]
    (rec,) = Store.read(out).records()
    vtu = out / json.loads(rec["result_json"])["files"]["vtu"]
    assert vtu.is_file() and vtu.parent.parent == out / "tasks"
    assert rec["energy"] == first["energy"]


def test_results_csv_has_one_row_per_record_and_dotted_parameter_columns(tmp_path, capsys):
    scene = scene_file(tmp_path)
    out = tmp_path / "res"
    assert main(["sweep", scene, "--scheduler", "none", "--param", "lattice.size=4,5",
                 "--param", "lattice.seed=0:2", "--out", str(out), "-q"]) == 0
    capsys.readouterr()
    assert main(["results", str(out), "--csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert [(int(r["lattice.size"]), int(r["lattice.seed"])) for r in rows] == [
        (4, 0), (4, 1), (5, 0), (5, 1)]
    records = Store.read(out).records()
    for row, rec in zip(rows, records):
        assert float(row["energy"]) == rec["energy"]  # repr round-trips exactly
        assert row["converged"] == str(rec["converged"])
        assert int(row["n_nodes"]) == int(row["lattice.size"]) ** 2
    assert main(["results", str(out)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].split()[:4] == ["lattice.size", "lattice.seed", "energy", "grad_norm"]
    assert len(table) == 1 + 4


# --------------------------------------------------------------------------------------
# protocol checkpoints
# --------------------------------------------------------------------------------------


class Interrupted(Exception):
    pass


def test_hysteresis_resumes_from_its_checkpoint_as_if_never_stopped(tmp_path, method_calls):
    lat, model, res = relaxed_flat(springfem.lattices.random(4, 4, seed=1), bending=None)
    kw = dict(amplitude=0.5, step=0.25, cycles=1, method="newton")
    whole = hysteresis(model, res.x, **kw)  # 9 records, 18 relaxations
    calls = method_calls
    calls.clear()

    def interrupt_after_7(entry):
        if len(calls) > 7:
            raise Interrupted

    ck = tmp_path / "ck"
    calls.before = interrupt_after_7
    with pytest.raises(Interrupted):
        hysteresis(model, res.x, checkpoint=ck, **kw)
    assert len(list(ck.glob("step-*.npz"))) == 3  # steps 0-2 done, step 3 was cut short
    calls.clear()
    calls.before = None
    resumed = hysteresis(model, res.x, checkpoint=ck, **kw)
    assert len(calls) == 2 * (9 - 3)  # only the missing steps ran
    for key in ("z_avg", "z_held", "energy", "x_held", "x_released", "z_mid"):
        np.testing.assert_array_equal(resumed[key], whole[key], err_msg=key)
    assert (resumed["nit"], resumed["loop_area"]) == (whole["nit"], whole["loop_area"])
    calls.clear()  # other inputs: the stale steps are not used
    other = hysteresis(model, res.x, checkpoint=ck, **{**kw, "amplitude": 0.25})
    assert len(calls) == 2 * len(other["z_avg"])


def test_continuation_resume_and_a_longer_run_continue_the_saved_path(tmp_path):
    """The von Mises truss: a path cut at 10 steps, continued to 40, is the 40-step path."""
    l0 = np.hypot(1.0, 0.5)
    lat = springfem.lattices.Lattice([[-1, 0, 0], [1, 0, 0], [0, 0, 0.5]], [[0, 1, 2]],
                                     [[0, 2], [1, 2]], np.full(2, l0), np.ones(2))
    model = springfem.Model(lat)
    kw = dict(constraints=springfem.Constraints(fixed=[0, 1], lines={2: [0, 0, 1.0]}), ds=0.05)
    args = (model, lat.points, [2], [0.0, 0.0, -1.0])
    whole = continuation(*args, steps=40, **kw)
    ck = Checkpoint(tmp_path / "ck")
    assert len(continuation(*args, steps=10, checkpoint=ck, **kw)["load"]) == 11
    longer = continuation(*args, steps=40, checkpoint=ck, **kw)
    assert len(list(ck.path.glob("step-*.npz"))) == 40
    for key in ("load", "x", "lowest_eigenvalue", "limit_loads"):
        np.testing.assert_array_equal(longer[key], whole[key], err_msg=key)


# --------------------------------------------------------------------------------------
# damaged records, and one writer at a time
# --------------------------------------------------------------------------------------


def _damage(records, how):
    """Damage the first two records: truncated, emptied, random bytes, or another task's."""
    first, second = sorted(records.glob("*.parquet"))[:2]
    if how == "truncate":
        os.truncate(first, 100)
        os.truncate(second, 0)
    elif how == "random":
        first.write_bytes(np.random.default_rng(0).bytes(3000))
        second.write_bytes(b"PAR1" + b"\0" * 50 + b"PAR1")
    else:  # a record copied over another task's name
        second.write_bytes(first.read_bytes())
        first.write_bytes(b"")
    return {first.name, second.name}


@pytest.mark.parametrize("how", ["truncate", "random", "other-task"])
def test_damaged_records_are_listed_then_quarantined_and_rerun(tmp_path, capsys, how):
    argv = ["sweep", scene_file(tmp_path), "--scheduler", "none", "--param",
            "start.seed=0:4", "--out", str(tmp_path / "r"), "-q"]
    assert main(argv) == 0
    good = comparable(Store.read(tmp_path / "r").records())
    bad = _damage(tmp_path / "r" / "records", how)
    capsys.readouterr()
    # springfem results: the good rows, every damaged file named, exit 1
    assert main(["results", str(tmp_path / "r"), "--csv"]) == 1
    out, err = capsys.readouterr()
    assert len(out.strip().splitlines()) == 1 + 2  # header and the two good rows
    assert all(name in err for name in bad) and "2 damaged records" in err
    # the sweep moves them aside, says so, runs their tasks again: records as before
    assert main(argv) == 0
    out, err = capsys.readouterr()
    assert "4 tasks: 2 already done, 2 run" in out
    assert err.count("damaged record") == 2 and "quarantine" in err
    moved = {p.name.split(".parquet")[0] + ".parquet"
             for p in (tmp_path / "r" / "quarantine").iterdir()}
    assert moved == bad
    assert comparable(Store.read(tmp_path / "r").records()) == good
    assert main(["results", str(tmp_path / "r")]) == 0


_HOLD = """
import sys, time
from springfem.runs.store import Store
store = Store.open(sys.argv[1], {"lattice": {"type": "random", "size": 5},
                                 "energy": {"bending": "paper"}})
print("locked", flush=True)
time.sleep(120)
"""


def test_a_second_writer_is_refused_naming_the_holder_and_kill_9_frees_it(tmp_path, capsys):
    out = tmp_path / "r"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], stdout=subprocess.PIPE,
                              text=True, env=env)
    try:
        assert holder.stdout.readline().strip() == "locked"
        argv = ["sweep", scene_file(tmp_path), "--scheduler", "none", "--param",
                "start.seed=0:2", "--out", str(out), "-q"]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert f"in use by another springfem process (PID {holder.pid})" in err
        assert not list((out / "records").glob("*.parquet"))  # nothing ran twice
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=30)
        holder.stdout.close()
    assert (out / ".lock").read_text().strip() == str(holder.pid)  # the stale lock file
    assert main(argv) == 0
    assert "2 tasks: 0 already done, 2 run" in capsys.readouterr().out


# --------------------------------------------------------------------------------------
# a damaged manifest
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(("edit", "message"), [
    (lambda m: m.update(tasks="oops"), '"tasks" is a string, expected a list'),
    (lambda m: m["tasks"][0].pop("task"), 'tasks[0] has no "task"'),
    (lambda m: m["tasks"][1].update(params=[1, 2]), 'tasks[1] "params" is a list, expected an '
                                                    'object'),
    (lambda m: m.update(params=["start.seed"]), '"params" is a list, expected an object'),
    (lambda m: m["params"].update({"start.seed": 3}), 'params "start.seed" is an integer, '
                                                      'expected a list'),
    (lambda m: m["tasks"][0].update(task="0123456789abcdef"), "tasks[0] is not the task of its "
                                                              "params"),
    (lambda m: m.update(seeds=3), '"seeds" is an integer, expected an object'),
    (lambda m: m.update(runs={}), '"runs" is an object, expected a list'),
    (lambda m: m.pop("scene"), 'it has no "scene"'),
])
def test_a_manifest_with_wrong_types_is_reported_like_a_damaged_record(tmp_path, capsys, edit,
                                                                      message):
    out = tmp_path / "r"
    argv = ["sweep", scene_file(tmp_path), "--scheduler", "none", "--param", "start.seed=0:2",
            "--out", str(out), "-q"]
    assert main(argv) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    edit(manifest)
    (out / "manifest.json").write_text(json.dumps(manifest))
    capsys.readouterr()
    for command in (["results", str(out)], argv):
        assert main(command) == 2
        err = capsys.readouterr().err
        assert err.startswith("springfem: error: ") and "Traceback" not in err, err
        assert f"manifest.json is damaged: {message}" in err
    assert main([*argv, "--fresh"]) == 0
    assert "2 tasks: 0 already done, 2 run" in capsys.readouterr().out
