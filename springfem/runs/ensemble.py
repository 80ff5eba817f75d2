"""Ensembles: one task function over a list of parameter dicts, and their summaries.

Results that depend on which energy minimum a relaxation finds (eta, hysteresis,
bistability) are quoted over ensembles of start seeds and lattice seeds (docs/model.md).
:func:`run` maps one *task*, a picklable top-level function ``task(params) -> dict``,
over a list of parameter dicts through any executor with a ``concurrent.futures``-style
``map(fn, iterable)``: serial by default, a ``ProcessPoolExecutor``, or a Dask client (whose
``map`` returns futures, which are resolved here). Results always come back in input order.
:func:`summarise` groups rows and reports per group the mean, its standard error and the
spread (min, max, sample standard deviation).

Examples
--------
>>> rows = run(_square, grid(x=[1, 2, 3], group=["a"]))
>>> [r["x2"] for r in rows]
[1, 4, 9]
>>> s = summarise(rows, by=["group"], values=["x2"])[0]
>>> s["group"], s["count"], s["x2_mean"], s["x2_min"], s["x2_max"]
('a', 3, 4.666666666666667, 1.0, 9.0)
"""

from __future__ import annotations

import itertools
import json
import logging
import math
from collections.abc import Mapping

import numpy as np

__all__ = ["grid", "run", "stats", "summarise", "STATS"]

_log = logging.getLogger(__name__)

#: The statistics :func:`stats` reports, in column order.
STATS = ("mean", "se", "std", "min", "max")


def _square(params):
    """Example task (for the doctests): ``x2 = x^2``."""
    return {"x2": params["x"] ** 2}


def grid(**axes):
    """Cartesian product of parameter values as a list of dicts (last axis fastest).

    Parameters
    ----------
    **axes : iterable
        One iterable of values per parameter name.

    Returns
    -------
    list of dict

    Examples
    --------
    >>> grid(n=[4, 6], seed=range(2))
    [{'n': 4, 'seed': 0}, {'n': 4, 'seed': 1}, {'n': 6, 'seed': 0}, {'n': 6, 'seed': 1}]
    """
    names = list(axes)
    values = [list(v) for v in axes.values()]
    return [dict(zip(names, combo)) for combo in itertools.product(*values)]


def _resolve(item):
    """A result, or the result of a future (Dask's ``Client.map`` returns futures)."""
    result = getattr(item, "result", None)
    return result() if callable(result) and not isinstance(item, Mapping) else item


def run(task, params, *, executor=None, callback=None, merge=True, store=None):
    """Run ``task`` on every parameter dict; return the results in input order.

    Parameters
    ----------
    task : callable
        ``task(params) -> dict``. With a process or distributed executor it must be
        picklable: a top-level function (no lambda, no closure), with picklable params and
        results (plain numbers, strings, numpy arrays).
    params : sequence of dict
        One dict per realisation (seeds, sizes, ...).
    executor : object, optional
        Anything with ``map(fn, iterable)`` returning results (``concurrent.futures``
        executors) or futures with ``.result()`` (a Dask client), in input order. Default:
        serial, in this process, in order.
    callback : callable, optional
        Called as ``callback(done, total)`` after each result is collected.
    merge : bool
        Return ``{**params, **result}`` per realisation (the result's keys win), so that each
        row carries its parameters; otherwise the bare results.
    store : springfem.runs.store.Store, optional
        A results directory: a task whose parameters have a record there is not run again
        (its result is read back), and every other result is written to it as soon as it
        is collected, so that a long ensemble stopped part-way resumes where it stopped.
        Parameter values must then be scalars (numbers, strings, booleans).

    Returns
    -------
    list of dict
        One row per parameter dict, in the order of ``params``.

    Raises
    ------
    ValueError
        If ``params`` holds something that is not a dict, or a task returns a non-dict.
    """
    params = list(params)
    for k, p in enumerate(params):
        if not isinstance(p, Mapping):
            raise ValueError(f"params[{k}] must be a dict of parameters, got {type(p).__name__}")
    results = [None] * len(params)
    if store is not None:
        results = [_stored(store, p) for p in params]
    todo = [k for k, r in enumerate(results) if r is None]
    done = len(params) - len(todo)
    if done:
        _log.info("%d of %d tasks read back from the results directory %s, %d to run",
                  done, len(params), store.path, len(todo))
        if callback is not None:
            callback(done, len(params))
    run_params = [params[k] for k in todo]
    mapped = map(task, run_params) if executor is None else executor.map(task, run_params)
    collected = 0
    for k, item in zip(todo, mapped):
        result = _resolve(item)
        if not isinstance(result, Mapping):
            raise ValueError(f"task {getattr(task, '__name__', task)!r} returned "
                             f"{type(result).__name__} for params[{k}], expected a dict")
        results[k] = dict(result)
        if store is not None:
            store.write_record(params[k], results[k])
        collected += 1
        if callback is not None:
            callback(done + collected, len(params))
    if collected != len(todo):
        raise ValueError(f"the executor returned {collected} results for {len(todo)} tasks")
    return [{**p, **r} if merge else r for p, r in zip(params, results)]


