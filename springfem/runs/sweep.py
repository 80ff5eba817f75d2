"""Sweeps: a scene run for every combination of parameter values, in parallel on Dask.

A sweep is a scene plus parameters, each a dotted scene path and a list of values
(:func:`parse_param`: ``lattice.seed=0:15`` is ``range(0, 15)``, ``lattice.size=4,6,8`` a
list). Every combination (:func:`expand`, the first parameter varying slowest) is one task,
validated before anything runs (:func:`plan`) and run by :func:`run_task`, serially or on a
Dask cluster through :class:`~springfem.runs.executor.DaskExecutor`; every finished task is one
record of a :class:`springfem.runs.store.Store`. Re-running a sweep into the same directory runs
only the tasks without a record.

Parallel results equal serial ones record for record: a task is a pure function of its
resolved scene (seeded, no shared state), run in a process of its own, and its files are
written in a temporary folder and shipped back with the result, so the workers need no
shared file system with the process that writes the store (checkpoints of long protocols
do use ``DIR/checkpoints``: on a cluster, put DIR on a shared file system to resume them).

:class:`~springfem.runs.executor.DaskExecutor` (:mod:`springfem.runs.executor`, re-exported here
with :class:`~springfem.errors.SchedulerError` and :data:`CONNECT_TIMEOUT`) runs the tasks on a
Dask scheduler.
"""

from __future__ import annotations

import copy
import itertools
import json
import logging
import math
import os
import socket
import sys
import tempfile
import time
import tomllib
from collections.abc import Mapping
from pathlib import Path

from springfem.errors import SceneError, SchedulerError
from springfem.io.atomic import write_atomic
from springfem.progress import showing, stage
from springfem.runs.ensemble import grid
from springfem.runs.executor import CONNECT_TIMEOUT, DaskExecutor
from springfem.runs.fingerprint import Fingerprint
from springfem.runs.memory import check_scene
from springfem.runs.store import Store, task_id, timestamp
from springfem.scene import TABLES, load_scene, read_toml, run_scene
from springfem.scene.run import check_output_names

#: The library's messages (a re-run that finds its record, a damaged record moved aside).
_log = logging.getLogger(__name__)

__all__ = ["parse_param", "count_tasks", "expand", "apply_params", "plan", "run_task",
           "prepare", "execute", "sweep", "DaskExecutor", "SchedulerError", "CONNECT_TIMEOUT",
           "stored_run", "MAX_TASKS"]

#: The most tasks a sweep plans unless told otherwise (``springfem sweep --max-tasks N``).
MAX_TASKS = 10**5

# --------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------


