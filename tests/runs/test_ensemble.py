"""Ensembles: tasks over parameter dicts through any executor, in order, and their statistics."""

import math
import pickle
import time
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

from springfem.reproduce.shaping import shape_task
from springfem.runs import ensemble


def _slow_square(params):
    time.sleep(0.02 * (4 - params["x"]))  # later tasks finish first
    return {"x2": params["x"] ** 2}


class _FutureExecutor:
    """Like a Dask client: ``map`` returns futures, completed here in reverse order."""

    def map(self, fn, iterable):
        items = list(iterable)
        futures = [Future() for _ in items]
        for f, p in reversed(list(zip(futures, items))):
            f.set_result(fn(p))
        return futures


def test_grid_is_the_cartesian_product_last_axis_fastest():
    g = ensemble.grid(n=[4, 6], seed=range(3))
    assert len(g) == 6
    assert g[1] == {"n": 4, "seed": 1} and g[3] == {"n": 6, "seed": 0}


@pytest.mark.parametrize("executor", [None, ThreadPoolExecutor(3), _FutureExecutor()])
def test_results_come_back_in_input_order(executor):
    params = ensemble.grid(x=[0, 1, 2, 3])
    done = []
    rows = ensemble.run(_slow_square, params, executor=executor,
                        callback=lambda k, n: done.append((k, n)))
    assert [r["x2"] for r in rows] == [0, 1, 4, 9]
    assert [r["x"] for r in rows] == [0, 1, 2, 3]  # parameters merged into each row
    assert done == [(1, 4), (2, 4), (3, 4), (4, 4)]
    bare = ensemble.run(_slow_square, params, executor=executor, merge=False)
    assert bare == [{"x2": x * x} for x in range(4)]


def test_a_process_pool_keeps_the_order():
    with ProcessPoolExecutor(2) as pool:
        rows = ensemble.run(_slow_square, ensemble.grid(x=[3, 0, 2, 1]), executor=pool)
    assert [r["x2"] for r in rows] == [9, 0, 4, 1]


@pytest.mark.slow
def test_a_real_task_and_its_result_survive_pickling():
    """What a process pool or a Dask worker does to shape_task, its params and its result."""
    params = {"sheet": "random", "n": 4, "lattice_seed": 1, "seed": 0}
    task, p = pickle.loads(pickle.dumps((shape_task, params)))
    assert task is shape_task
    result = task(p)
    back = pickle.loads(pickle.dumps(result))
    assert back["eta"] == result["eta"] == shape_task(params)["eta"]  # deterministic
    np.testing.assert_array_equal(back["_x"], result["_x"])
    assert back["_lattice"].n_springs == result["_lattice"].n_springs


def test_bad_params_and_bad_results_are_errors():
    with pytest.raises(ValueError, match=r"params\[1\]"):
        ensemble.run(_slow_square, [{"x": 1}, 2])
    with pytest.raises(ValueError, match="expected a dict"):
        ensemble.run(lambda p: 3.0, [{"x": 1}])


def test_stats_match_numpy_and_drop_nan():
    rng = np.random.default_rng(0)
    v = rng.normal(size=11)
    s = ensemble.stats(np.r_[v, np.nan])
    assert s["n"] == 11
    assert s["mean"] == pytest.approx(v.mean(), rel=1e-14)
    assert s["std"] == pytest.approx(v.std(ddof=1), rel=1e-14)
    assert s["se"] == pytest.approx(v.std(ddof=1) / math.sqrt(11), rel=1e-14)
    assert (s["min"], s["max"]) == (v.min(), v.max())
    one = ensemble.stats([2.5])
    assert one["mean"] == 2.5 and math.isnan(one["se"]) and math.isnan(one["std"])
    assert ensemble.stats([])["n"] == 0 and math.isnan(ensemble.stats([])["mean"])


def test_summarise_groups_in_order_of_first_appearance():
    rows = [{"sheet": s, "n": n, "eta": e} for s, n, e in
            [("b", 4, 1.0), ("a", 4, 2.0), ("b", 4, 3.0), ("b", 6, 5.0), ("a", 4, float("nan"))]]
    out = ensemble.summarise(rows, by=["sheet", "n"], values=["eta"])
    assert [(g["sheet"], g["n"], g["count"]) for g in out] == [("b", 4, 2), ("a", 4, 2),
                                                               ("b", 6, 1)]
    assert out[0]["eta_mean"] == 2.0 and out[0]["eta_std"] == pytest.approx(math.sqrt(2))
    assert out[1]["eta_mean"] == 2.0 and math.isnan(out[1]["eta_se"])  # NaN left out
    with pytest.raises(ValueError, match="no key"):
        ensemble.summarise(rows, by=["sheet"], values=["energy"])


def test_a_stored_ensemble_runs_only_the_tasks_it_does_not_hold(tmp_path):
    from springfem.runs.store import Store

    ran = []

    def task(params):
        ran.append(params["x"])
        return {"x2": params["x"] ** 2, "half": params["x"] / 2, "none": None,
                "nan": float("nan"), "time_s": 0.5}

    params = ensemble.grid(x=[0, 1, 2, 3], label=["a"])
    store = Store.open(tmp_path / "runs", {"test": "ensemble"})
    first = ensemble.run(task, params, store=store)
    assert ran == [0, 1, 2, 3]
    done = []
    again = ensemble.run(task, params, store=store, callback=lambda k, n: done.append((k, n)))
    assert ran == [0, 1, 2, 3] and done == [(4, 4)]  # nothing ran again
    for a, b in zip(first, again):
        assert a.keys() == b.keys() and math.isnan(b["nan"]) and b["none"] is None
        assert {k: v for k, v in a.items() if k != "nan"} == \
            {k: v for k, v in b.items() if k != "nan"}
    # a record removed (a run stopped before that task finished): only that task runs
    from springfem.runs.store import task_id

    (tmp_path / "runs" / "records" / f"{task_id(params[2])}.parquet").unlink()
    more = ensemble.run(task, params + [{"x": 9, "label": "a"}], store=store)
    assert ran == [0, 1, 2, 3, 2, 9] and [r["x2"] for r in more] == [0, 1, 4, 9, 81]
    store.close()
