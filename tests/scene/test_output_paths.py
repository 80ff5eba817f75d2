"""Every output path of a run against every other, before the run: no file is written twice."""

import pytest

from springfem.commands.cli import main
from springfem.scene import SceneError, check_outputs, dumps_toml, load_scene

HYSTERESIS = {"lattice": {"type": "random", "size": 4},
              "protocol": {"type": "hysteresis", "amplitude": 0.5, "step": 0.25, "cycles": 1}}


def _scene(output):
    return load_scene({**HYSTERESIS, "output": output})


def test_a_vtu_named_like_frame_0_of_the_series_is_refused_before_the_run(tmp_path, capsys):
    path = tmp_path / "h.toml"
    path.write_text(dumps_toml({**HYSTERESIS, "output": {"vtu": "h_0000.vtu", "pvd": "h.pvd"}}))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--json"]) == 2
    stdout, err = capsys.readouterr()
    assert stdout == "" and "Traceback" not in err
    assert err.startswith("springfem: error: [output] vtu: 'h_0000.vtu' writes ")
    assert "frame 0 of the series of [output] pvd = 'h.pvd'" in err
    assert not out.exists() or list(out.iterdir()) == []  # refused before anything ran


@pytest.mark.parametrize(("output", "frame"), [
    ({"vtu": "h_0000_springs.vtu", "pvd": "h.pvd"}, 0),
    ({"vtu": "sub/h_0012.vtu", "pvd": "sub/h.pvd"}, 12),
    ({"vtu": "h_12345.vtu", "pvd": "h.pvd"}, 12345),
    ({"vtu": "h.vtu", "pvd": "h_0003.pvd"}, None),  # h_0003.vtm is not a piece: no collision
])
def test_any_piece_of_the_series_counts(tmp_path, output, frame):
    if frame is None:
        check_outputs(_scene(output), tmp_path)
        return
    with pytest.raises(SceneError, match=f"frame {frame} of the series of"):
        check_outputs(_scene(output), tmp_path)


@pytest.mark.parametrize("vtu", ["h.vtu", "h_000.vtu", "h_00001.vtu", "h_0000x.vtu",
                                 "other/h_0000.vtu"])
def test_names_that_are_no_piece_of_the_series_pass(tmp_path, vtu):
    check_outputs(_scene({"vtu": vtu, "pvd": "h.pvd"}), tmp_path)


def test_a_collision_through_a_symbolic_link_is_found(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "sub")
    with pytest.raises(SceneError, match=r"\[output\] vtu: 'link/h_0000.vtu' writes .*frame 0"):
        check_outputs(_scene({"vtu": "link/h_0000.vtu", "pvd": "sub/h.pvd"}), tmp_path)


def test_a_sweep_checks_the_output_names_of_every_task_before_it_starts(tmp_path, capsys):
    path = tmp_path / "h.toml"
    path.write_text(dumps_toml({**HYSTERESIS, "output": {"pvd": "h.pvd"}}))
    out = tmp_path / "r"
    assert main(["sweep", str(path), "--scheduler", "none", "--param",
                 "output.vtu=a.vtu,h_0001.vtu", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "[output] vtu: 'h_0001.vtu' writes h_0001.vtu, which is also frame 1" in err
    assert not out.exists()
