"""Outputs of `springfem run`: only inside --out, checked before the run, written atomically,
listed completely, and the numbers kept when a write fails."""

import json
import os
import stat
import subprocess
import sys

import meshio
import numpy as np
import pytest

import springfem.io
from springfem.commands.cli import main
from springfem.io.atomic import _host
from springfem.scene import dumps_toml

pv = pytest.importorskip("pyvista")

SMALL = {"lattice": {"type": "random", "size": 4}}


def _scene(tmp, scene, name="scene.toml"):
    path = tmp / name
    path.write_text(dumps_toml(scene))
    return str(path)


def _tree(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.mark.parametrize("vtu", ["../escaped.vtu", "/tmp/springfem-escaped.vtu",
                                 "sub/../../escaped.vtu"])
def test_an_output_outside_out_is_refused_before_the_run(tmp_path, capsys, vtu):
    out = tmp_path / "out"
    path = _scene(tmp_path, {**SMALL, "output": {"vtu": vtu}})
    before = _tree(tmp_path)
    assert main(["run", path, "--out", str(out), "--json"]) == 2
    out_, err = capsys.readouterr()
    assert out_ == "" and "[output] vtu:" in err and "leaves the output folder" in err
    assert _tree(tmp_path) == before  # nothing written anywhere
    assert not os.path.exists("/tmp/springfem-escaped.vtu")


def test_an_output_through_a_symlink_out_of_out_is_refused(tmp_path, capsys):
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    (out / "link").symlink_to(elsewhere)
    path = _scene(tmp_path, {**SMALL, "output": {"vtu": "link/x.vtu"}})
    assert main(["run", path, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "[output] vtu: 'link/x.vtu' leaves the output folder (--out)" in err
    assert list(elsewhere.iterdir()) == []


def test_a_directory_in_the_way_is_refused_before_the_run(tmp_path, capsys):
    out = tmp_path / "out"
    (out / "x.vtu").mkdir(parents=True)
    path = _scene(tmp_path, {**SMALL, "output": {"vtu": "x.vtu"}})
    assert main(["run", path, "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert "[output] vtu:" in err and "is a directory" in err and "Traceback" not in err


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_an_unwritable_folder_is_refused_before_the_run(tmp_path, capsys):
    out = tmp_path / "out"
    (out / "ro").mkdir(parents=True)
    (out / "ro").chmod(stat.S_IRUSR | stat.S_IXUSR)
    path = _scene(tmp_path, {**SMALL, "output": {"png": "ro/x.png"}})
    try:
        assert main(["run", path, "--out", str(out)]) == 2
    finally:
        (out / "ro").chmod(0o755)
    assert "[output] png:" in capsys.readouterr().err


def test_a_failed_write_keeps_the_numbers_and_the_old_file_and_exits_1(tmp_path, capsys,
                                                                       monkeypatch):
    out = tmp_path / "out"
    path = _scene(tmp_path, {**SMALL, "output": {"vtu": "x.vtu"}})
    assert main(["run", path, "--out", str(out), "--json", "-q"]) == 0
    good = json.loads(capsys.readouterr().out)
    old = {p.name: p.read_bytes() for p in out.iterdir()}

    def full_disk(filename, mesh, **kwargs):
        with open(filename, "wb") as f:
            f.write(b"<VTKFile")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(meshio, "write", full_disk)
    assert main(["run", path, "--out", str(out), "--json", "-q"]) == 1
    stdout, err = capsys.readouterr()
    result = json.loads(stdout)  # the numbers are printed all the same
    assert result["energy"] == good["energy"] and result["converged"]
    assert "No space left on device" in result["write_errors"]["vtu"]
    assert "vtu" not in result["files"]
    assert "[output] vtu could not be written" in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == old  # the old files, whole


def _series_scene(protocol):
    if protocol == "hysteresis":
        return {"lattice": {"type": "random", "size": 4}, "energy": {"bending": "paper"},
                "protocol": {"type": "hysteresis", "amplitude": 0.5, "step": 0.25,
                             "cycles": 1},
                "output": {"pvd": "s.pvd", "vtu": "s.vtu"}}
    if protocol == "continuation":
        return {"lattice": {"type": "random", "size": 4}, "energy": {"bending": "paper"},
                "constraints": {"fixed": [0, 1, 2, 3]},
                "protocol": {"type": "continuation", "nodes": [14], "ds": 0.05, "steps": 4},
                "output": {"pvd": "s.pvd", "vtu": "s.vtu"}}
    return {"lattice": {"type": "random", "size": 4}, "energy": {"bending": "paper"},
            "protocol": {"type": "springback", "strengths": [1e-3, 1e-2]},
            "output": {"pvd": "s.pvd", "vtu": "s.vtu"}}


@pytest.mark.slow
@pytest.mark.parametrize("protocol", ["hysteresis", "continuation", "springback"])
def test_files_lists_every_file_written_and_the_pvd_time_is_the_protocol_s(tmp_path, capsys,
                                                                           protocol):
    out = tmp_path / "out"
    path = _scene(tmp_path, _series_scene(protocol))
    assert main(["run", path, "--out", str(out), "--json", "-q"]) == 0
    result = json.loads(capsys.readouterr().out)
    listed = []
    for v in result["files"].values():
        listed += v if isinstance(v, list) else [v]
    assert sorted(os.path.relpath(p, out) for p in listed) == _tree(out)
    reader = pv.get_reader(out / "s.pvd")
    frames = reader.number_time_points
    assert frames >= 2
    times = np.asarray(reader.time_values)
    if protocol == "continuation":  # time = arc length of the path, from 0
        np.testing.assert_allclose(times[0], 0.0)
        assert np.all(np.diff(times) > 0)
        loads = [springfem.io.read_field_data(out / f"s_{k:04d}.vtu")["load"]
                 for k in range(frames)]
        np.testing.assert_allclose(loads, result["load"])
    elif protocol == "hysteresis":  # Z_mid repeats: index time, Z_mid per frame
        z = [springfem.io.read_field_data(out / f"s_{k:04d}.vtu")["z_mid"]
             for k in range(frames)]
        np.testing.assert_allclose(z, result["z_mid"])
    else:
        fd = [springfem.io.read_field_data(out / f"s_{k:04d}.vtu") for k in range(frames)]
        assert [f["strength"] for f in fd] == [1e-3, 1e-3, 1e-2, 1e-2]
        assert [f["released"] for f in fd] == [0, 1] * 2  # squeezed, then released


@pytest.mark.slow
@pytest.mark.parametrize("protocol", ["hysteresis", "springback"])
def test_protocol_iteration_counts_cover_every_relaxation(tmp_path, capsys, method_calls,
                                                          protocol):
    """nit is the sum over every relaxation the protocol ran (hysteresis: the flat sheet,
    then held and released per step; springback: flat, shaped, squeezed and released per
    strength), each recorded where springfem.relax looks its method up."""
    from springfem.scene import run_scene

    scene = _series_scene(protocol)
    scene["output"] = {}
    result = run_scene(scene)
    seen = [c["result"].nit for c in method_calls]
    assert len(seen) >= 5 and result["nit"] == sum(seen) > 20
    path = _scene(tmp_path, scene)
    assert main(["run", path, "-q"]) == 0
    assert f"converged after {result['nit']} iterations" in capsys.readouterr().out


def test_temporaries_left_by_a_crash_are_removed_by_the_next_run(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    ended = subprocess.Popen([sys.executable, "-c", "pass"])
    ended.wait()  # a kill -9 of it during io.write_vtu leaves a temporary with its PID:
    crash = out / f".tmp-x.{_host()}-{ended.pid}-0123abcd.vtu"
    crash.write_bytes(b"<VTKFile half")
    mine = out / ".tmp-x.notours.vtu"  # not a name springfem writes: left alone
    mine.write_bytes(b"user's")
    path = _scene(tmp_path, {**SMALL, "output": {"vtu": "x.vtu"}})
    assert main(["run", path, "--out", str(out), "-q"]) == 0
    assert not crash.exists() and mine.exists()
    assert sorted(p.name for p in out.iterdir()) == [".tmp-x.notours.vtu", "x.vtm", "x.vtu",
                                                      "x_springs.vtu"]
