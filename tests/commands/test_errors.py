"""Every user-facing failure of docs/errors.md: its message and exit status, through the CLI.

Each case builds its input in a temporary folder and runs ``springfem.commands.cli.main``; the case
names are the ``test`` column of the table in docs/errors.md, and a test checks that the
table and this file list the same cases with the same messages.
"""

import errno
import os
import pickle
import re
import socket
from pathlib import Path

import meshio
import numpy as np
import pytest

import springfem.io.checkpoint
from springfem.commands.cli import main
from springfem.scene import dumps_toml

ROOT = Path(__file__).resolve().parents[2]
SMALL = {"lattice": {"type": "equilateral", "size": 3}}


def _scene(tmp, scene, name="scene.toml"):
    path = tmp / name
    path.write_text(dumps_toml(scene) if isinstance(scene, dict) else scene)
    return str(path)


def _mesh(tmp, points, cells, name="mesh.vtu"):
    meshio.write(tmp / name, meshio.Mesh(np.asarray(points, float), cells))
    return _scene(tmp, {"lattice": {"type": "mesh", "file": name}})


def _free_port():
    with socket.socket() as s:  # bound then closed: nothing listens there
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


_TRI = [[0, 0, 0], [1, 0, 0], [0.5, 0.8, 0], [0.5, -0.8, 0], [0.5, 0.2, 0.8]]


def _not_writable(tmp, command):
    blocker = tmp / "file"
    blocker.write_text("a file, not a folder")
    path = _scene(tmp, {**SMALL, "output": {"vtu": "x.vtu"}})
    if command == "run":
        return ["run", path, "--out", str(blocker / "out")]
    return ["sweep", path, "--scheduler", "none", "--out", str(blocker / "out")]


def _other_scene(tmp, command):
    first = _scene(tmp, SMALL, "a.toml")
    second = _scene(tmp, {"lattice": {"type": "equilateral", "size": 4}}, "b.toml")
    out = str(tmp / "res")
    if command == "run":
        assert main(["run", first, "--results", out]) == 0
        return ["run", second, "--results", out]
    assert main(["sweep", first, "--scheduler", "none", "--param", "start.seed=0:2", "--out",
                 out, "-q"]) == 0
    return ["sweep", second, "--scheduler", "none", "--param", "start.seed=0:2", "--out", out]


def _damaged_record(tmp):
    out = str(tmp / "r")
    assert main(["sweep", _scene(tmp, SMALL), "--scheduler", "none", "--param",
                 "start.seed=0:2", "--out", out, "-q"]) == 0
    os.truncate(sorted((tmp / "r" / "records").glob("*.parquet"))[0], 100)
    return ["results", out]


_HOLD = """
import sys, time
from springfem.runs.store import Store
Store.open(sys.argv[1], {"lattice": {"type": "equilateral", "size": 3}})
print("locked", flush=True)
time.sleep(3600)  # killed by the test once its case is done
"""


_HOLDERS = []  # processes started by a case, stopped when the case is done


def _locked(tmp):
    """A results directory held by another process (until the test kills it)."""
    import subprocess
    import sys

    out = tmp / "r"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], stdout=subprocess.PIPE,
                              text=True, env=env)
    _HOLDERS.append(holder)
    assert holder.stdout.readline().strip() == "locked"
    return ["sweep", _scene(tmp, SMALL), "--scheduler", "none", "--out", str(out)]


def _mkdir(path):
    path.mkdir(parents=True)
    return path


def _plain_folder(tmp):
    (tmp / "mine").mkdir()
    (tmp / "mine" / "notes.txt").write_text("not springfem's")
    return ["sweep", _scene(tmp, SMALL), "--scheduler", "none", "--out", str(tmp / "mine")]