def _stored(store, params):
    """The result a results directory holds for ``params``, or None."""
    from springfem.runs.store import task_id

    row = store.record(task_id(params))
    if row is None:
        return None
    return {**json.loads(row["result_json"]), "time_s": row["time_s"]}


def stats(values):
    """Count, mean, standard error of the mean and spread of a sample.

    Parameters
    ----------
    values : array_like, shape (n,)
        The sample; NaN entries (failed or undefined realisations) are left out.

    Returns
    -------
    dict
        ``n`` (finite values used), ``mean``, ``se`` (``std / sqrt(n)``), ``std`` (sample
        standard deviation, ``ddof = 1``), ``min``, ``max``. ``se`` and ``std`` are NaN for
        ``n < 2``; everything but ``n`` is NaN for ``n = 0``.

    Examples
    --------
    >>> s = stats([1.0, 2.0, 3.0, float("nan")])
    >>> s["n"], s["mean"], s["std"], round(s["se"], 6)
    (3, 2.0, 1.0, 0.57735)
    """
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    n = len(v)
    out = {"n": n, **dict.fromkeys(STATS, math.nan)}
    if n:
        out.update(mean=float(v.mean()), min=float(v.min()), max=float(v.max()))
    if n > 1:
        std = float(v.std(ddof=1))
        out.update(std=std, se=std / math.sqrt(n))
    return out


def summarise(rows, by, values):
    """Group rows by the values of some keys and summarise other keys per group.

    Parameters
    ----------
    rows : sequence of dict
        E.g. the output of :func:`run`.
    by : sequence of str
        Keys whose values define a group (in order of first appearance in ``rows``).
    values : sequence of str
        Numeric keys to summarise.

    Returns
    -------
    list of dict
        One dict per group: the ``by`` keys, ``count`` (rows in the group), and for each value
        key ``<key>_<stat>`` for every stat of :data:`STATS` (see :func:`stats`; NaN values
        are left out of the statistics).

    Raises
    ------
    ValueError
        If a row lacks one of the keys.
    """
    by, values = list(by), list(values)
    groups = {}
    for k, row in enumerate(rows):
        missing = [key for key in by + values if key not in row]
        if missing:
            raise ValueError(f"rows[{k}] has no key(s) {missing}")
        groups.setdefault(tuple(row[key] for key in by), []).append(row)
    out = []
    for key, members in groups.items():
        entry = {**dict(zip(by, key)), "count": len(members)}
        for name in values:
            s = stats([m[name] for m in members])
            entry.update({f"{name}_{stat}": s[stat] for stat in STATS})
        out.append(entry)
    return out
