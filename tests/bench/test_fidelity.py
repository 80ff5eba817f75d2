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
