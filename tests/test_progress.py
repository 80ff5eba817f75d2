"""Progress and messages: bar totals, plain lines off a terminal, --quiet, logging.

Nothing here reads the clock: plain lines are counted in steps, and the elapsed times they
print are never compared.
"""

from __future__ import annotations

import io
import logging
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import springfem
from springfem import progress
from springfem.analysis.eigenmodes import eigenmodes
from springfem.commands._common import messages
from springfem.commands.cli import main
from springfem.protocols.bistability import survey
from springfem.protocols.hysteresis import hysteresis
from springfem.protocols.springback import springback
from springfem.runs.sweep import stored_run
from springfem.scene import dumps_toml
from springfem.solvers.starts import relaxed_flat

ROOT = Path(__file__).resolve().parents[1]
SCENE = {"lattice": {"type": "random", "size": 5}, "energy": {"bending": "paper"}}


class FakeTTY(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture
def bars(monkeypatch):
    """Every stage opened, as (name, total, steps counted at its end)."""
    seen = []

    class Recorded(progress.Stage):
        def close(self):
            seen.append((self.name, self.total, self.n))
            super().close()

    monkeypatch.setattr(progress, "Stage", Recorded)
    return seen


def _heads(text):
    """The first field of every plain line (what is counted, without the times)."""
    return [line.split("  ")[0] for line in text.splitlines()]


# -- the stages themselves ---------------------------------------------------------------


def test_a_known_total_writes_a_line_per_tenth_and_one_at_the_end():
    log = io.StringIO()
    with progress.stage("steps", total=25, progress=log, unit="step") as bar:
        for _ in range(25):
            bar.update()
    every = math.ceil(25 / progress.LINES)  # 3: lines at 3, 6, ..., 24, then 25
    expected = [f"steps: {n}/25 ({100 * n / 25:.0f}%)" for n in range(every, 25, every)]
    assert _heads(log.getvalue()) == expected + ["steps: 25/25 (100%)"]
    assert "ETA" in log.getvalue().splitlines()[0] and "ETA" not in log.getvalue().splitlines()[-1]


def test_an_unknown_total_writes_a_line_every_so_many_iterations_and_the_end():
    log = io.StringIO()
    with progress.stage("relax", progress=log, limit=500) as bar:
        for nit in range(1, 2 * progress.EVERY + 8):
            bar.status(nit, E=1.0, g=0.5)
    n = 2 * progress.EVERY + 7
    assert _heads(log.getvalue()) == [f"relax: it {progress.EVERY} (max 500)",
                                      f"relax: it {2 * progress.EVERY} (max 500)",
                                      f"relax: it {n} (max 500), done"]
    assert "E = 1.0000000000e+00  |g|max = 5.000e-01" in log.getvalue()


def test_nothing_is_shown_unless_asked_and_showing_false_silences_a_block(capsys):
    with progress.stage("quiet", total=3) as bar:
        bar.update(3)
    assert not bar.shown and bar.n == 3
    log = io.StringIO()
    with progress.showing(log):
        with progress.showing(False), progress.stage("hidden", total=2) as bar:
            bar.update(2)
        with progress.stage("shown", total=2) as bar:
            bar.update(2)
    assert _heads(log.getvalue()) == ["shown: 2/2 (100%)"]  # one update of 2: one line
    assert capsys.readouterr().err == ""
    with pytest.raises(TypeError, match="progress must be None, True, False or a stream"):
        with progress.stage("bad", progress="yes"):
            pass


def test_off_a_terminal_only_the_outermost_stage_writes():
    lat = springfem.lattices.random(4, 4)
    log = io.StringIO()
    with progress.stage("outer", total=2, progress=log) as bar:
        for _ in range(2):
            springfem.relax(springfem.Model(lat), lat.points * 1.02)  # inherits: at depth 1
            bar.update()
    assert _heads(log.getvalue()) == ["outer: 1/2 (50%)", "outer: 2/2 (100%)"]
    log = io.StringIO()
    with progress.stage("silent", total=1):  # not shown: what is inside is outermost
        springfem.relax(springfem.Model(lat), lat.points * 1.02, progress=log)
    assert _heads(log.getvalue())[-1].startswith("relax: it ")


def test_on_a_terminal_a_tqdm_bar_shows_the_name_the_total_and_the_eta():
    tty = FakeTTY()
    with progress.stage("steps", total=3, progress=tty, unit="step") as bar:
        for _ in range(3):
            bar.update(1, load=0.5)
    text = tty.getvalue()
    assert "steps: 100%" in text and "3/3 [" in text and "<00:00" in text  # elapsed<ETA
    assert "load = 0.5" in text and text.endswith("\n")


def test_a_phase_is_announced_before_it_runs():
    log = io.StringIO()
    with progress.stage("modes", total=2, progress=log, unit="phase") as bar:
        bar.phase("first")
        assert _heads(log.getvalue()) == ["modes: 0/2 (0%)"]  # written before the work
        bar.update()
        bar.phase("second")
        bar.update()
    lines = log.getvalue().splitlines()
    assert [line.split("  ")[1] for line in lines[:2]] == ["first", "second"]
    assert _heads(log.getvalue())[-1] == "modes: 2/2 (100%)" and len(lines) == 3


# -- progress= in the Python API ---------------------------------------------------------


def test_relax_with_progress_true_names_its_stage_on_stderr(capsys):
    lat = springfem.lattices.random(5, 5)
    res = springfem.relax(springfem.Model(lat), lat.points * 1.05, progress=True)
    err = capsys.readouterr().err
    assert err.splitlines()[-1].startswith(f"relax: it {res.nit} (max ")
    assert ", done" in err.splitlines()[-1]
    springfem.relax(springfem.Model(lat), lat.points * 1.05)  # the default: silent
    assert capsys.readouterr().err == ""


def test_eigenmodes_with_progress_names_its_phases_in_order():
    lat = springfem.lattices.equilateral(4, 4)
    log = io.StringIO()
    eigenmodes(springfem.Model(lat), lat.points, k=5, progress=log)
    phases = [line.split("  ")[1] for line in log.getvalue().splitlines()[:4]]
    assert phases == ["Hessian of 16 nodes", "largest eigenvalue", "rigid motions",
                      "5 lowest eigenpairs of 48 unknowns"]
    assert all(line.startswith("modes: ") for line in log.getvalue().splitlines())


def test_the_hysteresis_bar_counts_the_protocols_steps(bars):
    lat, model, res = relaxed_flat(springfem.lattices.random(5, 5), bending="paper")
    r = hysteresis(model, res.x, amplitude=0.5, step=0.25, cycles=1, method="newton",
                   progress=io.StringIO())
    # docs: M = 4 n cycles + 1 records, n = amplitude / step; one step each
    (name, total, done), = [b for b in bars if b[0] == "hysteresis"]
    assert total == done == 4 * 2 * 1 + 1 == len(r["z_mid"])


def test_the_springback_bar_counts_its_strengths_and_shows_each(bars):
    lat = springfem.lattices.equilateral(5, 5)
    p, R = lat.points, 2.0  # the sheet rolled onto a cylinder about x
    x = np.column_stack([p[:, 0], R * np.sin(p[:, 1] / R), R * np.cos(p[:, 1] / R)])
    log = io.StringIO()
    out = springback(springfem.Model(lat, bending="paper"), x, strengths=[1e-4, 1e-3, 1e-2],
                     method="newton", progress=log)
    (name, total, done), = [b for b in bars if b[0] == "springback"]
    assert total == done == 3 == len(out["steps"])
    assert _heads(log.getvalue()) == ["springback: 1/3 (33%)", "springback: 2/3 (67%)",
                                      "springback: 3/3 (100%)"]
    assert "strength = 0.001  residual = " in log.getvalue()


def test_the_survey_bar_counts_its_whole_sheet_relaxations(bars):
    lat, model, res = relaxed_flat(springfem.lattices.puckered(5, 5), bending=None)
    out = survey(model, res.x, progress=io.StringIO())
    (name, total, done), = [b for b in bars if b[0] == "bistability"]
    assert total == done == out["n_found"] == int(np.sum(out["local_found"])) > 0


# -- the command line --------------------------------------------------------------------


def _scene(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(dumps_toml(SCENE))
    return str(path)


def test_the_cli_prints_plain_progress_lines_off_a_terminal_and_nothing_quiet(tmp_path, capsys):
    scene = _scene(tmp_path)
    assert main(["run", scene, "--json"]) == 0
    err = capsys.readouterr().err
    assert err and all(line.startswith("relax: it ") for line in err.splitlines())
    assert main(["run", scene, "--json", "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_a_piped_cli_run_writes_plain_lines_not_carriage_returns(tmp_path):
    done = subprocess.run([sys.executable, "-m", "springfem", "run", _scene(tmp_path)],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stderr
    assert "\r" not in done.stderr and done.stderr.splitlines()[-1].startswith("relax: it ")
    assert "lattice" in done.stdout  # the summary stays on stdout


# -- messages through logging ------------------------------------------------------------


def test_a_stored_run_says_it_is_done_through_the_springfem_logger(tmp_path, caplog):
    run = stored_run(tmp_path / "res", SCENE)
    run(SCENE, out_dir=tmp_path / "files")
    with caplog.at_level(logging.INFO, logger="springfem"):
        run(SCENE, out_dir=tmp_path / "files")
    (record,) = [r for r in caplog.records if "already done" in r.getMessage()]
    assert record.name == "springfem.runs.sweep" and record.levelno == logging.INFO


def test_the_cli_shows_the_loggers_records_as_its_own_lines(capsys):
    log = logging.getLogger("springfem.test")
    with messages():
        log.info("a note")
        log.warning("a doubt")
    with messages(quiet=True):
        log.info("hidden")
        log.warning("still said")
    assert capsys.readouterr().err.splitlines() == [
        "springfem: a note", "springfem: warning: a doubt", "springfem: warning: still said"]
    assert not any(isinstance(h, logging.Handler) and type(h).__name__ == "_Lines"
                   for h in logging.getLogger("springfem").handlers)  # removed after


@pytest.fixture
def kernel(monkeypatch):
    """A Jupyter kernel as springfem and tqdm see one (its shell's config names the app)."""
    import types

    shell = types.SimpleNamespace(config={"IPKernelApp": {}})
    monkeypatch.setitem(sys.modules, "ipykernel", types.ModuleType("ipykernel"))
    monkeypatch.setitem(sys.modules, "IPython",
                        types.SimpleNamespace(get_ipython=lambda: shell))
    return shell


def test_in_a_jupyter_kernel_with_ipywidgets_its_own_streams_get_the_widget(kernel,
                                                                            monkeypatch):
    import tqdm.notebook

    monkeypatch.setattr(progress, "_widgets", lambda: True)
    assert progress.display(sys.stderr) == "notebook"
    assert progress.display(sys.stderr, depth=1) == "notebook"  # a widget of its own
    assert progress._tqdm("notebook") is tqdm.notebook.tqdm  # not a console fallback
    assert progress.display(io.StringIO()) == "plain"  # a stream of the caller's: lines
    kernel.config = {}  # IPython in a terminal: no kernel
    assert progress.display(sys.stderr) != "notebook"


def test_the_widget_needs_ipywidgets_and_a_front_end_other_than_a_qt_console(kernel,
                                                                              monkeypatch):
    import types

    for name in [k for k in os.environ if k == "QT_API" or k.startswith("SPYDER")]:
        monkeypatch.delenv(name)
    fake = types.ModuleType("tqdm.notebook")
    monkeypatch.setitem(sys.modules, "tqdm.notebook", fake)
    fake.IProgress = None  # what tqdm.notebook holds when ipywidgets is missing
    assert not progress._widgets()
    fake.IProgress = object
    assert progress._widgets()
    monkeypatch.setenv("QT_API", "pyqt5")
    assert not progress._widgets()


def test_in_a_kernel_without_ipywidgets_one_text_bar_shows_the_outermost_stage(
        kernel, monkeypatch, capsys):
    import warnings

    monkeypatch.setattr(progress, "_widgets", lambda: False)
    assert progress.display(sys.stderr) == "text" and progress.display(sys.stderr, 1) is None
    lat = springfem.lattices.random(4, 4)
    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.filterwarnings("error", module="tqdm")  # no "IProgress not found"
        with progress.stage("outer", total=2, progress=True, unit="step") as bar:
            for _ in range(2):
                springfem.relax(springfem.Model(lat), lat.points * 1.02)  # inherits
                bar.update()
    err = capsys.readouterr().err
    # a notebook cannot move the cursor up: a nested bar would pile up lines there
    assert "\x1b[" not in err and "relax" not in err
    assert "\r" in err and "outer: 100%" in err and "2/2 [" in err
    assert err.count("\n") == 1  # the one line, ended when the stage closes