def _value(text):
    """A TOML scalar (integer, float, boolean, quoted string), else the text itself."""
    try:
        v = tomllib.loads(f"v = {text}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):  # nested deeper than the parser goes
        return text
    return v if isinstance(v, bool | int | float | str) else text


def parse_param(text):
    """Parse ``--param KEY=VALUES``.

    Parameters
    ----------
    text : str
        ``table.key=VALUES``: VALUES is ``a:b`` (integers a, a+1, ..., b-1), ``a:b:step``,
        or a comma-separated list of TOML scalars (bare words are strings).

    Returns
    -------
    key : str
        The dotted scene path.
    values : list or range
        A range for ``a:b`` and ``a:b:step``, not expanded (:func:`count_tasks` counts it).

    Raises
    ------
    SceneError
        Naming the parameter, for a malformed key or value list.

    Examples
    --------
    >>> parse_param("lattice.seed=0:4")
    ('lattice.seed', range(0, 4))
    >>> parse_param("energy.bending=none,paper")
    ('energy.bending', ['none', 'paper'])
    >>> parse_param("lattice.spread=0.1,0.2")
    ('lattice.spread', [0.1, 0.2])
    """
    where = f"--param {text}"
    key, sep, spec = text.partition("=")
    key, spec = key.strip(), spec.strip()
    parts = key.split(".")
    if not sep or len(parts) < 2 or not all(parts):
        raise SceneError(where, "expected TABLE.KEY=VALUES, e.g. lattice.seed=0:10 or "
                                "lattice.size=4,6,8")
    if parts[0] not in TABLES:
        raise SceneError(where, f"unknown table {parts[0]!r} (tables: {', '.join(TABLES)})")
    if not spec:
        raise SceneError(where, "no values")
    if ":" in spec and "," not in spec and not spec.startswith(('"', "'")):
        bounds = [_value(b) for b in spec.split(":")]
        if len(bounds) not in (2, 3) or not all(isinstance(b, int) and not isinstance(b, bool)
                                                for b in bounds):
            raise SceneError(where, "a range is a:b or a:b:step with integers a, b, step")
        if len(bounds) == 3 and bounds[2] == 0:
            raise SceneError(where, "the step of a range must not be 0")
        values = range(*bounds)
        if not values:
            raise SceneError(where, f"the range {spec} is empty (a:b runs from a to b - 1)")
        return key, values
    values = [_value(v.strip()) for v in spec.split(",")]
    if any(v == "" for v in values):
        raise SceneError(where, "empty value in the list")
    return key, values


def _size(values):
    """The number of values (a range as long as it is, without expanding it)."""
    try:
        return len(values)
    except OverflowError:  # a range longer than sys.maxsize
        return max(0, -((values.start - values.stop) // values.step))


def count_tasks(params):
    """The number of combinations of parameter values, counted without expanding them.

    Examples
    --------
    >>> count_tasks({"lattice.seed": range(10**9), "lattice.size": [4, 6]})
    2000000000
    """
    return math.prod(_size(v) for v in params.values())


def _check_count(params, max_tasks):
    """SceneError naming the parameters when they make more than ``max_tasks`` tasks."""
    n = count_tasks(params)
    if n > max_tasks:
        sizes = " x ".join(str(_size(v)) for v in params.values())
        product = f"{sizes} = {n}" if len(params) > 1 else f"{n}"
        raise SceneError(f"--param {', '.join(params)}",
                         f"{product} combinations, more than the {max_tasks} tasks a sweep may "
                         "have: sweep fewer values, or raise the limit with --max-tasks N")


def expand(params):
    """Every combination of parameter values, the first parameter varying slowest.

    Parameters
    ----------
    params : dict
        Dotted key -> list of values.

    Returns
    -------
    list of dict
        One dict per task (dotted key -> value); ``[{}]`` for no parameters.

    Examples
    --------
    >>> expand({"lattice.size": [4, 6], "lattice.seed": [0, 1]})[:3]
    [{'lattice.size': 4, 'lattice.seed': 0}, {'lattice.size': 4, 'lattice.seed': 1}, \
{'lattice.size': 6, 'lattice.seed': 0}]
    """
    return grid(**params)


def apply_params(scene, params):
    """A copy of a raw scene dict with dotted keys set, e.g. ``lattice.seed = 3``.

    ``lattice.size`` replaces the scene's ``rows`` and ``cols``, and ``lattice.rows`` or
    ``lattice.cols`` a scene's ``size``: the swept value wins over the shorthand.

    Examples
    --------
    >>> apply_params({"lattice": {"rows": 8, "cols": 8}}, {"lattice.size": 4})
    {'lattice': {'size': 4}}
    """
    out = copy.deepcopy(dict(scene))
    lattice = out.get("lattice")
    if isinstance(lattice, dict):
        if "lattice.size" in params:
            lattice.pop("rows", None)
            lattice.pop("cols", None)
        elif {"lattice.rows", "lattice.cols"} & set(params) and "size" in lattice:
            n = lattice.pop("size")
            lattice.update(rows=n, cols=n)
    for key, value in params.items():
        *tables, name = key.split(".")
        node = out
        for j, t in enumerate(tables):
            node = node.setdefault(t, {})
            if not isinstance(node, dict):
                raise SceneError(f"--param {key}", f"{'.'.join(tables[:j + 1])} is not a table")
        node[name] = value
    return out


def _read_scene(scene):
    """(raw dict, base folder, file name or None) of a scene path or dict."""
    if isinstance(scene, Mapping):
        return dict(scene), Path.cwd(), None
    raw, path = read_toml(scene)
    return raw, path.parent, str(path.resolve())


def plan(scene, params, *, max_tasks=MAX_TASKS):
    """Validate a sweep: the resolved scene of every task, before anything runs.

    The combinations are counted first (:func:`count_tasks`) and made one at a time.

    Parameters
    ----------
    scene : path-like or mapping
        The base scene (TOML file or dict, as :func:`springfem.scene.load_scene` takes).
    params : dict
        Dotted key -> list (or range) of values.
    max_tasks : int
        The most combinations planned (default :data:`MAX_TASKS`).

    Returns
    -------
    raw : dict
        The base scene as parsed (the identity of its results directory).
    scene_file : str or None
    tasks : list of dict
        ``{"task": id, "params": {...}, "scene": resolved scene}``, in sweep order.

    Raises
    ------
    SceneError
        For an invalid base scene or task, the message prefixed with the task's values, or
        more than ``max_tasks`` combinations (naming the parameters).
    """
    _check_count(params, max_tasks)
    raw, base, scene_file = _read_scene(scene)
    tasks = []
    for combo in itertools.product(*params.values()):
        p = dict(zip(params, combo))
        try:
            resolved = load_scene(apply_params(raw, p), base_dir=base)
        except SceneError as err:
            if not p:
                raise
            where = ", ".join(f"{k}={v!r}" for k, v in p.items())
            raise SceneError(err.key, f"{err.message} (task {where})") from None
        tasks.append({"task": task_id(p), "params": p, "scene": resolved})
    return raw, scene_file, tasks


def _seeds(tasks):
    """Dotted key -> sorted seeds used by the tasks (``lattice.seed``, ``start.seed``, ...)."""
    out = {}
    for t in tasks:
        for table in ("lattice", "start", "protocol"):
            if "seed" in t["scene"][table]:
                out.setdefault(f"{table}.seed", set()).add(t["scene"][table]["seed"])
    return {k: sorted(v) for k, v in out.items()}


# --------------------------------------------------------------------------------------
# one task
# --------------------------------------------------------------------------------------


def _relocate(value, old, new):
    """``value`` with strings under folder ``old`` rewritten under ``new`` (recursively)."""
    if isinstance(value, str) and value.startswith(old):
        return new + value[len(old):]
    if isinstance(value, dict):
        return {k: _relocate(v, old, new) for k, v in value.items()}
    if isinstance(value, list):
        return [_relocate(v, old, new) for v in value]
    return value


def run_task(task, checkpoint=None):
    """Run one task of a sweep (on a Dask worker or here).

    Parameters
    ----------
    task : dict
        An entry of :func:`plan` (``task``, ``params``, ``scene``).
    checkpoint : str, optional
        Checkpoint folder of the long protocols (:meth:`springfem.runs.store.Store.checkpoint`).

    Returns
    -------
    dict
        ``task``, ``params``, ``result`` (the JSON-able result; file paths relative to
        the results directory, ``tasks/<task>/...``), ``files`` (relative path -> bytes of
        every file the task wrote), ``host``, ``time_s``.
    """
    with tempfile.TemporaryDirectory(prefix="springfem-task-") as tmp:
        result = run_scene(task["scene"], out_dir=tmp, checkpoint=checkpoint)
        files = {str(p.relative_to(tmp)): p.read_bytes()
                 for p in sorted(Path(tmp).rglob("*")) if p.is_file()}
        result = _relocate(result, tmp, f"tasks/{task['task']}")
    return {"task": task["task"], "params": task["params"], "result": result, "files": files,
            "host": socket.gethostname(), "time_s": result["time_s"]}


def _commit(store, out):
    """Write a finished task's files, then its record (the record commits the task)."""
    folder = store.task_dir(out["task"])
    for name, data in out["files"].items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, data)
    store.write_record(out["params"], out["result"], time_s=out["time_s"], host=out["host"])


# --------------------------------------------------------------------------------------
# the sweep
# --------------------------------------------------------------------------------------


def _describe(params):
    return " ".join(f"{k}={v}" for k, v in params.items()) or "(the scene)"


def _log_task(log, k, n, out):
    r = out["result"]
    state = "converged" if r.get("converged") else "NOT converged"
    log(f"[{k}/{n}] {_describe(out['params'])}: energy {r.get('energy', math.nan):.6e}, "
        f"{state}, {out['time_s']:.2f} s")


def _fingerprint(scene, raw, tasks):
    """The :class:`~springfem.runs.fingerprint.Fingerprint` of the planned tasks of a scene."""
    base = Path.cwd() if isinstance(scene, Mapping) else Path(os.fspath(scene)).parent
    return Fingerprint(tasks, resolve=lambda p: load_scene(apply_params(raw, p), base_dir=base))


def prepare(scene, params, out, *, max_memory=None, max_tasks=MAX_TASKS, fresh=False):
    """Validate a sweep and open its results directory, before any cluster starts.

    Parameters
    ----------
    scene : path-like or mapping
        The base scene.
    params : dict
        Dotted key -> list of values (:func:`parse_param`).
    out : path-like
        The results directory (:class:`springfem.runs.store.Store`).
    max_memory : float, optional
        Bytes one task may use (:func:`springfem.runs.memory.check_scene`; default the
        available memory).
    max_tasks : int
        The most tasks planned (:func:`plan`).
    fresh : bool
        Discard what the results directory holds and start it again (``--fresh``).

    Returns
    -------
    dict
        ``store``, ``tasks`` (every task, :func:`plan`), ``todo`` (those without a good
        record), ``quarantined`` (list of (moved to, why) of the damaged records found).

    Raises
    ------
    SceneError
        For an invalid scene or parameter, a results directory that is not usable or holds
        another sweep, or results made from other inputs (:class:`springfem.errors.StoreError`).
    """
    t0, started = time.perf_counter(), timestamp()
    raw, scene_file, tasks = plan(scene, params, max_tasks=max_tasks)
    for t in tasks:
        check_scene(t["scene"], max_memory)
        check_output_names(t["scene"])
    store = Store.open(out, raw, scene_file=scene_file, params=params,
                       tasks=[t["params"] for t in tasks],
                       fingerprint=_fingerprint(scene, raw, tasks), fresh=fresh)
    store.add_seeds(_seeds(tasks))
    quarantined = store.verify()  # damaged records: moved aside, their tasks run again
    done = store.done()
    return {"store": store, "tasks": tasks, "todo": [t for t in tasks if t["task"] not in done],
            "quarantined": quarantined, "t0": t0, "started": started}


def sweep(scene, params, out, *, executor=None, log=None, progress=None):
    """Run a sweep into a results directory, skipping the tasks it already holds.

    ``sweep(scene, params, out)`` is ``execute(prepare(scene, params, out))``.

    Parameters
    ----------
    scene, params, out
        As :func:`prepare` takes them.
    executor, log, progress
        As :func:`execute` takes them.

    Returns
    -------
    dict
        As :func:`execute` returns it.
    """
    return execute(prepare(scene, params, out), executor=executor, log=log, progress=progress)


def execute(prepared, *, executor=None, log=None, progress=None):
    """Run the tasks of a prepared sweep that have no record; write each record.

    Parameters
    ----------
    prepared : dict
        From :func:`prepare`.
    executor : DaskExecutor, optional
        Where the tasks run; default serially in this process.
    log : callable, optional
        Called with one line of text per finished task.
    progress : None, bool or file-like
        A bar named ``sweep`` over the tasks to run, with ETA (:mod:`springfem.progress`).
        None (default): as the code around it, off unless turned on; True: on
        ``sys.stderr``; a stream: there. The tasks' own relaxations are not shown.

    Returns
    -------
    dict
        ``n_tasks``, ``n_skipped`` (already done), ``n_done`` (run now), ``n_failed``,
        ``failures`` (list of (params, message)), ``not_converged`` (records run now that
        did not converge), ``wall_s``, ``store``.

    Raises
    ------
    OSError
        When a record cannot be written (a full disk): the finished records are kept.
    """
    store, tasks, todo = prepared["store"], prepared["tasks"], prepared["todo"]
    t0, started = prepared["t0"], prepared["started"]
    log = log or (lambda text: None)
    summary = {"n_tasks": len(tasks), "n_skipped": len(tasks) - len(todo), "n_done": 0,
               "n_failed": 0, "failures": [], "not_converged": 0, "store": store}
    ckpt = {t["task"]: str(store.checkpoint(t["task"]).path) for t in todo}

    def finished(out):
        errors = out["result"].get("write_errors")
        if errors:  # no record: a re-run redoes the task and its files
            failed({"params": out["params"]}, OSError(f"files not written: {errors}"))
            return
        _commit(store, out)
        bar.update()
        summary["n_done"] += 1
        summary["not_converged"] += not out["result"].get("converged", True)
        _log_task(log, summary["n_done"] + summary["n_failed"], len(todo), out)

    def failed(task, err):
        summary["n_failed"] += 1
        bar.update()
        message = f"{type(err).__name__}: {err}"
        summary["failures"].append((task["params"], message))
        log(f"[{summary['n_done'] + summary['n_failed']}/{len(todo)}] "
            f"{_describe(task['params'])}: FAILED ({message})")

    try:
        with stage("sweep", total=len(todo), progress=progress, unit="task") as bar, \
                showing(False):
            _run_tasks(todo, ckpt, executor, finished, failed)
    finally:
        summary["wall_s"] = time.perf_counter() - t0
        try:
            store.add_run(command="sweep", started=started, finished=timestamp(),
                          wall_s=summary["wall_s"], scheduler=_scheduler_name(executor),
                          workers=None if executor is None else executor.n_workers,
                          n_tasks=len(tasks), n_skipped=summary["n_skipped"],
                          n_done=summary["n_done"], n_failed=summary["n_failed"],
                          argv=sys.argv[1:])
        except (OSError, AttributeError):
            pass  # the manifest is a log here: a failed update must not hide the real error
    return summary


def _run_tasks(todo, ckpt, executor, finished, failed):
    """Run every task of ``todo``, serially or on ``executor``; report each to ``finished``
    (its output) or ``failed`` (the task and the exception)."""
    if executor is None:
        for task in todo:
            try:
                out = run_task(task, ckpt[task["task"]])
            except OSError:
                raise  # a full disk or an unwritable folder: stop, keep what is done
            except Exception as err:  # a failed run: report it, go on with the others
                failed(task, err)
                continue
            finished(out)
        return
    futures = {executor.submit(run_task, t, ckpt[t["task"]]): t for t in todo}
    for future in executor.as_completed(list(futures)):
        task = futures[future]
        try:
            out = future.result()
        except Exception as err:
            failed(task, err)
            continue
        finally:
            future.release()
        finished(out)


def _scheduler_name(executor):
    return "none" if executor is None else getattr(executor, "scheduler", type(executor).__name__)


# --------------------------------------------------------------------------------------
# `springfem run --results DIR`
# --------------------------------------------------------------------------------------


def stored_run(results, scene_file, fresh=False):
    """A ``run_scene``-like function that keeps its result in a results directory.

    Parameters
    ----------
    results : path-like
        The results directory; its one task is the scene itself (no parameters).
    scene_file : path-like or mapping
        The scene as given on the command line (its parsed tables are the identity of the
        directory).
    fresh : bool
        Discard what the results directory holds and start it again (``--fresh``).

    Returns
    -------
    callable
        ``run(scene, out_dir=None, callback=None) -> result``: opens the store (a
        :class:`springfem.errors.StoreError` for a directory of another scene or other
        inputs, :class:`~springfem.runs.fingerprint.Fingerprint`), returns the
        stored result if the task is done, else runs the scene with checkpoints (files go
        to ``out_dir``, default ``DIR/tasks/<task>``) and writes its record.
    """
    def run(scene, out_dir=None, callback=None):
        raw, _, name = _read_scene(scene_file)
        task = {"task": task_id({}), "params": {}, "scene": load_scene(scene)}
        store = Store.open(results, raw, scene_file=name, params={}, tasks=[{}],
                           fingerprint=Fingerprint([task]), fresh=fresh)
        for where, why in store.verify():
            _log.warning("damaged record (%s) moved to %s; running the scene again", why, where)
        tid = task_id({})
        done = store.record(tid)
        if done is not None:
            _log.info("%s: already done (finished %s); showing the stored result", results,
                     done["finished"])
            return {**json.loads(done["result_json"]), "time_s": done["time_s"]}
        t0, started = time.perf_counter(), timestamp()
        folder = store.task_dir(tid) if out_dir is None else Path(out_dir)
        result = run_scene(scene, out_dir=folder, callback=callback,
                           checkpoint=store.checkpoint(tid))
        stored = result
        if out_dir is None:
            stored = _relocate(result, str(folder), f"tasks/{tid}")
        store.write_record({}, stored)
        store.add_seeds(_seeds([{"scene": load_scene(scene)}]))
        store.add_run(command="run", started=started, finished=timestamp(),
                      wall_s=time.perf_counter() - t0, scheduler="none", workers=None,
                      n_tasks=1, n_skipped=0, n_done=1, n_failed=0, argv=sys.argv[1:])
        return result
    return run

