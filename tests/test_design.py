"""The lattice design search: candidates, what each shaping receives, resume, the comparison."""

import math

import numpy as np
import pytest

import springfem.reproduce.design as design_module
from springfem.commands.cli import main
from springfem.reproduce.design import FAMILIES, VALIDATION_SEED, candidates, design
from springfem.runs.store import StoreError


def test_candidates_are_a_latin_hypercube_in_the_box():
    budget = 16
    for family, space in FAMILIES.items():
        cs = candidates(family, budget, seed=3)
        assert cs == candidates(family, budget, seed=3)
        assert cs != candidates(family, budget, seed=4)
        for name, spec in space.items():
            values = np.array([c[name] for c in cs], dtype=float)
            if len(spec) == 3 and spec[2] in ("log", "lin"):
                lo, hi, kind = spec
                assert np.all((values >= lo * (1 - 1e-3)) & (values <= hi * (1 + 1e-3)))
                u = (np.log(values / lo) / np.log(hi / lo) if kind == "log"
                     else (values - lo) / (hi - lo))
                # one sample per stratum of the unit interval (rounding to 4 digits aside)
                strata = np.floor(np.clip(u, 0, 1 - 1e-12) * budget)
                assert len(set(strata.tolist())) >= budget - 1
            else:
                assert set(values.tolist()) <= set(spec)


def _fake_task(calls):
    def task(params):  # eta is smallest at scale 0.5, with a little seed noise
        calls.append(dict(params))
        if params["family"] == "pyramids":
            eta = abs(math.log(params["scale"] / 0.5)) + 1e-3 * (params["seed"] % 7)
        else:
            eta = 0.8 + 1e-3 * (params["seed"] % 5)
        return {"eta": eta, "converged": True, "nit": 1, "time_s": 0.0}
    return task


def test_every_setting_reaches_every_shaping_and_the_best_is_found(monkeypatch):
    calls = []
    monkeypatch.setattr(design_module, "design_task", _fake_task(calls))
    r = design("pyramids", 9, surface="sphere", curvature=0.2, realisations=3, budget=12,
               seed=1)
    assert {c["n"] for c in calls} == {9}
    assert {c["surface"] for c in calls} == {"sphere"}
    assert {c["curvature"] for c in calls} == {0.2} and all("angle" not in c for c in calls)
    # 12 candidates and 2 plain lattices x 3 seeds, then 2 validations x 3 new seeds
    assert len(calls) == (12 + 2) * 3 + 2 * 3
    search = [c["seed"] for c in calls[: 14 * 3]]
    assert set(search) == {0, 1, 2}
    assert {c["seed"] for c in calls[14 * 3:]} == set(range(VALIDATION_SEED,
                                                             VALIDATION_SEED + 3))
    scales = [c["scale"] for c in candidates("pyramids", 12, seed=1)]
    assert r["best"]["scale"] == min(scales, key=lambda s: abs(math.log(s / 0.5)))
    assert r["best_plain"]["family"] in ("random", "puckered")
    se = math.hypot(r["best"]["validated_se"], r["best_plain"]["validated_se"])
    assert r["difference_se"] == pytest.approx(
        (r["best_plain"]["validated_mean"] - r["best"]["validated_mean"]) / se)


def test_the_history_resumes_and_refuses_other_options(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(design_module, "design_task", _fake_task(calls))
    first = design("pyramids", 6, realisations=2, budget=3, out=tmp_path / "d")
    n_first = len(calls)
    again = design("pyramids", 6, realisations=2, budget=3, out=tmp_path / "d")
    assert len(calls) == n_first  # every evaluation read from the records
    assert again["best"] == first["best"]
    with pytest.raises(StoreError, match="different scene"):
        design("pyramids", 7, realisations=2, budget=3, out=tmp_path / "d")
    design("pyramids", 7, realisations=2, budget=3, out=tmp_path / "d", fresh=True)
    assert len(calls) == 2 * n_first


def test_a_real_search_shapes_sheets(tmp_path):
    r = design("pyramids", 4, realisations=2, budget=1, out=tmp_path / "d")
    for row in r["candidates"]:
        assert np.isfinite(row["eta_mean"]) and row["converged"] == 2
    assert (tmp_path / "d" / "manifest.json").is_file()


@pytest.mark.parametrize("argv", [
    ["design", "pyramids", "--n", "3"], ["design", "pyramids", "--realisations", "1"],
    ["design", "pyramids", "--surface", "sphere"], ["design", "hexagons"],
])
def test_bad_design_options_exit_2(argv):
    assert main(argv) == 2
