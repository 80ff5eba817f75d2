"""``springfem results DIR [--csv]``: the records of a results directory.

Prints a table, one row per record: the swept parameters (dotted scene paths, e.g.
``lattice.seed``), then the scalar results (``energy``, ``grad_norm``, ``converged``,
``eta``, ...). ``--csv`` writes every scalar column as CSV on stdout instead (lists and
other non-scalar results stay in the records' ``result_json``, see :mod:`springfem.runs.store`).
A line on stderr tells how many of the manifest's tasks have no record yet. Damaged record
files (truncated, emptied, not the record of their task) are listed on stderr, every one,
after the good rows; the exit status is then 1 (re-running the sweep moves them to
``DIR/quarantine/`` and runs their tasks again).
"""

from __future__ import annotations

import csv
import math
import os
import sys

from springfem.commands._common import EXIT_FAILED, EXIT_OK, EXIT_USAGE, error, fail
from springfem.errors import InputError
from springfem.runs.store import Store

#: Scalar results shown first, when present (then every other numeric or boolean one).
FIRST = ("energy", "grad_norm", "converged", "eta", "nit", "nfactor")
#: Columns left out of the printed table (all are in the CSV).
HIDDEN = ("task", "result_json", "finished", "host", "status", "message", "method", "backend",
          "protocol", "n_springs", "n_hinges")


def add_parser(subparsers):
    """Add ``results`` to the ``springfem`` parser."""
    p = subparsers.add_parser(
        "results", help="show the records of a results directory (table or CSV)",
        description="Show the records of a results directory written by springfem sweep or "
                    "springfem run --results: one row per record, one column per swept "
                    "parameter and per scalar result.")
    p.add_argument("dir", metavar="DIR", help="the results directory")
    p.add_argument("--csv", action="store_true",
                   help="write CSV on stdout: one row per record, every scalar column")
    return p


def columns(records, params, table=False):
    """Column names: ``task`` (CSV only), the parameters, the scalar results, ``time_s``."""
    seen = []
    for r in records:
        seen += [k for k in r if k not in seen]
    results = [k for k in seen if k not in params and k not in ("task", "result_json",
                                                                 "time_s", "finished", "host")]
    results = [k for k in FIRST if k in results] + [k for k in results if k not in FIRST]
    if table:
        numeric = {k for k in results
                   if all(r.get(k) is None or isinstance(r.get(k), int | float) for r in records)}
        results = [k for k in results if k in numeric and k not in HIDDEN]
        return [*params, *results, "time_s"]
    return ["task", *params, *results, "time_s", "finished", "host"]


def _cell(v):
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else str(v)
    return str(v)


def _table(records, cols):
    rows = [[_cell(r.get(c)) for c in cols] for r in records]
    width = [max(len(c), *(len(row[j]) for row in rows)) for j, c in enumerate(cols)]
    lines = ["  ".join(c.rjust(w) for c, w in zip(cols, width))]
    lines += ["  ".join(v.rjust(w) for v, w in zip(row, width)) for row in rows]
    return "\n".join(lines)


def main(args):
    """Print the records; return the exit status."""
    try:
        store = Store.read(args.dir)
        records, params, bad = store.records(with_params=True, with_bad=True)
    except InputError as err:
        return fail(err)
    except OSError as err:
        error(f"{args.dir}: cannot read the records: {err}")
        return EXIT_USAGE
    try:
        _print(args, records, params)
    except BrokenPipeError:  # e.g. `springfem results DIR --csv | head`: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    missing, total = len(store.missing()), len(store.manifest.get("tasks", []))
    note = f"{len(records)} records" + (f", {missing} of {total} tasks not done yet (re-run "
                                        "the sweep to resume)" if missing else "")
    for path, why in bad:
        error(f"damaged record {path}: {why}")
    if bad:
        error(f"{len(bad)} damaged records (not shown above); re-run the sweep to move them "
              f"to {os.path.join(args.dir, 'quarantine')} and run their tasks again")
    print(f"springfem: {args.dir}: {note}", file=sys.stderr)
    return EXIT_FAILED if bad else EXIT_OK


def _print(args, records, params):
    if args.csv:
        cols = columns(records, params)
        writer = csv.writer(sys.stdout, lineterminator="\n")
        writer.writerow(cols)
        for r in records:
            writer.writerow(["" if r.get(c) is None else r.get(c) for c in cols])
    elif records:
        print(_table(records, columns(records, params, table=True)))
    else:
        print(f"{args.dir}: no records yet")
    sys.stdout.flush()
