"""The ``springfem`` command: run scene files, and the demo.

- ``springfem run SCENE.toml [--out DIR] [--json] [--quiet] [--print-scene] [--results DIR]``
  runs the scene's protocol (see ``docs/scenes.md``) and prints a short summary, or with
  ``--json`` exactly one JSON object on stdout; ``--print-scene`` prints the fully resolved
  scene as TOML instead; ``--results DIR`` also keeps the result in a results directory
  (:mod:`springfem.runs.store`); ``--max-memory GB`` overrides the memory check (a scene
  estimated to need more than the available memory is refused before it starts).
- ``springfem demo [--out DIR] [--quiet]`` shapes a 7 x 7 puckered sheet onto a cylinder and
  writes ``demo.vtu`` and ``demo.png``.
- ``springfem --version``.

Exit statuses: :mod:`springfem.errors`, listed in ``docs/errors.md``. A failure prints one
line on stderr, no traceback. Warnings, the library's messages (:func:`messages`) and the
progress (:mod:`springfem.progress`: bars on a terminal, plain lines elsewhere) go to stderr;
``--quiet`` keeps only warnings and errors there.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import math
import os
import sys
import warnings

from springfem.commands._common import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_USAGE,
    error,
    fail,
    messages,
    warning,
)
from springfem.errors import ConvergenceWarning, InputError
from springfem.io.atomic import writable_dir
from springfem.progress import showing
from springfem.runs.memory import check_scene
from springfem.runs.sweep import stored_run
from springfem.scene import dumps_scene, load_scene, protocol, run_scene
from springfem.version import __version__

__all__ = ["main", "DEMO_SCENE", "EXIT_OK", "EXIT_FAILED", "EXIT_USAGE"]

#: Further commands, each a module with ``add_parser(subparsers)`` (which adds its parser)
#: and ``main(args) -> int`` (which runs it and returns the exit status).
COMMANDS = {
    "reproduce": "springfem.commands.reproduce",
    "bench": "springfem.commands.bench",
    "sweep": "springfem.commands.sweep",
    "results": "springfem.commands.results",
    "design": "springfem.commands.design",
}


#: The commands that show their progress on stderr (unless ``--quiet``).
PROGRESS = ("run", "demo", "reproduce", "sweep", "design")


def _command_modules():
    """The modules of :data:`COMMANDS`, by command name."""
    return {name: importlib.import_module(module) for name, module in COMMANDS.items()}


#: The scene ``springfem demo`` runs (what ``make demo`` shows).
DEMO_SCENE = {
    "lattice": {"type": "puckered", "rows": 7, "cols": 7},
    "energy": {"edge_springs": 0.1, "bending": "paper"},
    "protocol": {"type": "shape", "surface": "cylinder", "angle": 1.5 * math.pi},
    "solver": {"method": "flow"},
    "output": {"vtu": "demo.vtu", "png": "demo.png"},
}


def _parser():
    parser = argparse.ArgumentParser(
        prog="springfem",
        description="Sparse mechanics of spring lattices: run scenes, or the demo.",
        epilog="Exit statuses: docs/errors.md. Scene keys: docs/scenes.md.",
    )
    parser.add_argument("--version", action="version", version=f"springfem {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    run = sub.add_parser("run", help="run a scene file",
                         description="Run the protocol of a scene file (docs/scenes.md).")
    run.add_argument("scene", metavar="SCENE.toml", help="the scene file")
    run.add_argument("--out", metavar="DIR", default=None,
                     help="folder for the files of [output] (default: the current directory)")
    run.add_argument("--json", action="store_true",
                     help="print one JSON object with the result on stdout, nothing else")
    run.add_argument("--quiet", "-q", action="store_true",
                     help="no progress and no messages on stderr, only warnings and errors")
    run.add_argument("--print-scene", action="store_true",
                     help="print the fully resolved scene as TOML (JSON with --json) and exit")
    run.add_argument("--max-memory", metavar="GB", type=float, default=None,
                     help="memory the run may use (default: the available memory); a scene "
                          "estimated to need more is refused before it starts")
    run.add_argument("--results", metavar="DIR", default=None,
                     help="also keep the result in a results directory (springfem results "
                          "DIR; files in DIR/tasks/ unless --out); a re-run resumes")
    run.add_argument("--fresh", action="store_true",
                     help="with --results: discard what DIR holds and start it again")
    demo = sub.add_parser("demo", help="shape a puckered sheet onto a cylinder",
                          description="Shape a 7 x 7 puckered sheet with edge springs and paper "
                                      "bending onto a cylinder of angle 3 pi / 2 (gradient "
                                      "flow), print eta, write demo.vtu and demo.png.")
    demo.add_argument("--out", metavar="DIR", default="demo-output",
                      help="output folder (default: demo-output)")
    demo.add_argument("--quiet", "-q", action="store_true",
                      help="no progress and no messages on stderr, only warnings and errors")
    for module in _command_modules().values():
        module.add_parser(sub).set_defaults(_main=module.main)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Warnings as one line on stderr, without the source line."""
    warning(f"{message} ({category.__name__})")


