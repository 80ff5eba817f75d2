"""``springfem sweep SCENE.toml --param KEY=VALUES ...``: a scene over parameter combinations.

Every combination of the ``--param`` values is one task (:mod:`springfem.runs.sweep`); the tasks
run on a Dask LocalCluster (``--scheduler local``, the default: one single-threaded worker
process per core, on loopback), on an existing Dask scheduler (``--scheduler ADDRESS``),
or serially (``--scheduler none``), and each finished task is one record of the results
directory ``--out`` (:mod:`springfem.runs.store`; read it with ``springfem results DIR``).
Re-running the same command skips the finished tasks.

A task that fails, or does not converge with ``[solver] require_converged = true``, or whose
record cannot be written makes the sweep fail; a bad scene, ``--param``, results directory of
another scene or unreachable scheduler is bad input (exit statuses: ``docs/errors.md``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from springfem.commands._common import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_USAGE,
    error,
    fail,
    say,
    warning,
)
from springfem.errors import InputError, SceneError
from springfem.runs import sweep as sw


def add_parser(subparsers):
    """Add ``sweep`` to the ``springfem`` parser."""
    p = subparsers.add_parser(
        "sweep", help="run a scene for every combination of parameter values (Dask)",
        description="Run a scene for every combination of --param values, in parallel on "
                    "Dask, into a resumable results directory (springfem results DIR).",
        epilog="Example: springfem sweep scene.toml --param lattice.seed=0:15 "
               "--param lattice.size=4,6,8 --out sizes. Exit statuses: docs/errors.md.")
    p.add_argument("scene", metavar="SCENE.toml", help="the base scene file")
    p.add_argument("--param", action="append", default=[], metavar="KEY=VALUES",
                   help="a dotted scene key and its values: a:b (integers a to b-1), a:b:step "
                        "or a list x,y,z; repeat for more parameters (all combinations run)")
    p.add_argument("--scheduler", default="local", metavar="local|ADDRESS|none",
                   help="'local' (default): a Dask LocalCluster on 127.0.0.1, one process "
                        "per core; ADDRESS: a running Dask scheduler (tcp://host:8786); "
                        "'none': serially in this process")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--dashboard", action="store_true",
                   help="serve the Dask dashboard of the local cluster (off by default: then "
                        "no process of the cluster serves HTTP); plain HTTP on a loopback "
                        "port, readable by every local user and process; its address is "
                        "printed")
    p.add_argument("--timeout", type=float, default=None, metavar="SECONDS",
                   help="how long to wait for the scheduler (default 5)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="results directory (default: <scene name>-results)")
    p.add_argument("--max-memory", metavar="GB", type=float, default=None,
                   help="memory one task may use (default: the available memory); a task "
                        "estimated to need more is refused before the sweep starts")
    p.add_argument("--max-tasks", metavar="N", type=int, default=sw.MAX_TASKS,
                   help=f"the most tasks the sweep may have (default {sw.MAX_TASKS}): more "
                        "combinations of --param values are refused before any is planned")
    p.add_argument("--fresh", action="store_true",
                   help="discard what the results directory holds (records, task files, "
                        "checkpoints) and start it again, e.g. after its inputs changed")
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no line per finished task, no progress bar, no notes: only warnings "
                        "and errors on stderr")
    return p


def _params(texts):
    params = {}
    for text in texts:
        key, values = sw.parse_param(text)
        if key in params:
            raise SceneError(f"--param {text}", f"{key} is swept twice")
        params[key] = values
    return params


def main(args):
    """Run the sweep; return the exit status."""
    out = Path(args.out) if args.out else Path(f"{Path(args.scene).stem}-results")
    for option, value in (("--workers", args.workers), ("--max-tasks", args.max_tasks)):
        if value is not None and value < 1:
            error(f"{option}: expected an integer >= 1, got {value}")
            return EXIT_USAGE
    if args.workers is not None and args.scheduler != "local":
        warning(f"--workers applies to --scheduler local only (ignored for "
                f"{args.scheduler!r})")
    log = None if args.quiet else say
    executor = None
    try:
        limit = None if args.max_memory is None else args.max_memory * 1e9
        prepared = sw.prepare(args.scene, _params(args.param), out,  # before a cluster starts
                              max_memory=limit, max_tasks=args.max_tasks,
                              fresh=args.fresh)
        for where, why in prepared["quarantined"]:
            warning(f"damaged record ({why}) moved to {where}; its task runs again")
        if args.scheduler != "none" and prepared["todo"]:
            timeout = sw.CONNECT_TIMEOUT if args.timeout is None else args.timeout
            executor = sw.DaskExecutor(args.scheduler, workers=args.workers, timeout=timeout,
                                       dashboard=args.dashboard)
            if executor.dashboard_link:
                print(f"springfem: Dask dashboard at {executor.dashboard_link}",
                      file=sys.stderr, flush=True)
        # a bar with ETA on a terminal; elsewhere the line per task is the progress
        bar = not args.quiet and sys.stderr.isatty()
        summary = sw.execute(prepared, executor=executor, log=log, progress=bar)
    except InputError as err:  # scene, --param, results directory, scheduler
        return fail(err)
    except OSError as err:
        error(f"cannot write the results in {out}: {err}; the finished records are kept: "
               "re-run the same command to resume")
        return EXIT_FAILED
    except KeyboardInterrupt as err:
        return fail(err, interrupted="interrupted; re-run the same command to resume")
    finally:
        if executor is not None:
            executor.shutdown()
    print(f"{summary['n_tasks']} tasks: {summary['n_skipped']} already done, "
          f"{summary['n_done']} run, {summary['n_failed']} failed, "
          f"{summary['not_converged']} not converged, {summary['wall_s']:.1f} s "
          f"({'serial' if args.scheduler == 'none' else args.scheduler}); "
          f"results in {out} (springfem results {out})")
    for params, message in summary["failures"]:
        error(f"task {' '.join(f'{k}={v}' for k, v in params.items())} failed: {message}")
    if summary["n_failed"]:
        return EXIT_FAILED
    return _converged_status(summary, prepared)


def _converged_status(summary, prepared):
    """EXIT_OK, unless tasks did not converge and their resolved scenes require it."""
    if not summary["not_converged"]:
        return EXIT_OK
    # Each task's own resolved scene: require_converged may itself be swept.
    if any(t["scene"]["solver"]["require_converged"] for t in prepared["tasks"]):
        error(f"{summary['not_converged']} tasks did not converge and [solver] "
              "require_converged = true")
        return EXIT_FAILED
    warning(f"{summary['not_converged']} tasks did not converge")
    return EXIT_OK
