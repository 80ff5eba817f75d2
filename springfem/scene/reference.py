"""The ``[solver]`` table of the scene reference, written from the method table.

docs/scenes.md holds the output of :func:`solver_table` between the lines
:data:`BEGIN` and :data:`END`; ``python -m springfem.scene.reference docs/scenes.md``
rewrites it there (``make docs``), and the tests check that it is current.
"""

from __future__ import annotations

import sys
from pathlib import Path

from springfem.protocols.registry import PROTOCOLS
from springfem.scene.schema import MAX_ITERATIONS
from springfem.scene.toml import toml_value
from springfem.solvers.methods import BACKEND_OPTIONS, METHODS
from springfem.solvers.relaxation import GTOL

__all__ = ["solver_table", "update", "BEGIN", "END"]

BEGIN = "<!-- solver table: written by python -m springfem.scene.reference -->"
END = "<!-- end of the solver table -->"


def _code(v):
    return f"`{toml_value(v)}`"


def _names(names):
    quoted = [f"`{n}`" for n in names]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " and " + quoted[-1]


def _row(key, kind, default, meaning):
    return f"| `{key}` | {kind} | {default} | {meaning} |"


def _method_row():
    flow_protocols = sorted(n for n, p in PROTOCOLS.items() if getattr(p, "METHOD", "") == "flow")
    default = f"`\"newton\"`; `\"flow\"` for the {', '.join(flow_protocols)} protocols"
    meaning = "; ".join(f"`\"{name}\"`: {m.doc}" for name, m in METHODS.items())
    return _row("method", "string", default, meaning)


def _option_rows():
    """One row per option name, over the methods that take it, in table order."""
    takers = {}
    for name, m in METHODS.items():
        for o in m.all_options():
            takers.setdefault(o.name, []).append((name, o))
    rows = []
    for key, pairs in takers.items():
        names = [n for n, _ in pairs]
        options = [o for _, o in pairs]
        everywhere = len(names) == len(METHODS) or options[0] in BACKEND_OPTIONS
        scope = "" if everywhere else f"{_names(names)} only: "
        if len({o.doc for o in options}) == 1:
            meaning = scope + options[0].doc
        else:
            meaning = "; ".join(f"`{n}`: {o.doc}" for n, o in pairs)
        defaults = [_code(o.default) if o.default is not None else o.unset for o in options]
        if len(set(defaults)) == 1:
            default = defaults[0]
        else:
            default = "; ".join(f"{d} ({n})" for n, d in zip(names, defaults))
        rows.append(_row(key, options[0].kind, default, meaning))
    return rows


def solver_table():
    """The markdown table of every ``[solver]`` key: type, default and meaning."""
    with_backend = [n for n, m in METHODS.items() if m.backends]
    maxiter = ", ".join(f"`{m.maxiter}` {n}" for n, m in METHODS.items())
    lines = [
        "| key | type | default | meaning |",
        "| --- | --- | --- | --- |",
        _method_row(),
        _row("backend", "string", "`\"cholmod\"` (a fallback when scikit-sparse is missing)",
             f"{_names(with_backend)} only: `\"cholmod\"`, `\"krylov\"` (CG + AMG, for "
             "sheets too large to factorise) or `\"scipy\"`"),
        _row("gtol", "number > 0", _code(GTOL),
             "converged when the gradient max-norm over the free coordinates is <= gtol k a "
             "(k the mean spring stiffness, a the lattice spacing): scale-free, the same "
             "sheet at any a and k stops at the same relative distance from its minimum"),
        _row("gtol_abs", "number > 0", "not set",
             "an absolute tolerance instead of `gtol`, in the gradient's own unit "
             "(energy / length)"),
        _row("maxiter", f"integer, 0 to {MAX_ITERATIONS:.0e}".replace("e+0", "e"), maxiter,
             "iteration limit of every relaxation"),
        *_option_rows(),
        _row("require_converged", "boolean", "`false`",
             "when true, a run that stops without converging is a failure (exit status 1); "
             "otherwise it only warns"),
    ]
    return "\n".join(lines) + "\n"


def update(path):
    """Rewrite the solver table of the markdown file ``path``; True if it changed."""
    path = Path(path)
    text = path.read_text()
    head, rest = text.split(BEGIN + "\n", 1)
    _, tail = rest.split(END, 1)
    new = head + BEGIN + "\n" + solver_table() + END + tail
    if new != text:
        path.write_text(new)
    return new != text


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        print(f"{arg}: {'rewritten' if update(arg) else 'current'}")
