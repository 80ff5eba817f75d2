"""``springfem reproduce EXPERIMENT [--out DIR] [--quick]``: the shape-memory study, re-run.

Each experiment of :mod:`springfem.reproduce` writes into ``DIR/EXPERIMENT/``: CSV files
(one row per realisation, ``*-summary.csv`` one row per group), PNG plots, VTU / PVD files
and ``EXPERIMENT.md`` (the printed table). The table and the experiment's wall time are
printed; ``all`` runs every experiment and ends with a table of wall times (also written to
``DIR/times.csv``). ``--quick`` runs reduced versions (small sheets, few seeds), for tests.
``--workers N`` runs each ensemble on a local Dask cluster of N processes, ``--scheduler
ADDRESS`` on a running Dask scheduler (one task per realisation, as ``springfem sweep``).
Exit status: 0 success, 1 a run failed, 2 bad input.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from springfem.commands._common import error
from springfem.progress import Progress

__all__ = ["add_parser", "main"]


class _TaskProgress(Progress):
    """Progress line counting finished realisations of an ensemble."""

    done = total = 0

    def update(self, done, total):
        self.done, self.total = done, total
        self(None)

    def format(self, result, elapsed):
        return f"{self.label}: {self.done}/{self.total} runs  {elapsed:7.1f} s"


def add_parser(subparsers):
    """Add ``reproduce`` to the ``springfem`` parser."""
    from springfem.reproduce import EXPERIMENTS

    names = [*EXPERIMENTS, "all"]
    lines = "\n".join(f"  {name:<18} {text}" for name, (_, text) in EXPERIMENTS.items())
    import argparse

    p = subparsers.add_parser(
        "reproduce", help="re-run the experiments of the shape-memory study",
        description="Re-run an experiment of the shape-memory study (MODEL.md section 4): "
                    "write CSV, PNG and VTU files, print its table and wall time.",
        epilog=f"experiments:\n{lines}\n  {'all':<18} every experiment above, in this order",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("experiment", metavar="EXPERIMENT", choices=names,
                   help="one of: " + ", ".join(names))
    p.add_argument("--out", metavar="DIR", default="reproduce-output",
                   help="output folder (default: reproduce-output); each experiment writes "
                        "into DIR/EXPERIMENT")
    p.add_argument("--quick", action="store_true",
                   help="reduced versions (small sheets, few seeds), a few seconds each")
    p.add_argument("--workers", metavar="N", type=int, default=1,
                   help="worker processes of a local Dask cluster for the ensembles "
                        "(default 1: serial, in this process)")
    p.add_argument("--scheduler", metavar="local|ADDRESS|none", default=None,
                   help="run the ensembles on Dask, as springfem sweep does: 'local' (a "
                        "LocalCluster on 127.0.0.1, default when --workers > 1), the address "
                        "of a running scheduler, or 'none' (serial, the default)")
    p.add_argument("--png-dir", metavar="DIR", default=None,
                   help="also copy every PNG written into DIR (e.g. docs/img/reproduce)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress line")
    return p


def _run_one(name, args, executor):
    from springfem.reproduce import run_experiment
    from springfem.store import write_atomic

    with _TaskProgress(quiet=args.quiet, label=name) as progress:
        report = run_experiment(name, args.out, quick=args.quick, executor=executor,
                                progress=progress.update)
    text = report.text()
    md = Path(args.out) / name / f"{name}.md"
    write_atomic(md, (text + "\n").encode())
    print(text + "\n", flush=True)
    if args.png_dir is not None:
        dest = Path(args.png_dir)
        dest.mkdir(parents=True, exist_ok=True)
        for f in report.files:
            if Path(f).suffix == ".png":
                shutil.copy(f, dest / Path(f).name)
    return report


def _times(reports, out):
    from springfem.reproduce._report import markdown_table, write_csv

    rows = [{"experiment": r.name, "time_s": r.time_s} for r in reports]
    rows.append({"experiment": "total", "time_s": sum(r.time_s for r in reports)})
    write_csv(Path(out) / "times.csv", rows)
    return markdown_table(rows, [("experiment", "experiment"), ("wall time (s)", "time_s")])


def main(args):
    """Run the experiment(s); return the exit status."""
    from springfem.reproduce import EXPERIMENTS

    if args.workers < 1:
        error(f"--workers must be >= 1, got {args.workers}")
        return 2
    from springfem.sweep import DaskExecutor, SchedulerError

    names = list(EXPERIMENTS) if args.experiment == "all" else [args.experiment]
    scheduler = args.scheduler or ("local" if args.workers > 1 else "none")
    executor = None
    if scheduler != "none":
        # The same mechanism as springfem sweep: one Dask task per realisation.
        try:
            executor = DaskExecutor(scheduler, workers=args.workers)
        except SchedulerError as err:
            error(err)
            return 2
    reports = []
    try:
        for name in names:
            reports.append(_run_one(name, args, executor))
    except KeyboardInterrupt:
        error("interrupted")
        return 130
    except Exception as err:  # a failed run: report it, no traceback
        error(f"reproduce {name} failed: {type(err).__name__}: {err}")
        return 1
    finally:
        if executor is not None:
            executor.shutdown(cancel_futures=True)
    if len(reports) > 1:
        print("## wall times" + (" (--quick)" if args.quick else "") + "\n")
        print(_times(reports, args.out))
    return 0
