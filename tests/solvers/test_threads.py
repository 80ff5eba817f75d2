import numpy as np
import pytest
from threadpoolctl import threadpool_info

import springfem
from springfem.solvers import threads


def _blas_threads():
    return {i["filepath"]: i["num_threads"] for i in threadpool_info()
            if i["user_api"] == "blas"}


def test_small_problems_run_on_one_blas_thread_and_restore_it(monkeypatch):
    monkeypatch.delenv("SPRINGFEM_BLAS_THREADS", raising=False)
    assert threads.threads_for(300) == 1 and threads.threads_for(10**6) is None
    before = _blas_threads()
    seen = []
    lat = springfem.lattices.random(5, 5, seed=0)
    springfem.relax(springfem.Model(lat), lat.points,
                    callback=lambda r: seen.append(set(_blas_threads().values())))
    assert seen and all(s == {1} for s in seen)
    assert _blas_threads() == before


def test_environment_sets_the_count(monkeypatch):
    monkeypatch.setenv("SPRINGFEM_BLAS_THREADS", "3")
    assert threads.threads_for(10) == 3 and threads.threads_for(10**7) == 3
    for bad in ("0", "two"):
        monkeypatch.setenv("SPRINGFEM_BLAS_THREADS", bad)
        with pytest.raises(ValueError, match="SPRINGFEM_BLAS_THREADS"):
            threads.threads_for(10)


def test_result_does_not_depend_on_the_thread_count(monkeypatch):
    lat = springfem.lattices.random(6, 6, seed=3)
    model = springfem.Model(lat, bending="paper")
    x0 = lat.points + 1e-3 * np.random.default_rng(0).standard_normal(lat.points.shape)
    out = []
    for n in ("1", "2"):
        monkeypatch.setenv("SPRINGFEM_BLAS_THREADS", n)
        out.append(springfem.relax(model, x0))
    assert out[0].nit == out[1].nit
    np.testing.assert_allclose(out[0].x, out[1].x, atol=1e-9)
