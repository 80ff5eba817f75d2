"""Scene input whose work is bounded before it starts: node lists, scene files, protocol work."""

import os
import time
from pathlib import Path

import numpy as np
import pytest

from springfem.protocols.checks import node_list
from springfem.scene import SceneError, load_scene, schema

# -- node lists --------------------------------------------------------------------------


def test_a_million_node_indices_validate_in_linear_time():
    """10^6 distinct indices (a quadratic check takes hours); the work is ~0.1 s."""
    n = 10**6
    nodes = np.random.default_rng(0).permutation(n).tolist()
    t0 = time.perf_counter()
    assert node_list("[constraints] fixed", nodes, n) == nodes
    assert time.perf_counter() - t0 < 1.0  # well under a second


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
    ("0", "[constraints] fixed: expected a list of node indices, got '0'"),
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
