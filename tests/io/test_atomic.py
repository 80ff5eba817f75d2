"""Temporary files: named after the process that writes them, removed only when it has ended."""

import os
import re
import subprocess
import sys
from pathlib import Path

from springfem.commands.cli import main
from springfem.io.atomic import leftover_temporaries, tmp_name
from springfem.scene import dumps_toml

SMALL = {"lattice": {"type": "equilateral", "size": 3}}


def _ended_pid():
    """The PID of a process that has ended (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _named(path, pid, host=None):
    """A temporary of ``path`` as process ``pid`` (on this host unless ``host``) names it."""
    name = tmp_name(path).name
    own = re.fullmatch(r"(.*\.)([0-9a-f]{6})-(\d+)(-[0-9a-f]{8}.*)", name)
    assert own is not None and int(own[3]) == os.getpid(), name
    return path.with_name(f"{own[1]}{host or own[2]}-{pid}{own[4]}")


def test_a_temporary_names_the_process_that_writes_it(tmp_path):
    tmp = tmp_name(tmp_path / "a.vtu")
    assert tmp.parent == tmp_path and tmp.suffix == ".vtu"
    assert tmp.name.startswith(".tmp-a.") and f"-{os.getpid()}-" in tmp.name


def test_only_the_temporaries_of_ended_processes_are_leftovers(tmp_path):
    path = tmp_path / "a.vtu"
    dead = _named(path, _ended_pid())
    alive = _named(path, os.getpid())
    parent = _named(path, os.getppid())
    elsewhere = _named(path, _ended_pid(), host="abcdef")  # a shared folder, another host
    other = tmp_path / ".tmp-a.notours.vtu"
    for p in (dead, alive, parent, elsewhere, other):
        p.write_bytes(b"")
    assert leftover_temporaries(path) == [dead]


_WRITER = """
import sys
from pathlib import Path
from springfem.io.atomic import atomic_files
out = Path(sys.argv[1])
with atomic_files(out / "x.vtu", out / "x_springs.vtu", out / "x.vtm") as tmps:
    for tmp in tmps:
        tmp.write_text("the other run's " + tmp.name)
    print("writing", flush=True)
    sys.stdin.readline()  # the other run starts meanwhile
print("renamed", flush=True)
"""


def test_a_run_keeps_the_temporaries_of_another_run_writing_into_the_same_folder(tmp_path):
    """Two runs into one --out: the one starting cleans up no file the other is writing."""
    out = tmp_path / "out"
    out.mkdir()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    writer = subprocess.Popen([sys.executable, "-c", _WRITER, str(out)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert writer.stdout.readline().strip() == "writing"
        writing = sorted(p.name for p in out.iterdir())
        assert len(writing) == 3
        scene = tmp_path / "s.toml"
        scene.write_text(dumps_toml({**SMALL, "output": {"vtu": "x.vtu"}}))
        assert main(["run", str(scene), "--out", str(out), "-q"]) == 0
        assert set(writing) <= {p.name for p in out.iterdir()}
        stdout, stderr = writer.communicate("go\n", timeout=60)
    finally:
        if writer.poll() is None:
            writer.kill()
            writer.wait()
    assert writer.returncode == 0, stderr
    assert stdout.strip() == "renamed"
    assert Path(out / "x.vtu").read_text().startswith("the other run's")
    assert not [p for p in out.iterdir() if p.name.startswith(".tmp-")]
