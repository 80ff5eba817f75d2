"""Guards of the command line: memory estimate, closed pipes, messages said once."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from springfem.commands.cli import main
from springfem.runs import memory
from springfem.scene import dumps_toml, load_scene

ROOT = Path(__file__).resolve().parents[2]
SMALL = {"lattice": {"type": "equilateral", "size": 3}}


def _scene(tmp, scene, name="scene.toml"):
    path = tmp / name
    path.write_text(dumps_toml(scene))
    return str(path)


def test_memory_estimate_follows_the_measured_peaks():
    """benchmarks/SCALING.md: peak RSS 1.27 GB at 99856 nodes, 4.03 GB at 315844, 13.6 GB
    at 1e6 (METIS); the estimate is within 25 % of each."""
    for n, peak in [(99856, 1.27e9), (315844, 4.03e9), (10**6, 13.6e9)]:
        assert abs(memory.estimate_bytes(n) / peak - 1) < 0.25


def test_huge_scene_is_refused_before_it_allocates(tmp_path, capsys):
    path = _scene(tmp_path, {"lattice": {"rows": 10_000_000, "cols": 4}})
    assert main(["run", path]) == 2
    err = capsys.readouterr().err
    assert "[lattice] rows, cols" in err and "707 GB" in err and "GB available" in err


def test_max_memory_overrides_the_estimate_both_ways(tmp_path, capsys):
    small = _scene(tmp_path, {"lattice": {"type": "equilateral", "size": 30}})
    assert main(["run", small, "--max-memory", "0.001"]) == 2  # 1 MB: refused
    assert "more than the 0.001 GB available" in capsys.readouterr().err
    scene = load_scene({"lattice": {"rows": 10_000_000, "cols": 4}})
    memory.check_scene(scene, limit=1e15)  # an explicit limit lets it through
    with pytest.raises(ValueError, match="rows, cols"):
        memory.check_scene(scene, limit=1e9)


def test_nan_parameter_names_its_key_once(tmp_path, capsys):
    argv = ["sweep", _scene(tmp_path, SMALL), "--scheduler", "none", "--param",
            "energy.k=nan", "--out", str(tmp_path / "r")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("[energy] k:") == 1 and "got nan" in err


def test_json_into_a_closed_pipe_exits_quietly(tmp_path):
    path = _scene(tmp_path, SMALL)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "springfem", "run", path, "--json",
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    proc.stdout.close()  # the reader is gone before anything is written
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0
    # nothing about the pipe; the one line that says CHOLMOD is missing may be there
    lines = [line for line in err.decode().splitlines()
             if not line.startswith("springfem: warning: scikit-sparse (CHOLMOD) is not available")]
    assert lines == [], err.decode()
