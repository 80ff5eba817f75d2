"""``springfem bench scaling``: per-ordering factorisations in limited subprocesses."""

import json

import numpy as np
import pytest

from springfem.bench import scaling
from springfem.commands.cli import main
from springfem.solvers import linalg

pytestmark = pytest.mark.skipif(not linalg.have_cholmod(), reason="needs CHOLMOD")


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("scaling")
    status = main(["bench", "scaling", "--sizes", "10", "--orderings", "default", "amd",
                   "natural", "--modes", "supernodal", "--out", str(out), "--no-plots"])
    return status, out, json.loads((out / "scaling.json").read_text())["rows"]


@pytest.mark.slow
def test_every_ordering_factorises_the_same_matrix(small):
    status, _, rows = small
    assert status == 0
    assert [r["ordering"] for r in rows] == ["default", "amd", "natural"]
    assert all(r["status"] == "ok" for r in rows)
    assert len({r["nnz_A"] for r in rows}) == 1  # one matrix, shared through the cache
    for r in rows:
        assert r["residual"] < 1e-10  # the factor solves the system
        assert r["nnz_L"] >= (r["nnz_A"] + r["unknowns"]) // 2  # L holds A's lower triangle


def test_default_ordering_is_identified(small):
    _, _, rows = small
    by = {r["ordering"]: r for r in rows}
    picked = by["default"]["picked"]
    assert picked != "?"
    # the same permutation gives the same fill
    assert by["default"]["nnz_L"] == by[picked.split("=")[0]]["nnz_L"]
    # a 10 x 10 sheet in natural (row by row) order fills more than a fill-reducing one
    assert by["natural"]["nnz_L"] > by["amd"]["nnz_L"]


def test_memory_limit_is_reported_not_raised(tmp_path):
    assert main(["bench", "scaling", "--sizes", "4", "--orderings", "amd", "--modes",
                 "supernodal", "--mem-gb", "0.05", "--out", str(tmp_path), "--no-plots"]) == 0
    (row,) = json.loads((tmp_path / "scaling.json").read_text())["rows"]
    assert row["status"] != "ok"


def test_fit_exponent():
    n = np.array([1e2, 1e3, 1e4, 1e5])
    assert scaling.fit_exponent(n, 3.0 * n**1.5) == pytest.approx(1.5)
    assert scaling.fit_exponent(n, [1.0, None, None, None]) is None


def test_bad_input(tmp_path):
    assert main(["bench", "scaling", "--sizes", "1", "--out", str(tmp_path)]) == 2
