"""Scene input whose work is bounded before it starts: node lists, scene files, protocol work."""

import os
import time
from pathlib import Path

import numpy as np
import pytest

from springfem.protocols import work
from springfem.protocols.checks import node_list
from springfem.protocols.registry import protocol_work
from springfem.runs import memory
from springfem.scene import SceneError, load_scene, protocol_names, schema

# -- node lists --------------------------------------------------------------------------


def test_a_million_node_indices_validate_in_linear_time():
    """10^6 distinct indices (a quadratic check takes hours); the work is ~0.1 s."""
    n = 10**6
    nodes = np.random.default_rng(0).permutation(n).tolist()
    best = np.inf
    for _ in range(3):  # CPU time, best of three: other processes' load is not this work
        t0 = time.process_time()
        assert node_list("[constraints] fixed", nodes, n) == nodes
        best = min(best, time.process_time() - t0)
    assert best < 1.0  # well under a second


def test_a_million_fixed_nodes_resolve_in_a_scene():
    n = 1000
    scene = load_scene({"lattice": {"type": "equilateral", "rows": n, "cols": n},
                        "constraints": {"fixed": list(range(n * n))}})
    assert scene["constraints"]["fixed"][-1] == n * n - 1


@pytest.mark.parametrize(("nodes", "message"), [
    ([0, 5, 3, 5, 3], "[constraints] fixed: node 3 is listed more than once"),
    ([0, 1, 64, -1], "[constraints] fixed[2]: expected a node index in [0, 64)"),
    ([0, -1], "[constraints] fixed[1]: expected a node index in [0, 64)"),
    ([0, True], "[constraints] fixed[1]: expected a node index in [0, 64) (the lattice has "
                "64 nodes), got True"),
    ([0, 2.0], "[constraints] fixed[1]: expected a node index in [0, 64) (the lattice has "
               "64 nodes), got 2.0"),
    ([0, 2**70], "[constraints] fixed[1]: expected a node index in [0, 64)"),
    ([0, "1"], "[constraints] fixed[1]: expected a node index"),
    ("0", "[constraints] fixed: expected a list of node indices, one of 'boundary', "
          "'corners', or a region"),
])
def test_node_lists_name_the_first_bad_entry(nodes, message):
    with pytest.raises(SceneError) as info:
        load_scene({"constraints": {"fixed": nodes}})
    assert message in str(info.value)


def test_numpy_node_lists_become_plain_lists():
    out = node_list("k", np.array([3, 1, 2]), 4)
    assert out == [3, 1, 2] and all(type(i) is int for i in out)
    assert node_list("k", [], 4) == []
    assert node_list("k", "all", 4, allow_all=True) == "all"
    with pytest.raises(SceneError, match="non-empty list"):
        node_list("k", [], 4, allow_all=True)


def test_a_node_in_two_constraints_is_named():
    with pytest.raises(SceneError, match=r"\[constraints\] lines: node 7 is constrained in "
                                         r"both fixed and lines"):
        load_scene({"constraints": {"fixed": list(range(10)),
                                    "lines": [{"node": 7, "direction": [1, 0, 0]}]}})
    with pytest.raises(SceneError, match=r"\[constraints\] planes: node 2 is constrained in "
                                         r"both lines and planes"):
        load_scene({"constraints": {"lines": [{"node": 2, "direction": [1, 0, 0]}],
                                    "planes": [{"node": 2, "normal": [0, 0, 1]}]}})
    with pytest.raises(SceneError, match=r"\[constraints\] lines: node 2 is constrained twice"):
        load_scene({"constraints": {"lines": [{"node": 2, "direction": [1, 0, 0]},
                                              {"node": 2, "direction": [0, 1, 0]}]}})


# -- scene files -------------------------------------------------------------------------


def test_a_fifo_or_device_is_not_read(tmp_path):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)  # nothing ever writes: reading would block for ever
    for path in (fifo, Path("/dev/zero"), tmp_path):
        with pytest.raises(SceneError) as info:
            load_scene(path)
        assert str(info.value) == f"{path}: not a regular file (a FIFO, a device or a " \
                                  "folder): give a scene file"


def test_a_scene_file_above_the_size_limit_is_refused_unread(tmp_path, monkeypatch):
    path = tmp_path / "big.toml"
    path.write_text("[lattice]\nrows = 4\n" + "# padding\n" * 200)
    assert schema.MAX_SCENE_BYTES > 10**7  # the real limit: a list of 10^6 nodes fits
    monkeypatch.setattr(schema, "MAX_SCENE_BYTES", 1000)
    with pytest.raises(SceneError, match=r"big.toml: the scene file has 2019 bytes, more than "
                                         r"the 1000 a scene file may have"):
        load_scene(path)


