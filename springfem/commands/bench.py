"""``springfem bench BENCHMARK``: measured cost and accuracy (tables in ``benchmarks/*.md``).

Each benchmark is a module of :mod:`springfem.bench` with ``add_arguments(parser)`` and
``run(args) -> int``; this command only dispatches to them.
"""

from __future__ import annotations

import importlib

from springfem.commands._common import EXIT_USAGE, error

#: Benchmark name -> (module, one-line help).
BENCHMARKS = {
    "precision": ("springfem.bench.precision", "work-precision diagrams: error against run time"),
    "scaling": ("springfem.bench.scaling", "assembly and factorisation cost from 1e2 to 1e6 nodes"),
    "stability": ("springfem.bench.stability", "stiff and extreme cases: converge or fail loudly"),
    "fidelity": ("springfem.bench.fidelity",
                 "does the gradient flow end in a tight integration's minimum, per tol"),
    "assembly": ("springfem.bench.assembly", "one evaluation of E, g and H against one "
                 "factorisation, 1e3 to 1e6 nodes"),
    "relax": ("springfem.bench.relax", "every solver and backend on random sheets from flat"),
    "flow-steps": ("springfem.bench.flow_steps",
                   "flow steps by lagged-factor PCG against direct factorisations"),
    "kernels": ("springfem.bench.kernels", "elements per second of the element kernels"),
    "krylov": ("springfem.bench.krylov", "the Krylov backend against CHOLMOD on sheet Hessians"),
    "prestrained": ("springfem.bench.prestrained", "prestrained sheets from flat: Newton "
                    "with and without the multilevel start"),
    "modes": ("springfem.bench.modes", "the k lowest modes of relaxed sheets by each "
              "eigen-solver: time, memory, residuals"),
}


def add_parser(subparsers):
    """Add ``bench`` and its sub-commands to the ``springfem`` parser."""
    bench = subparsers.add_parser("bench",
                                  help="benchmarks: " + ", ".join(BENCHMARKS),
                                  description="Measure what answers cost and how accurate "
                                              "they are (timings are written, never asserted).")
    sub = bench.add_subparsers(dest="benchmark", metavar="BENCHMARK", required=True)
    for name, (module, text) in BENCHMARKS.items():
        parser = sub.add_parser(name, help=text, description=text)
        try:
            importlib.import_module(module).add_arguments(parser)
        except ModuleNotFoundError as err:
            if err.name != module:
                raise
            parser.set_defaults(_missing=module)
    return bench


def main(args):
    """Run the chosen benchmark; return its exit status."""
    module = getattr(args, "_missing", None)
    if module is not None:
        error(f"bench {args.benchmark}: {module} is not installed")
        return EXIT_USAGE
    return importlib.import_module(BENCHMARKS[args.benchmark][0]).run(args)
