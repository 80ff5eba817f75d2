"""The experiments of the shape-memory study, as run by ``springfem reproduce``.

Each experiment is a function ``fn(out_dir, *, quick=False, executor=None, callback=None)``
returning a :class:`~springfem.reproduce._report.Report`: it runs its ensemble through
:func:`springfem.runs.ensemble.run` (``executor``: anything with a ``concurrent.futures``-style
``map``), writes CSV (one row per realisation, plus a summary), PNG plots (matplotlib, Agg)
and VTU / PVD files into ``out_dir``, and returns the table it prints. ``quick=True`` runs a
reduced version (smaller sheets, fewer seeds) for tests.

Examples
--------
>>> STUDY[:3], len(EXPERIMENTS) - len(STUDY)   # what ``all`` runs first; the proposals' three
(('eta-size', 'puckered-variants', 'random-ensemble'), 3)
"""

from __future__ import annotations

from pathlib import Path

from springfem.reproduce._report import Report
from springfem.reproduce.bistability import bistability_experiment
from springfem.reproduce.loops import hysteresis_experiment, springback_experiment
from springfem.reproduce.proposals import compound, scalability, weak_curvature
from springfem.reproduce.shaping import eta_size, minimisers, puckered_variants, random_ensemble
from springfem.reproduce.static import bulk_modulus_experiment, floppy_experiment
from springfem.solvers.threads import blas_threads

__all__ = ["EXPERIMENTS", "STUDY", "RESUMABLE", "Report", "run_experiment"]

#: Experiment name -> (function, one-line help), in the order ``all`` runs them.
EXPERIMENTS = {
    "eta-size": (eta_size, "eta vs n: random (n = 4..12) and puckered (n = 4..13) sheets"),
    "puckered-variants": (puckered_variants, "7 x 7 puckered: three, two and one rest length"),
    "random-ensemble": (random_ensemble, "15 random 8 x 8 sheets on a half cylinder"),
    "hysteresis": (hysteresis_experiment, "Z_avg vs Z_mid loops, random 8 x 8 and a control"),
    "springback": (springback_experiment, "nearly closed 7 x 7 puckered cylinder squeezed"),
    "bistability": (bistability_experiment, "bistable nodes: random sheets, flat and shaped "
                                            "puckered"),
    "floppy": (floppy_experiment, "floppiness map of a free 7 x 7 puckered sheet"),
    "bulk-modulus": (bulk_modulus_experiment, "bulk modulus of periodic cells, both routes"),
    "minimisers": (minimisers, "eta-size and puckered-variants once per minimiser"),
    "scalability": (scalability, "the study's proposals: eta vs n (8..64) for hierarchical "
                                 "and lower-pyramid sheets"),
    "weak-curvature": (weak_curvature, "eta vs imposed curvature, pyramids of three heights"),
    "compound": (compound, "sphere caps and saddles with and without fold lines"),
}

#: The study's own experiments: what ``all`` runs (the proposals' experiments take longer).
STUDY = ("eta-size", "puckered-variants", "random-ensemble", "hysteresis", "springback",
         "bistability", "floppy", "bulk-modulus", "minimisers")

#: Options of single experiments (``run_experiment(..., **options)``).
OPTIONS = {"scalability": ("sizes", "realisations")}

#: Experiments that keep every realisation in a results directory ``out_dir / name / RUNS``
#: as it finishes, and read back those it holds when run again.
RESUMABLE = ("scalability", "weak-curvature", "compound")
#: The results directory of a resumable experiment, inside its output folder.
RUNS = "runs"


def run_experiment(name, out_dir, *, quick=False, executor=None, callback=None, fresh=False,
                   **options):
    """Run one experiment by name into ``out_dir / name``; return its Report.

    The :data:`RESUMABLE` experiments (hours at their full sizes) keep every realisation in
    the results directory ``out_dir / name / runs`` (:class:`springfem.runs.store.Store`)
    and read back the ones it holds, so that a run stopped part-way resumes where it stopped;
    ``fresh=True`` discards what it holds first.

    OpenBLAS runs on one thread meanwhile (restored afterwards): the sheets are small, and
    BLAS threads slowed these runs several-fold on a loaded machine
    (:mod:`springfem.solvers.threads`).

    ``options`` are the experiment's own (:data:`OPTIONS`); those set to None are left out,
    and the others experiments do not take are refused.

    Raises
    ------
    ValueError
        For an unknown name, or an option the experiment does not take.
    """
    if name not in EXPERIMENTS:
        raise ValueError(f"experiment must be one of {sorted(EXPERIMENTS)}, got {name!r}")
    options = {k: v for k, v in options.items() if v is not None}
    unknown = sorted(set(options) - set(OPTIONS.get(name, ())))
    if unknown:
        raise ValueError(f"experiment {name!r} takes no option {', '.join(unknown)}")
    fn = EXPERIMENTS[name][0]
    out = Path(out_dir) / name
    store = None
    if name in RESUMABLE:
        from springfem.runs.store import Store

        store = Store.open(out / RUNS, {"reproduce": name}, fresh=fresh)
        options["store"] = store
    try:
        with blas_threads(1):
            return fn(out, quick=quick, executor=executor, callback=callback, **options)
    finally:
        if store is not None:
            store.close()
