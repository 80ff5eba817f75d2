"""``springfem design FAMILY --n N [goal] [--budget B --realisations K --workers W --out DIR]``.

Searches a lattice family's parameters for the lowest mean eta on a goal
(:func:`springfem.reproduce.design.design`): prints every candidate's mean eta with its
standard error, then the best candidate and the best plain lattice measured again on new
seeds, and their difference in standard errors. With ``--out`` every evaluation is a record
of the results directory DIR (``springfem results DIR`` lists them), resumed when run again,
and ``DIR/design.json`` holds the summary.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from springfem.commands._common import EXIT_OK, EXIT_USAGE, counted, error, fail
from springfem.errors import SchedulerError
from springfem.io.atomic import write_atomic
from springfem.progress import stage
from springfem.reproduce._report import markdown_table
from springfem.reproduce.design import FAMILIES, design
from springfem.runs.executor import DaskExecutor

__all__ = ["add_parser", "main"]


def add_parser(subparsers):
    """Add ``design`` to the ``springfem`` parser."""
    p = subparsers.add_parser(
        "design", help="search a lattice family's parameters for the lowest mean eta",
        description="Search a lattice family's parameters for the lowest mean eta on a goal "
                    "surface, and compare the best with the best plain lattice on new seeds.")
    p.add_argument("family", choices=list(FAMILIES), help="the lattice family searched")
    p.add_argument("--n", type=int, default=8, help="sheet side (n x n), default 8")
    p.add_argument("--surface", choices=["cylinder", "sphere", "saddle"], default="cylinder")
    p.add_argument("--angle", type=float, default=1.5 * math.pi,
                   help="cylinder angle in rad (default 3 pi / 2)")
    p.add_argument("--curvature", type=float, default=None,
                   help="sphere 1 / R or saddle c, in 1 / a (sphere and saddle only)")
    p.add_argument("--budget", type=int, default=8, help="candidates of the family (default 8)")
    p.add_argument("--realisations", type=int, default=4,
                   help="shapings per candidate (default 4)")
    p.add_argument("--seed", type=int, default=0, help="seed of the candidates (default 0)")
    p.add_argument("--workers", type=int, default=1,
                   help="worker processes of a local Dask cluster (default 1: serial)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="results directory of every evaluation (resumed when run again)")
    p.add_argument("--fresh", action="store_true", help="start --out again")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress line")
    return p


def _name(r):
    params = {k: v for k, v in r.items() if k not in ("family", "eta_mean", "eta_se",
                                                      "converged", "validated_mean",
                                                      "validated_se")}
    inside = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}"
                       for k, v in params.items())
    return f"{r['family']}" + (f" ({inside})" if inside else "")


def _mean_se(mean, se):
    return f"{mean:.4g} ({se:.2g})" if math.isfinite(se) else f"{mean:.4g} (-)"


def main(args):
    """Run the search; return the exit status."""
    for name, lo in (("n", 4), ("budget", 1), ("realisations", 2), ("workers", 1)):
        if getattr(args, name) < lo:
            error(f"--{name} must be >= {lo}, got {getattr(args, name)}")
            return EXIT_USAGE
    if args.surface != "cylinder" and args.curvature is None:
        error(f"--surface {args.surface} needs --curvature")
        return EXIT_USAGE
    executor = None
    try:
        if args.workers > 1:
            executor = DaskExecutor("local", workers=args.workers)
        with stage(f"design {args.family}", unit="candidate") as bar:
            result = design(args.family, args.n, surface=args.surface, angle=args.angle,
                            curvature=args.curvature, realisations=args.realisations,
                            budget=args.budget, seed=args.seed, executor=executor,
                            out=args.out, fresh=args.fresh, callback=counted(bar))
    except SchedulerError as err:
        return fail(err)
    except (Exception, KeyboardInterrupt) as err:
        return fail(err, what=f"design {args.family}")
    finally:
        if executor is not None:
            executor.shutdown(cancel_futures=True)
    print(markdown_table(result["candidates"], [
        ("candidate", _name), ("eta mean (SE)", lambda r: _mean_se(r["eta_mean"], r["eta_se"])),
        ("converged", "converged")]))
    best, plain = result["best"], result["best_plain"]
    print(f"\nbest {_name(best)}: eta {_mean_se(best['validated_mean'], best['validated_se'])}"
          f" on {args.realisations} new seeds")
    print(f"best plain {_name(plain)}: eta "
          f"{_mean_se(plain['validated_mean'], plain['validated_se'])} on the same seeds")
    gain = plain["validated_mean"] - best["validated_mean"]
    z = result["difference_se"]
    verdict = ("the design is better" if z > 2 else "the plain sheet is better" if z < -2
               else "undecided at this ensemble size")
    print(f"difference (plain - best): {gain:.4g}, {z:.3g} combined SE ({verdict})")
    if args.out is not None:
        write_atomic(Path(args.out) / "design.json",
                     (json.dumps(result, indent=1, default=float) + "\n").encode())
    return EXIT_OK
