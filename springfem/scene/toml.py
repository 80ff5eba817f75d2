"""TOML text of scenes and other nested tables (``springfem run --print-scene``, VTU metadata)."""

from __future__ import annotations

import json
import re
from collections.abc import Mapping

import numpy as np

from springfem.protocols.checks import is_int, is_real
from springfem.solvers.methods import METHODS

__all__ = ["dumps_scene", "dumps_toml", "toml_value", "UNSET_NOTES"]

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _toml_key(key):
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key, ensure_ascii=False)


def toml_value(v):
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if is_int(v):
        return str(int(v))
    if is_real(v):
        return repr(float(v))  # 'inf', '-inf', 'nan' and '1e-10' are valid TOML too
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # JSON escapes are TOML basic-string escapes
    if isinstance(v, Mapping):
        items = ", ".join(f"{_toml_key(k)} = {toml_value(x)}" for k, x in v.items()
                          if x is not None)
        return "{ " + items + " }" if items else "{}"
    if isinstance(v, list | tuple | np.ndarray):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


#: Comments that :func:`dumps_scene` writes for keys without a value.
UNSET_NOTES = {"node": "automatic: the interior apex nearest the middle of the sheet",
               "radial": "none", "wall": "none", "vtu": "not written", "png": "not written",
               "gtol_abs": "none: gtol (units of k a) applies"}


def dumps_scene(scene):
    """A resolved scene as TOML text, unset keys explained in comments (``--print-scene``).

    An unset option of the ``[solver]`` method shows the method's default (from
    :data:`springfem.solvers.methods.METHODS`) or, where the method chooses, how.
    """
    notes = dict(UNSET_NOTES)
    method = scene.get("solver", {}).get("method")
    if method in METHODS:
        for o in METHODS[method].all_options():
            notes[f"solver.{o.name}"] = (f"the default of {method}, {toml_value(o.default)}"
                                         if o.default is not None else o.doc)
    return dumps_toml(scene, notes=notes)


def dumps_toml(data, notes=None):
    """Write a nested dict of tables as TOML text (keys holding None become comments).

    Top-level values that are dicts become ``[tables]``; dicts nested deeper become inline
    tables, lists of dicts arrays of inline tables. ``tomllib.loads(dumps_toml(d))`` gives
    back ``d`` without its None values; ``notes`` maps such keys (``"key"``, or
    ``"table.key"`` first) to their comment text.

    Examples
    --------
    >>> print(dumps_toml({"lattice": {"type": "random", "rows": 8}, "output": {"vtu": None}}))
    [lattice]
    type = "random"
    rows = 8
    <BLANKLINE>
    [output]
    # vtu: not set
    <BLANKLINE>
    """
    lines = [f"{_toml_key(k)} = {toml_value(v)}" for k, v in data.items()
             if v is not None and not isinstance(v, Mapping)]
    for name, table in data.items():
        if not isinstance(table, Mapping):
            continue
        if lines:
            lines.append("")
        lines.append(f"[{_toml_key(name)}]")
        for key, v in table.items():
            if v is None:
                notes = notes or {}
                text = f"# {key}: {notes.get(f'{name}.{key}', notes.get(key, 'not set'))}"
            else:
                text = f"{_toml_key(key)} = {toml_value(v)}"
            lines.append(text)
    return "\n".join(lines) + "\n"