def _run(scene, out_dir, to_stderr, runner=run_scene):
    """Run a scene with its progress on stderr; return (result, None) or (None, exit status)."""
    redirect = contextlib.redirect_stdout(sys.stderr) if to_stderr else contextlib.nullcontext()
    try:
        with redirect:
            if out_dir is not None and any(scene["output"].values()):
                writable_dir(out_dir)  # fail before the run, not after it
            return runner(scene, out_dir=out_dir), None
    except (Exception, KeyboardInterrupt) as err:  # bad input or a failed run: no traceback
        return None, fail(err)


def _summary(scene, result):
    """The text summary of a run: its protocol's lines, then the files written."""
    return "\n".join(protocol(result["protocol"]).summary(scene, result) + _files(result))


def _files(result):
    lines = []
    for name, path in result["files"].items():
        if isinstance(path, list):
            lines.append(f"wrote     {len(path)} files of the series: {path[0]} ... {path[-1]}"
                         if path else "")
        else:
            lines.append(f"wrote     {path}" if path else
                         f"no {name} written: rendering unavailable")
    return [line for line in lines if line]


def _check_converged(scene, result):
    if result["converged"]:
        return EXIT_OK
    if scene["solver"]["require_converged"]:
        error(f"the run did not converge ({result['message']}) and [solver] "
               "require_converged = true")
        return EXIT_FAILED
    warning(f"the run did not converge: {result['message']}")
    return EXIT_OK


def _cmd_run(args):
    try:
        scene = load_scene(args.scene)
        if not args.print_scene:
            check_scene(scene, None if args.max_memory is None else args.max_memory * 1e9)
    except InputError as err:
        return fail(err)
    if args.print_scene:
        if args.json:
            print(json.dumps(scene, indent=2))
        else:
            sys.stdout.write(dumps_scene(scene))
        return EXIT_OK
    if args.fresh and args.results is None:
        warning("--fresh applies to --results DIR only (ignored)")
    runner = (run_scene if args.results is None
              else stored_run(args.results, args.scene, fresh=args.fresh))
    result, status = _run(scene, args.out, args.json, runner)
    if result is None:
        return status
    result = {"scene": str(args.scene), **result}
    print(json.dumps(result) if args.json else _summary(scene, result), flush=True)
    status = _check_converged(scene, result)
    return _check_written(result) or status


def _check_written(result):
    """EXIT_FAILED (with a line per output) when an output could not be written."""
    for name, why in result.get("write_errors", {}).items():
        error(f"[output] {name} could not be written ({why}); the numbers above are the "
              "run's result, an older file of that name is left as it was")
    return EXIT_FAILED if result.get("write_errors") else EXIT_OK


def _cmd_demo(args):
    scene = load_scene(DEMO_SCENE)
    print("springfem demo: a 7 x 7 puckered sheet (edge springs 0.1, paper bending) shaped onto "
          "a cylinder of angle 3 pi / 2 by the gradient flow", flush=True)
    result, status = _run(scene, args.out, False)
    if result is None:
        return status
    state = "converged" if result["converged"] else f"not converged: {result['message']}"
    print(f"eta = {result['eta']:.6f}  (0: the sheet keeps the cylinder, 1: it springs back "
          "flat)")
    print(f"R = {result['R']:.4f} a, energy {result['energy']:.6e} (flat sheet "
          f"{result['energy_flat']:.6e}), {result['nit']} iterations, {state}, "
          f"{result['time_s']:.1f} s")
    print("\n".join(_files(result)))
    if not result["converged"]:
        warning(f"the demo did not converge: {result['message']}")
    return _check_written(result)


def main(argv=None):
    """Run the ``springfem`` command line; return the exit status (never raises SystemExit).

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status (:mod:`springfem.errors`, ``docs/errors.md``).
    """
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version (0) or a usage error (2)
        return exc.code if isinstance(exc.code, int) else (EXIT_OK if exc.code is None
                                                           else EXIT_USAGE)
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    quiet = getattr(args, "quiet", False)
    # the benchmarks time their runs: no progress there
    shown = not quiet and args.command in PROGRESS
    with warnings.catch_warnings(), messages(quiet=quiet), showing(shown):
        warnings.showwarning = _show_warning
        # a command says itself whether its run converged (a warning, or an error with
        # require_converged), and its records and JSON carry it: not once per relaxation
        warnings.simplefilter("ignore", ConvergenceWarning)
        try:
            if args.command == "run":
                return _cmd_run(args)
            if args.command == "demo":
                return _cmd_demo(args)
            return args._main(args)
        except BrokenPipeError:  # e.g. `springfem run s.toml --json | head -c 10`: quietly
            _quiet_stdout()
            return EXIT_OK


def _quiet_stdout():
    """Point stdout at /dev/null, so that the interpreter's final flush does not complain."""
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