@pytest.mark.parametrize("nested", ["[" * 1000 + "]" * 1000, "[" * 40 + "]" * 40,
                                    "{a = " * 40 + "1" + "}" * 40])
def test_deeply_nested_toml_is_bad_input(tmp_path, nested):
    path = tmp_path / "deep.toml"
    path.write_text(f"[lattice]\nfile = {nested}\n")
    with pytest.raises(SceneError, match=r"deep.toml: the TOML nests arrays or tables more "
                                         r"than 16 deep"):
        load_scene(path)


def test_sixteen_levels_of_nesting_are_read():
    """The limit is MAX_DEPTH levels below the top: 16 nested arrays are read."""
    assert not schema._too_deep({"t": {"k": [[[[[[[[[[[[[[[]]]]]]]]]]]]]]]}})
    assert schema._too_deep({"t": {"k": [[[[[[[[[[[[[[[[]]]]]]]]]]]]]]]]}})


# -- the work of a protocol ---------------------------------------------------------------

SHEET = {"type": "puckered", "size": 4}


@pytest.mark.parametrize(("protocol", "message"), [
    ({"type": "hysteresis", "amplitude": 1, "step": 1e-8},
     "[protocol] amplitude, step, cycles: 4 x cycles x amplitude / step = 1.6e+09 imposed "
     "heights (two relaxations each), more than the 1000000 steps a run may take: use a "
     "larger step, a smaller amplitude or fewer cycles"),
    ({"type": "hysteresis", "amplitude": 1e300, "step": 1e-300},
     "[protocol] amplitude, step, cycles: 4 x cycles x amplitude / step = inf imposed"),
    ({"type": "continuation", "nodes": [5], "steps": 10**9},
     "[protocol] steps: 1e+09 steps of the path, more than the 1000000 steps a run may take"),
    ({"type": "bistability", "trials": 10**9},
     "[protocol] trials: (trials + 1) x 16 nodes = 1.6e+10 kicks, more than the 1000000 "
     "steps a run may take"),
    ({"type": "springback", "strengths": [1e-6 * (k + 1) for k in range(1001)]},
     "[protocol] strengths: 1001 strengths (two relaxations each), more than the 1000 steps"),
])
def test_absurd_protocol_work_is_refused_naming_the_keys(protocol, message, monkeypatch):
    if protocol["type"] == "springback":  # a list of 10^6 strengths is a slow test
        monkeypatch.setattr(work, "MAX_STEPS", 1000)
    with pytest.raises(SceneError) as info:
        load_scene({"lattice": SHEET, "protocol": protocol})
    assert message in str(info.value)


def test_absurd_points_of_the_bulk_modulus_are_refused():
    with pytest.raises(SceneError, match=r"\[protocol\] n_points: 1e\+09 strains per route, "
                                         r"more than the 1000000 steps a run may take"):
        load_scene({"lattice": {"type": "equilateral", "periodic": True},
                    "protocol": {"type": "bulk-modulus", "n_points": 10**9}})


def test_every_protocol_with_its_defaults_is_far_from_the_limits():
    scenes = {"continuation": {"nodes": [5]}}
    for name in protocol_names():
        lattice = ({"type": "equilateral", "periodic": True} if name == "bulk-modulus"
                   else SHEET)
        scene = load_scene({"lattice": lattice,
                            "protocol": {"type": name, **scenes.get(name, {})}})
        w = protocol_work(scene, 16)
        assert 1 <= w.steps < 1e4 and 1 <= w.states < 1e4, name


def test_stored_states_count_in_the_memory_estimate():
    """A 100 x 100 sheet stepped 10^5 times keeps about 4 x 10^5 states of 10^4 nodes."""
    scene = load_scene({"lattice": {"type": "puckered", "size": 100},
                        "protocol": {"type": "hysteresis", "amplitude": 1, "step": 4e-5,
                                     "cycles": 1}})
    with pytest.raises(SceneError) as info:
        memory.check_scene(scene, limit=10e9)
    assert str(info.value).startswith(
        "[protocol] amplitude, step, cycles: the 4e+05 states the run keeps (10000 nodes "
        "each) need about 96.2 GB, more than the 10 GB available")
    memory.check_scene(load_scene({"lattice": {"type": "puckered", "size": 100},
                                   "protocol": {"type": "hysteresis"}}), limit=10e9)


def test_a_mesh_scene_is_counted_from_its_mesh():
    disk = Path(__file__).resolve().parents[2] / "meshes" / "disk.msh"
    scene = load_scene({"lattice": {"type": "mesh", "file": str(disk)}})
    assert memory.scene_nodes(scene)[0] == scene.mesh.n_nodes
    with pytest.raises(SceneError, match=r"\[lattice\] file: a mesh of \d+ nodes needs about"):
        memory.check_scene(scene, limit=1e6)