#: case -> (argv builder (tmp folder -> argv), exit status, message on stderr)
CASES = {
    "bad-toml": (lambda t: ["run", _scene(t, '[lattice]\ntype = "random\n')], 2,
                 "TOML syntax error"),
    "missing-scene": (lambda t: ["run", str(t / "nope.toml")], 2, "scene file not found"),
    "unknown-table": (lambda t: ["run", _scene(t, {"latice": {}})], 2,
                      "[latice]: unknown table (did you mean [lattice]?)"),
    "unknown-key": (lambda t: ["run", _scene(t, {"lattice": {"colums": 4}})], 2,
                    "[lattice] colums: unknown key (did you mean 'cols'?)"),
    "key-of-other-variant": (lambda t: ["run", _scene(t, {"lattice": {"a_m": 1.1}})], 2,
                             "[lattice] a_m: applies only to type 'puckered', not 'random'"),
    "wrong-type": (lambda t: ["run", _scene(t, {"lattice": {"rows": "eight"}})], 2,
                   "[lattice] rows: expected an integer >= 2, got 'eight'"),
    "negative-stiffness": (lambda t: ["run", _scene(t, {"energy": {"k": -1.0}})], 2,
                           "[energy] k: expected a number > 0, got -1.0"),
    "spread-too-large": (lambda t: ["run", _scene(t, {"lattice": {"spread": 2.0}})], 2,
                         "[lattice] spread: expected a number in [0, 2), got 2.0"),
    "size-too-small": (lambda t: ["run", _scene(t, {"lattice": {"size": 1}})], 2,
                       "[lattice] size: expected an integer >= 2, got 1"),
    "rows-too-small": (lambda t: ["run", _scene(t, {"lattice": {"rows": 1}})], 2,
                       "[lattice] rows: expected an integer >= 2, got 1"),
    "size-and-rows": (lambda t: ["run", _scene(t, {"lattice": {"size": 4, "rows": 4}})], 2,
                      "[lattice] size: give either size or rows, not both"),
    "eta-reading-off-the-cylinder": (
        lambda t: ["run", _scene(t, {"protocol": {"type": "shape", "surface": "sphere",
                                                  "curvature": 0.1, "fit": "sum"}})], 2,
        "[protocol] fit: 'sum' is implemented for the cylinder only; surface 'sphere' takes "
        "'least-squares'"),
    "node-out-of-range": (lambda t: ["run", _scene(t, {"constraints": {"fixed": [64]}})], 2,
                          "[constraints] fixed[0]: expected a node index in [0, 64)"),
    "missing-mesh": (lambda t: ["run", _scene(t, {"lattice": {"type": "mesh",
                                                              "file": "gone.msh"}})], 2,
                     "[lattice] file: mesh file not found"),
    "mesh-not-triangles": (lambda t: ["run", _mesh(t, _TRI[:4], [("quad", [[0, 1, 2, 3]])])],
                           2, "unsupported cell types ['quad']: only triangle, line and vertex"),
    "mesh-non-manifold": (lambda t: ["run", _mesh(t, _TRI, [("triangle", [[0, 1, 2], [1, 0, 3],
                                                                         [0, 1, 4]])])],
                          2, "non-manifold mesh"),
    "mesh-nan-points": (lambda t: ["run", _mesh(t, np.where(np.arange(15).reshape(5, 3) == 3,
                                                            np.nan, _TRI),
                                                [("triangle", [[0, 1, 2], [1, 0, 3],
                                                               [0, 4, 2]])])],
                        2, "points [1] have NaN or infinite coordinates"),
    "bad-param": (lambda t: ["sweep", _scene(t, SMALL), "--param", "lattice.seed=1.5:3"], 2,
                  "--param lattice.seed=1.5:3: a range is a:b or a:b:step with integers"),
    "param-unknown-key": (lambda t: ["sweep", _scene(t, SMALL), "--scheduler", "none",
                                     "--param", "lattice.sed=0:2", "--out", str(t / "r")], 2,
                          "[lattice] sed: unknown key (did you mean 'seed'?)"),
    "param-out-of-range": (lambda t: ["sweep", _scene(t, SMALL), "--scheduler", "none",
                                      "--param", "lattice.size=3,1", "--out", str(t / "r")], 2,
                           "[lattice] size: expected an integer >= 2, got 1 (task "
                           "lattice.size=1)"),
    "scheduler-unreachable": (lambda t: ["sweep", _scene(t, SMALL), "--out", str(t / "r"),
                                         "--scheduler", f"127.0.0.1:{_free_port()}",
                                         "--timeout", "1"], 2,
                              "cannot reach the Dask scheduler within 1 s"),
    "out-not-writable-run": (lambda t: _not_writable(t, "run"), 2,
                             "output directory is not writable"),
    "out-not-writable-sweep": (lambda t: _not_writable(t, "sweep"), 2,
                               "results directory is not writable"),
    "out-not-a-results-dir": (_plain_folder, 2,
                              "exists and is not a springfem results directory"),
    "resume-other-scene-sweep": (lambda t: _other_scene(t, "sweep"), 2,
                                 "made by a different scene"),
    "resume-other-scene-run": (lambda t: _other_scene(t, "run"), 2,
                               "made by a different scene"),
    "results-not-a-results-dir": (lambda t: ["results", str(t)], 2,
                                  "not a springfem results directory"),
    "results-damaged-record": (_damaged_record, 1, "damaged record"),
    "results-dir-in-use": (_locked, 2, "in use by another springfem process (PID"),
    "output-outside-out": (lambda t: ["run", _scene(t, {**SMALL, "output": {
        "vtu": "../escaped.vtu"}}), "--out", str(t / "out")], 2,
        "[output] vtu: '../escaped.vtu' leaves the output folder (--out)"),
    "output-is-a-directory": (lambda t: ["run", _scene(t, {**SMALL, "output": {
        "vtu": "d.vtu"}}), "--out", str(_mkdir(t / "out" / "d.vtu").parent)], 2,
        "is a directory, not a file"),
    "empty-scene": (lambda t: ["run", _scene(t, "# nothing here\n")], 2,
                    "the scene file is empty (no tables)"),
    "scene-too-large": (lambda t: ["run", _scene(t, {"lattice": {"rows": 10_000_000,
                                                                 "cols": 4}})], 2,
                        "[lattice] rows, cols: a 10000000 x 4 sheet (4e+07 nodes) needs about"),
    "scene-too-large-sweep": (lambda t: ["sweep", _scene(t, SMALL), "--scheduler", "none",
                                         "--param", "lattice.size=3,100000", "--out",
                                         str(t / "r")], 2,
                              "[lattice] rows, cols: a 100000 x 100000 sheet"),
    "not-converged-required": (lambda t: ["run", _scene(t, {
        "lattice": {"type": "random", "size": 5}, "energy": {"bending": "paper"},
        "solver": {"maxiter": 1, "require_converged": True}})], 1,
        "the run did not converge"),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CASES))
