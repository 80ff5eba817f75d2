"""`springfem reproduce` in --quick form: the study's physics, and files that agree."""

import contextlib
import io
import math
from pathlib import Path

import numpy as np
import pytest

from springfem.commands import cli
from springfem.protocols.hysteresis import loop_area
from springfem.reproduce import run_experiment
from springfem.reproduce._report import read_csv


def _cli(*argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main(list(argv))
    return status, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def variants(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    status, text, err = _cli("reproduce", "puckered-variants", "--quick", "--out", str(out),
                             "--quiet")
    assert status == 0, err
    return out / "puckered-variants", text


@pytest.mark.slow
def test_all_equal_springs_back_and_three_lengths_keep_the_cylinder(variants):
    folder, _ = variants
    summary = {r["sheet"]: r for r in read_csv(folder / "puckered-variants-summary.csv")}
    assert summary["puckered_equal"]["eta_mean"] > 0.8
    assert summary["puckered"]["eta_mean"] < 0.5 * summary["puckered_equal"]["eta_mean"]


@pytest.mark.slow
def test_csv_summary_and_printed_table_agree_with_the_rows(variants):
    folder, text = variants
    rows = read_csv(folder / "puckered-variants.csv")
    summary = read_csv(folder / "puckered-variants-summary.csv")
    assert sum(s["count"] for s in summary) == len(rows)
    for s in summary:
        eta = [r["eta"] for r in rows if r["sheet"] == s["sheet"]]
        assert s["eta_mean"] == pytest.approx(np.mean(eta), rel=1e-12)
        assert s["eta_min"] == min(eta) and s["eta_max"] == max(eta)
        assert f"| {s['eta_mean']:.4g} |" in text  # the printed table shows the same mean
    assert "wall time" in text
    assert (folder / "puckered-variants.md").read_text().strip() == text.strip()
    assert (folder / "puckered-variants.png").stat().st_size > 0
    assert len(list((folder / "vtu").glob("*.vtm"))) == 3  # surface + springs each


@pytest.mark.slow
def test_equilateral_sheet_has_no_hysteresis_loop(tmp_path):
    report = run_experiment("hysteresis", tmp_path, quick=True)
    control = next(r for r in report.rows if r["sheet"] == "equilateral")
    # flat to within the stopping test's slack along the softest bending mode, sqrt(n) gtol /
    # lambda_min (a few 1e-4 a on these sheets, tests/test_hysteresis.py), not exactly
    assert control["loop_area"] < 1e-4 and control["z_range"] < 1e-4
    assert control["n_jumps"] == 0
    # The loop CSV reproduces the reported areas (one cycle each in --quick).
    loops = read_csv(tmp_path / "hysteresis" / "hysteresis-loops.csv")
    for r in report.rows:
        curve = [c for c in loops if c["sheet"] == r["sheet"]]
        area = loop_area([c["z_mid"] for c in curve], [c["z_avg"] for c in curve])
        assert area == pytest.approx(r["loop_area"], rel=1e-9, abs=1e-12)
    pvd = Path(tmp_path / "hysteresis" / "hysteresis.pvd")
    assert pvd.exists() and len(list(pvd.parent.glob("hysteresis_*[0-9].vtu"))) == len(curve)


@pytest.mark.slow
def test_every_apex_of_a_flat_puckered_sheet_is_bistable_and_no_saddle(tmp_path):
    report = run_experiment("bistability", tmp_path, quick=True)
    flat = next(r for r in report.rows if r["part"] == "puckered flat")
    apex, bistable, deficit = flat["_apex"], flat["_bistable"], flat["_deficit"]
    assert apex.sum() == flat["n_apex"] > 0
    assert bistable[apex].all()
    assert not bistable[deficit < 0].any()
    assert np.all(deficit[apex] > 0)
    # The per-node CSV holds the same counts as the per-sheet rows.
    nodes = read_csv(tmp_path / "bistability" / "bistability-nodes.csv")
    for r in report.rows:
        mine = [c for c in nodes if c["part"] == r["part"]
                and (r["part"] != "random" or c["lattice_seed"] == r["lattice_seed"])]
        assert len(mine) == r["n_surveyed"]
        assert sum(c["bistable"] for c in mine) == r["n_bistable"]


def test_bulk_modulus_of_isotropic_cells_matches_closed_forms(tmp_path):
    report = run_experiment("bulk-modulus", tmp_path, quick=True)
    rows = {r["cell"]: r for r in report.rows}
    for name, exact in (("equilateral", math.sqrt(3) / 2),
                        ("symmetric puckered (a_m = a_l = 1.1)", math.sqrt(3) / 6)):
        assert rows[name]["K_strain"] == pytest.approx(exact, rel=1e-4)
        assert rows[name]["K_pressure"] == pytest.approx(exact, rel=1e-4)
    unrot = rows["unrotated puckered 1.05 / 1.15"]
    assert unrot["K_strain"] == pytest.approx(unrot["K_pressure"], rel=1e-4)


def test_bad_command_lines_exit_2():
    assert _cli("reproduce", "no-such-experiment")[0] == 2
    status, _, err = _cli("reproduce", "floppy", "--workers", "0")
    assert status == 2 and "--workers" in err


@pytest.mark.slow
def test_ensembles_on_a_local_dask_cluster_equal_the_serial_run(tmp_path):
    rows = {}
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        with contextlib.redirect_stdout(io.StringIO()):
            status = cli.main(["reproduce", "random-ensemble", "--quick", "--quiet",
                               "--workers", str(workers), "--out", str(out)])
        assert status == 0
        csv = next(p for p in (out / "random-ensemble").glob("*.csv")
                   if not p.name.endswith("summary.csv"))
        rows[workers] = [{k: v for k, v in r.items() if k != "time_s"} for r in read_csv(csv)]
    assert len(rows[1]) > 1 and rows[1] == rows[2]


@pytest.mark.slow
def test_doc_holds_the_printed_tables_and_links_the_copied_figures(tmp_path):
    doc = tmp_path / "docs" / "reproduce.md"
    status, text, err = _cli("reproduce", "puckered-variants", "--quick", "--quiet",
                             "--out", str(tmp_path / "out"), "--png-dir",
                             str(tmp_path / "docs" / "img"), "--doc", str(doc))
    assert status == 0, err
    body = doc.read_text()
    table = [line for line in text.splitlines() if line.startswith("|")]
    assert table and all(line in body for line in table)
    links = [line.split("](")[1].rstrip(")") for line in body.splitlines()
             if line.startswith("![")]
    assert links and all((doc.parent / link).is_file() for link in links)
    assert "load average" in body and "issue" not in body.lower()
