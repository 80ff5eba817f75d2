"""Value checks of scene keys: each returns the clean value or raises SceneError naming the key.

Every checker takes the key as it is shown to the user (``"[lattice] rows"``) and the value
read from the scene; the message of the :class:`SceneError` starts with that key, e.g.
``[lattice] rows: expected an integer >= 2, got 'eight'``.

Examples
--------
>>> positive("[energy] k", 2)
2.0
>>> integer("[lattice] rows", "eight", 2)
Traceback (most recent call last):
...
springfem.errors.SceneError: [lattice] rows: expected an integer >= 2, got 'eight'
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from numbers import Integral, Real

import numpy as np

from springfem.errors import SceneError

__all__ = ["SceneError", "show", "is_int", "is_real", "integer", "number", "positive",
           "nonnegative", "boolean", "suggest", "choice", "string", "vector", "node",
           "node_list", "table", "check_keys"]


def show(value):
    """``repr(value)``, cut to 80 characters."""
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def is_int(v):
    """An integer that is not a bool."""
    return isinstance(v, Integral) and not isinstance(v, bool)


def is_real(v):
    """A real number that is not a bool."""
    return isinstance(v, Real) and not isinstance(v, bool)


def integer(key, v, lo):
    """An integer >= ``lo``, as int."""
    if not is_int(v) or v < lo:
        raise SceneError(key, f"expected an integer >= {lo}, got {show(v)}")
    return int(v)


def number(key, v, ok=None, want="a finite number"):
    """A finite real number (int or float, not bool) passing ``ok``, as float."""
    if not is_real(v) or not math.isfinite(v) or (ok is not None and not ok(v)):
        raise SceneError(key, f"expected {want}, got {show(v)}")
    return float(v)


def positive(key, v):
    """A finite number > 0, as float."""
    return number(key, v, lambda x: x > 0, "a number > 0")


def nonnegative(key, v):
    """A finite number >= 0, as float."""
    return number(key, v, lambda x: x >= 0, "a number >= 0")


def boolean(key, v):
    """``true`` or ``false``."""
    if not isinstance(v, bool):
        raise SceneError(key, f"expected true or false, got {show(v)}")
    return v


def suggest(word, choices):
    """`` (did you mean 'x'?)`` for the closest of ``choices``, or an empty string."""
    close = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def choice(key, v, choices):
    """One of the strings ``choices``."""
    if not isinstance(v, str) or v not in choices:
        hint = suggest(v, choices) if isinstance(v, str) else ""
        listed = ", ".join(repr(c) for c in choices)
        raise SceneError(key, f"expected one of {listed}, got {show(v)}{hint}")
    return v


def string(key, v, suffix=None):
    """A non-empty string without NUL bytes, ending in ``suffix`` (any case) when given."""
    if not isinstance(v, str) or not v:
        raise SceneError(key, f"expected a non-empty string, got {show(v)}")
    if "\0" in v:
        raise SceneError(key, f"{show(v)} holds a NUL byte, which no file name may hold")
    if suffix and not v.lower().endswith(suffix):
        raise SceneError(key, f"expected a file name ending in {suffix!r}, got {show(v)}")
    return v


def vector(key, v, nonzero=False):
    """Three finite numbers (not all zero when ``nonzero``), as a list of floats."""
    v = v.tolist() if isinstance(v, np.ndarray) else v
    if (not isinstance(v, list | tuple) or len(v) != 3
            or not all(is_real(c) and math.isfinite(c) for c in v)):
        raise SceneError(key, f"expected a list of 3 finite numbers, got {show(v)}")
    if nonzero and not any(v):
        raise SceneError(key, "must not be the zero vector")
    return [float(c) for c in v]


def node(key, v, n):
    """A node index in ``[0, n)``."""
    if not is_int(v) or not 0 <= v < n:
        raise SceneError(key, f"expected a node index in [0, {n}) (the lattice has {n} nodes), "
                              f"got {show(v)}")
    return int(v)


def node_list(key, v, n, allow_all=False):
    """A list of distinct node indices in ``[0, n)`` (or ``"all"`` when ``allow_all``).

    The check is linear in the length of the list (numpy): the first bad entry is named,
    ``key[j]``, then the smallest index listed twice.
    """
    if allow_all and isinstance(v, str) and v == "all":
        return "all"
    want = '"all" or a non-empty list of node indices' if allow_all else "a list of node indices"
    v = v.tolist() if isinstance(v, np.ndarray) else v
    if not isinstance(v, list | tuple) or (allow_all and not v):
        raise SceneError(key, f"expected {want}, got {show(v)}")
    if not v:
        return []
    types = set(map(type, v))
    nodes = _indices(key, v, n, types)
    ordered = np.sort(nodes)
    dup = ordered[1:][ordered[1:] == ordered[:-1]]
    if len(dup):
        raise SceneError(key, f"node {int(dup[0])} is listed more than once")
    return list(v) if types <= {int} else nodes.tolist()


def _indices(key, v, n, types):
    """``v`` as an int64 array of indices in ``[0, n)``; SceneError at the first bad entry."""
    if all(t is int or issubclass(t, np.integer) for t in types):
        ok = np.ones(len(v), dtype=bool)  # integers all (a bool is not one)
    else:
        ok = np.fromiter((is_int(i) for i in v), dtype=bool, count=len(v))
    if ok.all():
        try:
            nodes = np.array(v, dtype=np.int64)
        except OverflowError:  # beyond int64: out of range
            ok = np.fromiter((0 <= i < n for i in v), dtype=bool, count=len(v))
        else:
            ok = (nodes >= 0) & (nodes < n)
            if ok.all():
                return nodes
    j = int(np.argmin(ok))
    node(f"{key}[{j}]", v[j], n)  # raises, with the message of a single index
    raise AssertionError(f"{key}[{j}] = {v[j]!r} passed the check of a single index")


def table(where, v):
    """A mapping with string keys."""
    if not isinstance(v, Mapping):
        raise SceneError(where, f"expected a table, got {show(v)}")
    for key in v:
        if not isinstance(key, str):
            raise SceneError(where, f"keys must be strings, got {show(key)}")
    return v


def check_keys(where, t, known, variant=None, what="type"):
    """Reject unknown keys (with a suggestion) and keys of another variant.

    Parameters
    ----------
    where : str
        The table as shown, ``"[lattice]"`` (or a record, ``"[loads] radial"``).
    t : mapping
        The table as given.
    known : dict
        Key -> the variants it applies to (None: all).
    variant : str, optional
        The table's variant (its ``type``, ``bending``, ``method``).
    what : str
        What the variant is called in the message (``"type"``, ``"protocol type"``).
    """
    sep = "." if " " in where else " "  # "[lattice] rows", "[loads] radial.axis"
    for key in t:
        if key not in known:
            hint = suggest(key, known) or f" (known keys: {', '.join(known)})"
            raise SceneError(f"{where}{sep}{key}", f"unknown key{hint}")
    for key, kinds in known.items():
        if key in t and kinds is not None and variant not in kinds:
            which = " or ".join(repr(k) for k in kinds)
            raise SceneError(f"{where}{sep}{key}", f"applies only to {what} {which}, "
                                               f"not {variant!r}")
