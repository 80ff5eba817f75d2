"""Sweeps on Dask: parameters, a 2-worker LocalCluster on loopback against serial runs."""

import operator

import numpy as np
import pytest

import springfem
from springfem.cli import main
from springfem.protocols.bistability import survey
from springfem.protocols.shape import relaxed_flat
from springfem.scene import SceneError, dumps_toml, load_scene
from springfem.store import TIMING_FIELDS, Store
from springfem.sweep import DaskExecutor, apply_params, expand, parse_param

SCENE = {"lattice": {"type": "random", "rows": 8, "cols": 8},
         "energy": {"bending": "paper", "edge_springs": 0.1},
         "output": {"vtu": "relaxed.vtu"}}


@pytest.fixture(scope="module")
def cluster():
    """One 2-worker LocalCluster on 127.0.0.1 for the whole module."""
    with DaskExecutor("local", workers=2) as executor:
        yield executor


def comparable(store):
    return {r["task"]: {k: v for k, v in r.items() if k not in TIMING_FIELDS}
            for r in store.records()}


@pytest.mark.parametrize(("text", "key", "values"), [
    ("lattice.seed=0:5", "lattice.seed", [0, 1, 2, 3, 4]),
    ("lattice.seed=2:9:3", "lattice.seed", [2, 5, 8]),
    ("lattice.size=4,6,8", "lattice.size", [4, 6, 8]),
    ("lattice.size=6", "lattice.size", [6]),
    ("energy.C=1e-3,0.5", "energy.C", [1e-3, 0.5]),
    ("lattice.rotate=true,false", "lattice.rotate", [True, False]),
    ("energy.bending=paper,dihedral", "energy.bending", ["paper", "dihedral"]),
    ("loads.radial.strength=0.1", "loads.radial.strength", [0.1]),
])
def test_parse_param(text, key, values):
    assert parse_param(text) == (key, values)


@pytest.mark.parametrize(("text", "message"), [
    ("lattice.seed", "expected TABLE.KEY=VALUES"),
    ("seed=0:3", "expected TABLE.KEY=VALUES"),
    ("lattis.seed=0:3", "unknown table 'lattis'"),
    ("lattice.seed=3:3", "is empty"),
    ("lattice.seed=0:4:0", "must not be 0"),
    ("lattice.seed=0.5:4", "with integers"),
    ("lattice.size=4,,6", "empty value"),
])
def test_parse_param_rejects(text, message):
    with pytest.raises(SceneError, match=message):
        parse_param(text)


def test_expand_is_the_product_with_the_first_parameter_slowest():
    tasks = expand({"lattice.size": [4, 6, 8], "lattice.seed": list(range(5))})
    assert len(tasks) == 15 and len({tuple(t.values()) for t in tasks}) == 15
    assert [t["lattice.size"] for t in tasks[:6]] == [4] * 5 + [6]
    assert expand({}) == [{}]


def test_size_shorthand_and_swept_values_override_the_scene():
    assert load_scene({"lattice": {"size": 5}})["lattice"]["rows"] == 5
    assert load_scene({"lattice": {"size": 5}})["lattice"]["cols"] == 5
    scene = apply_params(SCENE, {"lattice.size": 4, "start.seed": 2})
    resolved = load_scene(scene)
    assert (resolved["lattice"]["rows"], resolved["lattice"]["cols"]) == (4, 4)
    assert resolved["start"]["seed"] == 2 and SCENE["lattice"]["rows"] == 8  # a copy
    resolved = load_scene(apply_params({"lattice": {"size": 5}}, {"lattice.rows": 3}))
    assert (resolved["lattice"]["rows"], resolved["lattice"]["cols"]) == (3, 5)


def test_executor_map_keeps_input_order(cluster):
    assert cluster.n_workers == 2
    assert list(cluster.map(operator.neg, range(40))) == [-i for i in range(40)]
    assert list(cluster.map(operator.add, [1, 2], [10, 20])) == [11, 22]


def test_local_cluster_sweep_equals_the_serial_sweep_record_for_record(cluster, tmp_path,
                                                                       capsys):
    """Through the CLI: the module's 2-worker cluster by its address, then serially."""
    path = tmp_path / "scene.toml"
    path.write_text(dumps_toml(SCENE))
    params = ["--param", "lattice.seed=0:3", "--param", "lattice.size=4,5"]
    address = cluster.client.scheduler.address
    assert address.startswith("tcp://127.0.0.1:")
    assert main(["sweep", str(path), *params, "--scheduler", address, "--out",
                 str(tmp_path / "dask"), "-q"]) == 0
    assert main(["sweep", str(path), *params, "--scheduler", "none", "--out",
                 str(tmp_path / "serial"), "-q"]) == 0
    out = capsys.readouterr().out
    assert "6 tasks: 0 already done, 6 run, 0 failed" in out
    dask, serial = Store.read(tmp_path / "dask"), Store.read(tmp_path / "serial")
    assert len(comparable(dask)) == 6
    assert comparable(dask) == comparable(serial)
    for tid in comparable(serial):  # the VTU files too, byte for byte
        a, b = (s.task_dir(tid) / "relaxed.vtu" for s in (dask, serial))
        assert a.read_bytes() == b.read_bytes()
    hosts = {r["host"] for r in dask.records()}
    assert len(hosts) == 1  # loopback: every worker is this machine
    # A re-run skips everything; a longer range runs only the new tasks.
    assert main(["sweep", str(path), "--param", "lattice.seed=0:4", "--param",
                 "lattice.size=4,5", "--scheduler", "none", "--out",
                 str(tmp_path / "serial"), "-q"]) == 0
    assert "8 tasks: 6 already done, 2 run, 0 failed" in capsys.readouterr().out


def test_bistability_survey_on_the_cluster_equals_the_serial_survey(cluster):
    lat, model, res = relaxed_flat(springfem.lattices.puckered(5, 5), bending=None)
    serial = survey(model, res.x, trials=5)
    parallel = survey(model, res.x, trials=5, executor=cluster)
    assert serial["n_bistable"] > 0
    for key in ("bistable", "other_energy", "other_position", "displacement",
                "relax_converged", "local_position", "trials_used"):
        np.testing.assert_array_equal(parallel[key], serial[key], err_msg=key)


def test_ensemble_run_accepts_the_dask_executor(cluster):
    """springfem.ensemble.run (the reproduce ensembles) maps through the same executor."""
    from springfem import ensemble
    from springfem.scene import run_scene

    scenes = [load_scene({"lattice": {"type": "random", "size": 4, "seed": s}})
              for s in range(4)]
    serial = ensemble.run(run_scene, scenes, merge=False)
    parallel = ensemble.run(run_scene, scenes, executor=cluster, merge=False)
    assert [r["energy"] for r in parallel] == [r["energy"] for r in serial]
    assert len({r["energy"] for r in serial}) == 4  # four different sheets, in input order