def test_failure_message_and_exit_status(tmp_path, capsys, case):
    build, status, message = CASES[case]
    argv = build(tmp_path)
    capsys.readouterr()
    try:
        assert main(argv) == status
    finally:
        while _HOLDERS:
            holder = _HOLDERS.pop()
            holder.kill()
            holder.wait(timeout=30)
            holder.stdout.close()
    out, err = capsys.readouterr()
    assert message in err
    assert err.startswith("springfem: error: ") and "Traceback" not in err
    if argv[0] == "run":
        assert out == "" or status == 1


def test_disk_full_keeps_finished_records_and_resumes(tmp_path, capsys, monkeypatch):
    """ENOSPC on the second record: exit 1, one complete record, no temporary file; a re-run
    finishes the rest."""
    scene = _scene(tmp_path, SMALL)
    out = tmp_path / "r"
    argv = ["sweep", scene, "--scheduler", "none", "--param", "start.seed=0:3", "--out",
            str(out), "-q"]
    calls = []
    real = springfem.io.atomic._write_fd

    def full_disk(fd, data):
        calls.append(len(data))
        if len(calls) >= 3:  # the manifest, the first record, then the disk is full
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(fd, data)

    monkeypatch.setattr(springfem.io.atomic, "_write_fd", full_disk)
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "No space left on device" in err and "re-run" in err
    assert len(list((out / "records").glob("*.parquet"))) == 1
    assert not [p for p in out.rglob("*") if p.name.startswith(".tmp-")]
    monkeypatch.setattr(springfem.io.atomic, "_write_fd", real)
    assert main(argv) == 0
    assert "3 tasks: 1 already done, 2 run, 0 failed" in capsys.readouterr().out


def test_docs_table_lists_every_case_with_its_message():
    """docs/errors.md and CASES describe the same failures, with the same messages."""
    text = (ROOT / "docs" / "errors.md").read_text()
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 4 and re.fullmatch(r"`[a-z0-9-]+`", cells[-1]):
            rows[cells[-1].strip("`")] = (cells[-2], line)
    cases = {**CASES, "disk-full": (None, 1, "No space left on device"),
             # tests/test_outputs.py::test_a_failed_write_keeps_the_numbers_...
             "output-write-failed": (None, 1, "[output] vtu could not be written")}
    assert set(rows) == set(cases)
    for case, (status, line) in rows.items():
        assert status == str(cases[case][1]), case
        assert cases[case][2].replace("|", "\\|") in line, case


def test_exit_statuses_are_listed_once_with_the_values_of_springfem_errors():
    """docs/errors.md lists every exit status of springfem.errors; other docs point to it."""
    from springfem import errors

    text = (ROOT / "docs" / "errors.md").read_text()
    table = text[text.index("## Exit statuses"):text.index("## Messages")]
    listed = {int(m) for m in re.findall(r"^\| (\d+) \|", table, flags=re.M)}
    assert listed == {errors.EXIT_OK, errors.EXIT_FAILED, errors.EXIT_USAGE,
                      errors.EXIT_INTERRUPTED}
    for doc in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]:
        if doc.name != "errors.md":  # no second table of exit statuses
            assert not re.search(r"^\| *status *\| *meaning *\|", doc.read_text(), re.M), doc


def test_every_input_error_exits_2_and_others_1():
    from springfem import errors
    from springfem.runs.store import StoreError
    from springfem.runs.sweep import SchedulerError
    from springfem.scene import SceneError

    assert SceneError is errors.SceneError
    for cls in (SceneError, StoreError, SchedulerError):
        err = cls("key", "what is wrong")
        assert isinstance(err, errors.InputError | ValueError)
        assert errors.exit_status(err) == 2 and str(err) == "key: what is wrong"
        again = pickle.loads(pickle.dumps(err))  # from a Dask worker
        assert type(again) is cls and (again.key, again.message) == ("key", "what is wrong")
    assert errors.exit_status(RuntimeError("solver")) == 1
    assert errors.exit_status(ValueError("a bad model")) == 1  # not an input error
    assert errors.exit_status(KeyboardInterrupt()) == 130
