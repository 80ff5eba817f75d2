"""A sweep is counted before it is planned: too many combinations are refused unexpanded."""

import pytest

from springfem.commands.cli import main
from springfem.runs import sweep as sw
from springfem.scene import SceneError, dumps_toml

SMALL = {"lattice": {"type": "equilateral", "size": 3}}


def test_a_range_is_counted_not_expanded():
    key, values = sw.parse_param("lattice.seed=0:1000000000000000000000")
    assert key == "lattice.seed" and isinstance(values, range)
    assert sw.count_tasks({"lattice.seed": values, "start.seed": range(0, 10, 3)}) == 4 * 10**21
    assert sw.count_tasks({}) == 1
    assert sw.count_tasks({"a.b": [1, 2], "c.d": range(5, 0, -2)}) == 6


def test_too_many_combinations_are_refused_before_any_is_planned(monkeypatch):
    planned = []
    monkeypatch.setattr(sw, "load_scene", lambda *a, **k: planned.append(a))
    params = {"lattice.seed": sw.parse_param("lattice.seed=0:1000")[1],
              "start.seed": sw.parse_param("start.seed=0:1000")[1]}
    with pytest.raises(SceneError) as info:
        sw.plan(SMALL, params)
    assert str(info.value) == (
        "--param lattice.seed, start.seed: 1000 x 1000 = 1000000 combinations, more than the "
        "100000 tasks a sweep may have: sweep fewer values, or raise the limit with "
        "--max-tasks N")
    assert planned == []
    with pytest.raises(SceneError, match="more than the 999999 tasks"):
        sw.plan(SMALL, params, max_tasks=999_999)


def test_max_tasks_raises_and_lowers_the_limit(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text(dumps_toml(SMALL))
    argv = ["sweep", str(scene), "--scheduler", "none", "--param", "start.seed=0:3", "--out",
            str(tmp_path / "r"), "-q"]
    assert main([*argv, "--max-tasks", "2"]) == 2
    err = capsys.readouterr().err
    assert "--param start.seed: 3 combinations, more than the 2 tasks" in err
    assert not (tmp_path / "r").exists()
    assert main([*argv, "--max-tasks", "3"]) == 0
    assert "3 tasks: 0 already done, 3 run" in capsys.readouterr().out
    assert main([*argv, "--max-tasks", "0"]) == 2
    assert "--max-tasks: expected an integer >= 1, got 0" in capsys.readouterr().err


def test_a_billion_seeds_exit_2_at_once(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text(dumps_toml(SMALL))
    assert main(["sweep", str(scene), "--scheduler", "none", "--param",
                 "lattice.seed=0:1000000000", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert err == ("springfem: error: --param lattice.seed: 1000000000 combinations, more than "
                   "the 100000 tasks a sweep may have: sweep fewer values, or raise the limit "
                   "with --max-tasks N\n")


class _Counted(int):
    """An int that counts its comparisons (as a swept value in the manifest)."""

    compared = 0

    def __eq__(self, other):
        _Counted.compared += 1
        return int(self) == other

    __hash__ = int.__hash__


def test_resuming_a_large_sweep_merges_its_values_in_linear_time(tmp_path):
    """The manifest's values are merged with a set: on the order of one comparison each,
    not one per value already there (10^10 for a resumed sweep of 10^5 seeds)."""
    from springfem.runs.store import Store

    n = 2000
    values = [_Counted(i) for i in range(n)]
    store = Store.open(tmp_path / "r", SMALL, params={"start.seed": values})
    _Counted.compared = 0
    store._merge({"start.seed": values}, [])
    store.add_seeds({"start.seed": values})
    store.add_seeds({"start.seed": values})
    assert store.manifest["params"]["start.seed"] == list(range(n))
    assert store.manifest["seeds"]["start.seed"] == list(range(n))
    assert _Counted.compared < 10 * n


def test_a_deeply_nested_value_is_a_string_not_a_recursion_error():
    text = "[" * 1000 + "]" * 1000
    assert sw.parse_param(f"lattice.seed={text}") == ("lattice.seed", [text])
