"""Every user-facing failure of docs/errors.md: its message and exit status, through the CLI.

Each case builds its input in a temporary folder and runs ``springfem.commands.cli.main``; the case
names are the ``test`` column of the table in docs/errors.md, and a test checks that the
table and this file list the same cases with the same messages.
"""

import errno
import json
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


def _edited_manifest(tmp, edit):
    out = tmp / "r"
    argv = ["sweep", _mesh(tmp, _TRI[:4], [("triangle", [[0, 1, 2], [1, 0, 3]])]), "--scheduler",
            "none", "--param", "start.seed=0:2", "--out", str(out), "-q"]
    assert main(argv) == 0
    if edit == "mesh":
        return ["sweep", _mesh(tmp, _TRI[:3], [("triangle", [[0, 1, 2]])]), *argv[2:]]
    manifest = json.loads((out / "manifest.json").read_text())
    manifest.update(springfem="0.0.1") if edit == "version" else manifest.update(tasks="oops")
    (out / "manifest.json").write_text(json.dumps(manifest))
    return argv if edit == "version" else ["results", str(out)]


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


def _fifo(path):
    os.mkfifo(path)  # nothing writes to it: reading it would wait for ever
    return str(path)


def _symlink_out(tmp):
    (tmp / "out").mkdir()
    (tmp / "elsewhere").mkdir()
    (tmp / "out" / "link").symlink_to(tmp / "elsewhere")
    path = _scene(tmp, {**SMALL, "output": {"vtu": "link/x.vtu"}})
    return ["run", path, "--out", str(tmp / "out")]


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
    "modes-k-too-large": (lambda t: ["run", _scene(t, {"protocol": {"type": "modes",
                                                                  "k": 200}})], 2,
                          "[protocol] k: expected at most 186 modes"),
    "modes-pvd-without-k": (lambda t: ["run", _scene(t, {"protocol": {"type": "modes"},
                                                         "output": {"pvd": "m.pvd"}})], 2,
                            "[output] pvd: protocol 'modes' writes a PVD series (one mode "
                            "animated) only with [protocol] k >= 1"),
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
    "mesh-zero-area": (lambda t: ["run", _mesh(t, _TRI[:3] + [[2, 0, 0]],
                                               [("triangle", [[0, 1, 2], [1, 3, 2],
                                                              [0, 1, 3]])])],
                       2, "triangle 2 (nodes 0, 1, 3) has zero area: its corners are collinear"),
    "mesh-out-of-range": (lambda t: ["run", _mesh(t, np.asarray(_TRI[:4]) * 1e200,
                                                  [("triangle", [[0, 1, 2], [1, 0, 3]])])],
                          2, "its edges are 9.43e+199 long (the median), outside [1e-50, "
                             "1e+50]"),
    "mesh-empty": (lambda t: ["run", _mesh(t, np.zeros((0, 3)),
                                           [("triangle", np.zeros((0, 3), int))])],
                   2, "the mesh is empty (no triangles)"),
    "mesh-not-a-file": (lambda t: ["run", _scene(t, {"lattice": {
        "type": "mesh", "file": _fifo(t / "fifo.vtu")}})], 2,
        "is not a regular file (a FIFO, a device or a folder): give a mesh file"),
    "spacing-out-of-range": (lambda t: ["run", _scene(t, {"lattice": {"a": 1e-300}})], 2,
                             "[lattice] a: expected a spacing in [1e-50, 1e+50], got 1e-300"),
    "stiffness-out-of-range": (lambda t: ["run", _scene(t, {"energy": {"k": 1e300}})], 2,
                               "[energy] k: expected a stiffness in [1e-50, 1e+50], got "
                               "1e+300"),
    "noise-out-of-range": (lambda t: ["run", _scene(t, {"start": {"noise": 1e300}})], 2,
                           "[start] noise: expected a number in [0, 1000] (the rms height of "
                           "the start, units of a), got 1e+300"),
    "bad-param": (lambda t: ["sweep", _scene(t, SMALL), "--param", "lattice.seed=1.5:3"], 2,
                  "--param lattice.seed=1.5:3: a range is a:b or a:b:step with integers"),
    "param-unknown-key": (lambda t: ["sweep", _scene(t, SMALL), "--scheduler", "none",
                                     "--param", "lattice.sed=0:2", "--out", str(t / "r")], 2,
                          "[lattice] sed: unknown key (did you mean 'seed'?)"),
    "param-out-of-range": (lambda t: ["sweep", _scene(t, SMALL), "--scheduler", "none",
                                      "--param", "lattice.size=3,1", "--out", str(t / "r")], 2,
                           "[lattice] size: expected an integer >= 2, got 1 (task "
                           "lattice.size=1)"),
    "sweep-too-many-tasks": (lambda t: ["sweep", _scene(t, SMALL), "--scheduler", "none",
                                        "--param", "lattice.seed=0:1000", "--param",
                                        "start.seed=0:1000", "--out", str(t / "r")], 2,
                             "--param lattice.seed, start.seed: 1000 x 1000 = 1000000 "
                             "combinations, more than the 100000 tasks a sweep may have"),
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
    "resume-changed-input": (lambda t: _edited_manifest(t, "mesh"), 2,
                             "that the scene reads has changed"),
    "resume-other-version": (lambda t: _edited_manifest(t, "version"), 2,
                             "made with other inputs: springfem 0.0.1 made it, this is "
                             "springfem"),
    "damaged-manifest": (lambda t: _edited_manifest(t, "tasks"), 2,
                         'manifest.json is damaged: "tasks" is a string, expected a list'),
    "results-not-a-results-dir": (lambda t: ["results", str(t)], 2,
                                  "not a springfem results directory"),
    "results-damaged-record": (_damaged_record, 1, "damaged record"),
    "results-dir-in-use": (_locked, 2, "in use by another springfem process (PID"),
    "output-outside-out": (lambda t: ["run", _scene(t, {**SMALL, "output": {
        "vtu": "../escaped.vtu"}}), "--out", str(t / "out")], 2,
        "[output] vtu: '../escaped.vtu' leaves the output folder (--out)"),
    "output-symlink-out": (_symlink_out, 2, "[output] vtu: 'link/x.vtu' leaves the output "
                                            "folder (--out) through a symbolic link"),
    "output-nul-byte": (lambda t: ["run", _scene(t, {**SMALL, "output": {"vtu": "a\0b.vtu"}}),
                                   "--out", str(t / "out")], 2,
                        "[output] vtu: 'a\\x00b.vtu' holds a NUL byte, which no file name may "
                        "hold"),
    "output-is-a-directory": (lambda t: ["run", _scene(t, {**SMALL, "output": {
        "vtu": "d.vtu"}}), "--out", str(_mkdir(t / "out" / "d.vtu").parent)], 2,
        "is a directory, not a file"),
    "outputs-collide": (lambda t: ["run", _scene(t, {
        "lattice": {"type": "random", "size": 4}, "output": {"vtu": "h_0000.vtu", "pvd": "h.pvd"},
        "protocol": {"type": "hysteresis", "amplitude": 0.5, "step": 0.25, "cycles": 1}}),
        "--out", str(t / "out")], 2, "which is also frame 0 of the series of [output] pvd = "
        "'h.pvd'"),
    "empty-scene": (lambda t: ["run", _scene(t, "# nothing here\n")], 2,
                    "the scene file is empty (no tables)"),
    "scene-not-a-file": (lambda t: ["run", _fifo(t / "fifo.toml")], 2,
                         "not a regular file (a FIFO, a device or a folder)"),
    "scene-too-deep": (lambda t: ["run", _scene(t, "[lattice]\nfile = " + "[" * 1000
                                                + "]" * 1000 + "\n")], 2,
                       "the TOML nests arrays or tables more than 16 deep"),
    "scene-too-large": (lambda t: ["run", _scene(t, {"lattice": {"rows": 10_000_000,
                                                                 "cols": 4}})], 2,
                        "[lattice] rows, cols: a 10000000 x 4 sheet (4e+07 nodes) needs about"),
    "scene-too-large-sweep": (lambda t: ["sweep", _scene(t, SMALL), "--scheduler", "none",
                                         "--param", "lattice.size=3,100000", "--out",
                                         str(t / "r")], 2,
                              "[lattice] rows, cols: a 100000 x 100000 sheet"),
    "protocol-too-many-steps": (lambda t: ["run", _scene(t, {
        "lattice": {"type": "puckered", "size": 4},
        "protocol": {"type": "hysteresis", "amplitude": 1, "step": 1e-8}})], 2,
        "[protocol] amplitude, step, cycles: 4 x cycles x amplitude / step = 1.6e+09 imposed "
        "heights (two relaxations each), more than the 1000000 steps a run may take"),
    "protocol-states-too-large": (lambda t: ["run", _scene(t, {
        "lattice": {"type": "puckered", "size": 100},
        "protocol": {"type": "hysteresis", "amplitude": 1, "step": 4e-5, "cycles": 1}}),
        "--max-memory", "10"], 2,
        "[protocol] amplitude, step, cycles: the 4e+05 states the run keeps (10000 nodes each) "
        "need about"),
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
    # the error is the first thing said; only the run's progress lines may come before it
    progress, _, said = err.partition("springfem: error: ")
    assert said and "Traceback" not in err
    assert all(re.match(r"[a-z][a-z ]*( \d+)?: (it \d+|\d+/\d+)", line)
               for line in progress.splitlines()), progress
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
             "output-write-failed": (None, 1, "[output] vtu could not be written"),
             # tests/scene/test_bounds.py::test_a_scene_file_above_the_size_limit_...
             "scene-too-big": (None, 2, "a scene file may have")}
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


def test_a_run_that_stops_at_maxiter_says_so_once(tmp_path, capsys):
    argv = ["run", _scene(tmp_path, {"lattice": {"type": "random", "size": 5},
                                      "energy": {"bending": "paper"}, "solver": {"maxiter": 1}})]
    capsys.readouterr()
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert err.count("did not converge") == 1 and "ConvergenceWarning" not in err
