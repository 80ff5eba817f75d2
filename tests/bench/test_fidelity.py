"""The gradient flow ends where a tight BDF integration of the same flow ends (a small
version of ``springfem bench fidelity``)."""

import numpy as np
import pytest

from springfem.bench import fidelity as F
from springfem.solvers.methods import METHODS

DEFAULT_SCHEME = METHODS["flow"].option("scheme").default


@pytest.fixture(scope="module")
def basin_jump():
    """Random 8 x 8 flat start with paper bending, seed 8: tol = 1e-3 leaves its basin."""
    model, x0 = F.setup("random flat paper", 8)
    return model, x0, F.reference(model, x0)


@pytest.mark.slow
def test_reference_ends_at_a_minimum(basin_jump):
    model, _, ref = basin_jump
    assert ref["minimum"]
    assert np.max(np.abs(model.gradient(ref["x"]))) <= F.POLISH_GTOL


@pytest.mark.slow
def test_default_flow_ends_in_the_reference_minimum_and_a_loose_euler_one_does_not(basin_jump):
    model, x0, ref = basin_jump
    assert F.flow_run(model, x0, None, ref["x"], DEFAULT_SCHEME)["same"]
    assert F.flow_run(model, x0, 1e-5, ref["x"], "euler")["same"]
    loose = F.flow_run(model, x0, 1e-3, ref["x"], "euler")
    assert loose["rmsd"] > 1e-2  # another minimum, not a round-off difference


@pytest.mark.slow
@pytest.mark.parametrize("name", ["random shaped", "puckered flat paper"])
def test_default_tol_on_shaped_and_puckered_starts(name):
    model, x0 = F.setup(name, 1)
    ref = F.reference(model, x0)
    assert ref["minimum"] and F.flow_run(model, x0, None, ref["x"], DEFAULT_SCHEME)["same"]


@pytest.mark.slow
def test_floppy_sheet_drifts_along_its_zero_energy_valley_in_proportion_to_tol():
    # Without bending or edge springs the relaxed random sheet has a continuum of
    # zero-energy states: the end point moves with the integration error, ~ linearly in tol.
    model, x0 = F.setup("random flat", 0)
    ref = F.reference(model, x0)
    for scheme, coarse_tol, fine_tol in (("euler", 1e-3, 1e-5), (DEFAULT_SCHEME, 1e-2, 1e-4)):
        coarse = F.flow_run(model, x0, coarse_tol, ref["x"], scheme)["rmsd"]
        fine = F.flow_run(model, x0, fine_tol, ref["x"], scheme)["rmsd"]
        assert coarse > 1e-5
        assert fine < coarse / 20


def test_chosen_tol_is_the_loosest_that_passes_everywhere():
    rows = [{"ensemble": "a", "tol": 1e-3, "count": 3, "same": 3},
            {"ensemble": "b", "tol": 1e-3, "count": 3, "same": 2},
            {"ensemble": "b", "tol": 1e-4, "count": 3, "same": 3}]
    assert F.chosen_tol(rows) == 1e-4
    assert F.chosen_tol(rows[:2]) is None
    floppy = [{"ensemble": F.FLOPPY[0], "tol": 1e-3, "count": 3, "same": 0}]
    assert F.chosen_tol(rows + floppy) == 1e-4  # no isolated minimum: no say
    other = [dict(r, scheme="euler", same=0) for r in rows]
    assert F.chosen_tol(rows + other, DEFAULT_SCHEME) == 1e-4
    assert F.chosen_tol(rows + other, "euler") is None


def test_references_are_kept_and_reused(tmp_path, monkeypatch):
    model, x0 = F.setup("random flat", 0)
    computed = []
    fake = {"x": np.asarray(x0), "minimum": True, "t": 1.0, "nlu": 3, "time_s": 0.5}
    monkeypatch.setattr(F, "reference", lambda m, x: computed.append(1) or fake)
    path = tmp_path / "refs" / "r.npz"
    first = F.cached_reference(model, x0, path)
    second = F.cached_reference(model, x0, path)
    assert len(computed) == 1 and path.exists()
    assert np.array_equal(first["x"], second["x"]) and second["nlu"] == 3


def _rows():
    """Rows as a run writes them: ensemble "a" at two tolerances, seeds 0..2."""
    same = {1e-2: (True, False, False), 1e-3: (True, True, True)}
    return [{"ensemble": "a", "scheme": "rodas4", "seed": k, "tol": tol, "rmsd": 0.0,
             "same": same[tol][k], "nfactor": 10 * k + (5 if tol == 1e-3 else 1), "nflow": 1,
             "nreject": 0, "nit": 1, "time_s": 0.5 * k, "ref_minimum": True,
             "ref_time_s": 1.0, "ref_nlu": 3}
            for tol in (1e-2, 1e-3) for k in range(3)]


def test_cost_curves_give_fraction_and_mean_cost_loose_to_tight():
    c = F.cost_curves(F._summary(_rows()))[("a", "rodas4")]
    assert np.array_equal(c["tol"], [1e-2, 1e-3])
    assert np.allclose(c["same"], [1 / 3, 1.0])
    assert np.allclose(c["nfactor"], [(1 + 11 + 21) / 3, (5 + 15 + 25) / 3])
    assert np.allclose(c["time_s"], [0.5, 0.5]) and np.array_equal(c["count"], [3, 3])


def test_plot_reads_a_written_csv_and_rejects_a_missing_one(tmp_path, capsys):
    import csv

    from springfem.commands.cli import main

    path = tmp_path / "fidelity.csv"
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, F.COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(_rows())
    back = F.read_rows(path)
    assert back[1]["same"] is False and back[3]["same"] is True
    assert back[4]["nfactor"] == 15 and back[4]["tol"] == 1e-3
    assert F._summary(back) == F._summary(_rows())
    assert main(["bench", "fidelity", "--plot", str(path), "--out", str(tmp_path)]) == 0
    assert (tmp_path / "fidelity.png").stat().st_size > 0
    assert main(["bench", "fidelity", "--plot", str(tmp_path / "none.csv"),
                 "--out", str(tmp_path)]) == 2
    assert "--plot" in capsys.readouterr().err
