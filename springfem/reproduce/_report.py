"""What every experiment shares: its report, its timing, CSV tables and text tables.

A row is a dict. Keys starting with ``_`` carry bulky data (positions, lattices, profiles)
from a task to the plotting code and are never written to CSV; every other value must be a
scalar (number, bool, string or None). Figures: :mod:`springfem.reproduce._plot`.
"""

from __future__ import annotations

import csv
import functools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Report", "write_csv", "read_csv", "markdown_table", "public", "fmt", "Timer", "timed",
           "write_outputs", "convergence_notes"]


@dataclass
class Report:
    """The outcome of one experiment: plain data, what the command prints and writes.

    Attributes
    ----------
    name : str
        Experiment name (``eta-size``, ...).
    title : str
        One line saying what was run.
    rows : list of dict
        One row per realisation (written to ``<name>.csv``).
    summary : list of dict
        One row per group (written to ``<name>-summary.csv``).
    table : str
        The printed table (Markdown), made from ``summary``.
    files : list of Path
        Every file written.
    notes : list of str
        Remarks printed under the table (non-converged runs, reduced settings, ...).
    time_s : float
        Wall time of the experiment (seconds).
    """

    name: str
    title: str
    rows: list = field(default_factory=list)
    summary: list = field(default_factory=list)
    table: str = ""
    files: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    time_s: float = 0.0

    def text(self):
        """The table, the notes and the wall time, as printed by ``springfem reproduce``."""
        lines = [f"## {self.name}: {self.title}", "", self.table]
        lines += [""] + [f"- {n}" for n in self.notes] if self.notes else []
        lines += ["", f"wall time {self.time_s:.1f} s"]
        return "\n".join(lines)


class Timer:
    """Wall-clock seconds since construction (``time.perf_counter``)."""

    def __init__(self):
        self.t0 = time.perf_counter()

    def __call__(self):
        return time.perf_counter() - self.t0


def timed(experiment):
    """Decorator of an experiment function: its Report's ``time_s`` is the call's wall time.

    ``experiment(out_dir, *, quick, executor, callback, **options)`` returns a
    :class:`Report`; the decorated function has the same signature.
    """
    @functools.wraps(experiment)
    def run(out_dir, *, quick=False, executor=None, callback=None, **options):
        timer = Timer()
        report = experiment(out_dir, quick=quick, executor=executor, callback=callback,
                            **options)
        report.time_s = timer()
        return report

    return run


def public(row):
    """The CSV-able part of a row: keys not starting with ``_``."""
    return {k: v for k, v in row.items() if not k.startswith("_")}


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, bool | np.bool_):
        return str(bool(v))
    if isinstance(v, float | np.floating):
        return repr(float(v))
    return str(v)


def write_csv(path, rows, columns=None):
    """Write rows (dicts) as a CSV file with a header; floats at full precision.

    Parameters
    ----------
    path : str or Path
    rows : sequence of dict
        Keys starting with ``_`` are skipped.
    columns : sequence of str, optional
        Column order (default: the keys in order of first appearance).

    Returns
    -------
    Path
    """
    path = Path(path)
    rows = [public(r) for r in rows]
    if columns is None:
        columns = list(dict.fromkeys(k for r in rows for k in r))
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in columns])
    return path


def read_csv(path):
    """Read a CSV written by :func:`write_csv`; numbers become floats, booleans bools."""
    def parse(s):
        if s in ("True", "False"):
            return s == "True"
        try:
            return float(s)
        except ValueError:
            return s

    with open(path, newline="") as f:
        return [{k: parse(v) for k, v in r.items()} for r in csv.DictReader(f)]


def fmt(v, digits=4):
    """A table cell: floats to ``digits`` significant digits, NaN and None as ``-``."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, bool | np.bool_):
        return "yes" if v else "no"
    if isinstance(v, float | np.floating):
        return f"{float(v):.{digits}g}"
    return str(v)


def markdown_table(rows, columns, digits=4):
    """A Markdown table of rows.

    Parameters
    ----------
    rows : sequence of dict
    columns : sequence of (header, key) pairs, or of keys
        ``key`` may also be a callable ``row -> value``.
    digits : int
        Significant digits of floats.

    Returns
    -------
    str
    """
    cols = [(c, c) if isinstance(c, str) else c for c in columns]
    head = "| " + " | ".join(h for h, _ in cols) + " |"
    rule = "|" + "|".join("---" for _ in cols) + "|"
    body = []
    for r in rows:
        cells = [fmt(key(r) if callable(key) else r.get(key), digits) for _, key in cols]
        body.append("| " + " | ".join(cells) + " |")
    return "\n".join([head, rule, *body])


def write_outputs(out_dir, name, rows, summary=None, *, tables=None, plot=None):
    """Write an experiment's CSV files and figure into ``out_dir`` (created if missing).

    Parameters
    ----------
    out_dir : Path
    name : str
        Experiment name, the stem of every file.
    rows : sequence of dict
        One row per realisation: ``<name>.csv``.
    summary : sequence of dict, optional
        One row per group: ``<name>-summary.csv``.
    tables : dict, optional
        Further tables, suffix -> rows: ``<name>-<suffix>.csv``.
    plot : callable, optional
        ``plot(path) -> list of Path`` draws the figure ``<name>.png``.

    Returns
    -------
    list of Path
        The files written, in the order above.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    files = [write_csv(out_dir / f"{name}.csv", rows)]
    if summary is not None:
        files.append(write_csv(out_dir / f"{name}-summary.csv", summary))
    for suffix, table in (tables or {}).items():
        files.append(write_csv(out_dir / f"{name}-{suffix}.csv", table))
    if plot is not None:
        files += plot(out_dir / f"{name}.png")
    return files


def convergence_notes(rows, what="runs had a relaxation that did not converge"):
    """``["<k> of <n> <what>"]`` when k of the n rows have a false ``converged``, else []."""
    bad = [r for r in rows if not r["converged"]]
    return [f"{len(bad)} of {len(rows)} {what}"] if bad else []
