"""Results directories: a manifest, one Parquet record per finished task, the task files.

A results directory holds everything a run or a sweep produced::

    DIR/manifest.json              scene, springfem version, git commit, tasks, seeds,
                                   the fingerprint of the inputs, machine and the
                                   timings of every run into DIR
    DIR/records/<task>.parquet     one record (one row) per finished task
    DIR/tasks/<task>/...           the task's files ([output] VTU, PNG, PVD series)
    DIR/checkpoints/<task>/...     per-step state of a long protocol while it runs
    DIR/quarantine/...             records found damaged, moved aside (their tasks re-run)
    DIR/.lock                      held (``fcntl``) by the process writing into DIR

``<task>`` is :func:`task_id` of the task's parameter values, so the same parameters always
map to the same record, whatever order or subset of a sweep runs.

Why one Parquet file per record: a finished task is committed by a single ``os.replace``
of a complete file (:func:`springfem.io.atomic.write_atomic`: write a temporary file,
fsync, rename), which is atomic on POSIX file systems. A crash or a SIGKILL at any moment leaves
either the complete record or no record (plus a temporary file whose name never matches
``*.parquet`` and which is removed on the next open), never a half-written record read as
good; resuming is "run every task without a good record", with no journal or writer
process. A record damaged outside springfem (truncated, emptied, overwritten) is found
when a sweep resumes (:meth:`Store.verify`: it must read, hold one row of its own task
and the directory's scene digest), moved to ``DIR/quarantine/`` and its task re-run.
Resuming is refused (:class:`StoreError`, naming what changed) when the records could mix
results of different inputs: another scene, another springfem version, or another
fingerprint (:mod:`springfem.runs.fingerprint`: the content of the files the scene reads,
the resolved scenes with springfem's defaults); ``fresh=True`` (``--fresh``) empties the
directory and starts it again. A manifest that does not have the types it must have is
damaged (:class:`StoreError` too), never a traceback later.
One process at a time writes into a directory: :meth:`Store.open` takes an ``fcntl`` lock
on ``DIR/.lock`` (released when the process ends, also by ``kill -9``, so a stale lock
never blocks) and refuses, naming the holder's PID, when another process holds it.
Parquet (through pyarrow) is typed, compressed, self-describing, and read
directly by pyarrow, pandas, polars and DuckDB (``pyarrow.dataset.dataset(DIR /
"records")``). The alternatives fit less well: appending to one HDF5 file rewrites shared
metadata in place, so a kill during a write can corrupt every record in it, and HDF5 files
cannot take concurrent appends; Zarr is built for chunked arrays rather than heterogeneous
records of scalars and strings. Thousands of small files are the cost, acceptable for
sweeps (a record is a few kB).

Records hold the swept parameters as columns named by their dotted scene paths
(``lattice.seed``), every scalar of the result (``energy``, ``grad_norm``, ``converged``,
``eta``, ...), ``result_json`` (the whole JSON result, lists included), and ``time_s``,
``finished`` and ``host`` (:data:`TIMING_FIELDS`: the only fields that differ between two
runs of the same task).

Examples
--------
>>> import tempfile
>>> with tempfile.TemporaryDirectory() as d:
...     store = Store.open(d + "/out", {"lattice": {"rows": 4}}, params={"lattice.seed": [0]})
...     tid = store.write_record({"lattice.seed": 0}, {"energy": 1.5, "converged": True})
...     [(r["lattice.seed"], r["energy"]) for r in store.records()], tid in store.done()
([(0, 1.5)], True)
"""

from __future__ import annotations

import datetime
import fcntl
import hashlib
import json
import os
import platform
import shutil
import socket
import subprocess
import sys
from numbers import Integral, Real
from pathlib import Path

import numpy as np

from springfem.errors import StoreError
from springfem.io.atomic import TMP_PREFIX, writable_dir, write_atomic
from springfem.io.checkpoint import Checkpoint
from springfem.version import __version__

__all__ = ["Store", "StoreError", "BadRecord", "task_id", "scene_digest", "read_records",
           "scalars", "timestamp", "TIMING_FIELDS", "MANIFEST", "FORMAT"]

MANIFEST = "manifest.json"
#: The lock file of a results directory (holds the PID of the process writing into it).
LOCK = ".lock"
#: Where damaged records are moved.
QUARANTINE = "quarantine"
#: ``format`` of a manifest: what marks a folder as a springfem results directory.
FORMAT = "springfem-results/1"
#: Record fields that depend on when and where a task ran, not on what it computed.
TIMING_FIELDS = ("time_s", "finished", "host")
_PARAMS_META = b"springfem.params"
_SCENE_META = b"springfem.scene_sha256"
_TMP = TMP_PREFIX


class BadRecord(ValueError):
    """A record file that cannot be used: unreadable, or not the record of its task."""


# --------------------------------------------------------------------------------------
# small pieces: ids, digests
# --------------------------------------------------------------------------------------


def _canonical(value):
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)


def _extend_new(old, values):
    """Append to the list ``old`` the ``values`` it does not hold yet, in order (linear time)."""
    seen = set(old)
    for v in values:
        if v not in seen:
            old.append(v)
            seen.add(v)


def task_id(params):
    """The record name of a task: a digest of its parameter values.

    Parameters
    ----------
    params : dict
        Dotted scene path -> value, e.g. ``{"lattice.seed": 3, "lattice.size": 6}``.

    Returns
    -------
    str
        16 hex digits; independent of the order of ``params``.

    Examples
    --------
    >>> task_id({"lattice.seed": 3, "lattice.size": 6}) == task_id({"lattice.size": 6,
    ...                                                             "lattice.seed": 3})
    True
    """
    return hashlib.sha256(_canonical(params).encode()).hexdigest()[:16]


def scene_digest(scene):
    """SHA-256 of a scene's tables as parsed (comments and formatting do not count)."""
    return hashlib.sha256(_canonical(scene).encode()).hexdigest()


# --------------------------------------------------------------------------------------
# records
# --------------------------------------------------------------------------------------


def _is_scalar(v):
    return v is None or isinstance(v, bool | str | Integral | Real | np.generic)


def scalars(result):
    """The scalar entries of a JSON-able result (numbers, booleans, strings, None).

    Lists, dicts and ``files`` are left out: they live in ``result_json``.
    """
    out = {}
    for key, v in result.items():
        if key != "files" and _is_scalar(v):
            out[key] = v.item() if isinstance(v, np.generic) else v
    return out


def _record_table(params, result, extra, digest=None):
    import pyarrow as pa

    body = {k: v for k, v in result.items() if k != "time_s"}
    row = {"task": task_id(params), **params, **scalars(body),
           "result_json": json.dumps(body, default=_json_default),
           **extra}
    table = pa.Table.from_pylist([row])
    meta = {_PARAMS_META: json.dumps(list(params)).encode()}
    if digest is not None:
        meta[_SCENE_META] = digest.encode()
    return table.replace_schema_metadata(meta)


def _json_default(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)


def _to_bytes(table):
    import pyarrow as pa
    import pyarrow.parquet as pq

    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return sink.getvalue().to_pybytes()


def _read_record(path, digest=None):
    """(row, parameter names) of a record file; BadRecord saying why it cannot be used.

    The file must read as Parquet, hold one row whose ``task`` is the file's name and the
    digest of its own parameters, and (when ``digest`` is given and the record carries one)
    the scene digest of the directory.
    """
    import pyarrow.parquet as pq

    path = Path(path)
    try:
        table = pq.read_table(path)
        meta = table.schema.metadata or {}
        params = json.loads(meta.get(_PARAMS_META, b"[]"))
        rows = table.to_pylist()
    except Exception as err:  # pyarrow raises ArrowInvalid, OSError, ...
        why = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise BadRecord(f"unreadable ({why})") from None
    if len(rows) != 1:
        raise BadRecord(f"holds {len(rows)} rows, not 1")
    row = rows[0]
    if row.get("task") != path.stem:
        raise BadRecord(f"is the record of task {row.get('task')!r}, not {path.stem!r}")
    if not isinstance(params, list) or task_id({k: row.get(k) for k in params}) != path.stem:
        raise BadRecord("its parameter values do not match its task id")
    own = meta.get(_SCENE_META)
    if digest is not None and own is not None and own.decode() != digest:
        raise BadRecord("was written for another scene")
    return row, params


def read_records(path):
    """Every record of a results directory, ordered by the manifest's task order.

    Returns
    -------
    records : list of dict
        One dict per record (column -> value).
    params : list of str
        The swept parameters (dotted paths) that occur, in manifest order.
    """
    return Store.read(path).records(with_params=True)


# --------------------------------------------------------------------------------------
# the results directory
# --------------------------------------------------------------------------------------


def _lock(path):
    """Take the lock of a results directory; StoreError naming the PID that holds it.

    An ``fcntl`` (POSIX record) lock on ``DIR/.lock``: the kernel drops it when the process
    ends, however it ends, so a lock left by ``kill -9`` never blocks. The file holds the
    holder's PID, for the message only.
    """
    fd = os.open(path / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        try:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
        finally:
            os.close(fd)
        raise StoreError(str(path), f"in use by another springfem process (PID {holder}) "
                                    "writing into it; wait until it ends, or stop it and "
                                    "re-run to resume") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd



#: How a refused resume ends: the way out.
_ELSEWHERE = ("refusing to mix results: use another directory, or --fresh to discard its "
              "records and start it again")
#: What a results directory holds besides temporaries (what --fresh removes).
_CONTENTS = (MANIFEST, "records", "tasks", "checkpoints", QUARANTINE)


def _check_resume(path, manifest, scene, params, fingerprint):
    """StoreError naming what differs between a directory's manifest and this run."""
    if manifest["scene_sha256"] != scene_digest(scene):
        made = manifest.get("scene_file") or "another scene"
        raise StoreError(str(path), f"made by a different scene ({made}); {_ELSEWHERE}")
    old, new = list(manifest["params"]), list(params or {})
    if manifest["tasks"] and set(old) != set(new):
        raise StoreError(str(path), f"holds a sweep over {old or 'no parameters'}, not "
                                    f"{new or 'no parameters'}; {_ELSEWHERE}")
    if not any((path / "records").glob("*.parquet")):
        manifest.pop("fingerprint", None)
        return  # no record: nothing made from other inputs to mix with
    changes = []
    if manifest["springfem"] != __version__:
        changes.append(f"springfem {manifest['springfem']} made it, this is springfem "
                       f"{__version__}")
    if fingerprint is not None:
        changes += fingerprint.changes(manifest.get("fingerprint"))
    if changes:
        raise StoreError(str(path), f"made with other inputs: {'; '.join(changes)}; "
                                    f"{_ELSEWHERE}")


def _new_manifest(path, scene, scene_file):
    """The manifest of a new results directory; StoreError if ``path`` holds other files."""
    if any(p.name not in (MANIFEST, LOCK) and not p.name.startswith(_TMP)
           for p in path.iterdir()):
        raise StoreError(str(path), "exists and is not a springfem results directory "
                                    f"(no {MANIFEST}): use an empty or new directory")
    commit, dirty = _git_commit()
    return {"format": FORMAT, "scene": scene, "scene_sha256": scene_digest(scene),
            "scene_file": None if scene_file is None else str(scene_file),
            "springfem": __version__, "git_commit": commit, "git_dirty": dirty,
            "created": timestamp(), "params": {}, "tasks": [], "seeds": {},
            "machine": _machine(), "runs": []}


def _discard(path):
    """Empty a results directory (``--fresh``); a folder without a springfem manifest is kept.

    Only what a results directory holds goes (:data:`_CONTENTS` and temporaries); the lock
    file stays, held by the caller.
    """
    try:
        manifest = json.loads((path / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        return
    for name in _CONTENTS:
        target = path / name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        else:
            target.unlink(missing_ok=True)


_KINDS = ((bool, "a boolean"), (str, "a string"), (int, "an integer"), (float, "a number"),
          (list, "a list"), (dict, "an object"), (type(None), "null"))


def _kind(v):
    return next(name for typ, name in _KINDS if isinstance(v, typ))


def _wrong(where, v, typ):
    """``'<where> is <kind>, expected <kind>'`` if ``v`` is not a ``typ``, else None."""
    if isinstance(v, typ):
        return None
    return f"{where} is {_kind(v)}, expected {_kind(typ())}"


#: Manifest key -> the type its value must have.
_MANIFEST_TYPES = {"scene": dict, "scene_sha256": str, "springfem": str, "params": dict,
                   "tasks": list, "seeds": dict, "runs": list}


def _manifest_problem(m):
    """What makes a parsed manifest unusable (wrong types, ids), or None if it is sound."""
    for key, typ in _MANIFEST_TYPES.items():
        if key not in m:
            return f'it has no "{key}"'
        why = _wrong(f'"{key}"', m[key], typ)
        if why:
            return why
    if scene_digest(m["scene"]) != m["scene_sha256"]:
        return '"scene" does not match "scene_sha256"'
    for where in ("params", "seeds"):
        for key, v in m[where].items():
            why = _wrong(f'{where} "{key}"', v, list)
            if why:
                return why
    for j, t in enumerate(m["tasks"]):
        why = _task_problem(f"tasks[{j}]", t)
        if why:
            return why
    return _fingerprint_problem(m.get("fingerprint"))


def _task_problem(where, t):
    if not isinstance(t, dict):
        return _wrong(where, t, dict)
    if "task" not in t:
        return f'{where} has no "task"'
    why = _wrong(f'{where} "task"', t["task"], str) or _wrong(f'{where} "params"',
                                                             t.get("params"), dict)
    if why:
        return why
    return None if task_id(t["params"]) == t["task"] else f"{where} is not the task of its params"


def _fingerprint_problem(fp):
    if fp is None:
        return None
    if not isinstance(fp, dict):
        return _wrong('"fingerprint"', fp, dict)
    for key in ("inputs", "resolved"):
        table = fp.get(key)
        if not isinstance(table, dict) or not all(isinstance(v, str) for v in table.values()):
            return f'"fingerprint" "{key}" is not an object of digests'
    example = fp.get("example")
    if not isinstance(example, dict):
        return _wrong('"fingerprint" "example"', example, dict)
    return next((f'"fingerprint" "example" "{k}" is {_kind(example.get(k))}, expected '
                 f'{_kind(typ())}' for k, typ in (("task", str), ("params", dict),
                                                  ("scene", dict))
                 if not isinstance(example.get(k), typ)), None)


def timestamp():
    """The current time, UTC, ISO 8601 to the second (manifest and record times)."""
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def _git_commit():
    """(commit, dirty) of the springfem checkout, or (None, None) outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        run = dict(cwd=here, capture_output=True, text=True, timeout=5, check=True)
        commit = subprocess.run(["git", "rev-parse", "HEAD"], **run).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               **run).stdout.strip() != ""
        return commit, dirty
    except (OSError, subprocess.SubprocessError):
        return None, None


def _machine():
    return {"hostname": socket.gethostname(), "platform": platform.platform(),
            "python": sys.version.split()[0], "cpu_count": os.cpu_count(),
            "numpy": np.__version__}


class Store:
    """A results directory (see the module docstring). Use :meth:`open` or :meth:`read`."""

    def __init__(self, path, manifest):
        self.path = Path(path)
        self.manifest = manifest
        self._lock = None

    def close(self):
        """Release the directory's lock (also released when the process ends)."""
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None

    # -- opening ---------------------------------------------------------------------

    @classmethod
    def open(cls, path, scene, *, scene_file=None, params=None, tasks=None, fingerprint=None,
             fresh=False):
        """Open a results directory for writing, creating it when needed.

        Parameters
        ----------
        path : path-like
        scene : dict
            The scene as parsed (before defaults); its :func:`scene_digest` is the
            directory's identity.
        scene_file : str, optional
            Where the scene came from (recorded only).
        params : dict, optional
            Swept parameter -> list of values (recorded; merged with earlier runs).
        tasks : list of dict, optional
            Parameter values of this run's tasks, in order (merged into the manifest's
            task list).
        fingerprint : springfem.runs.fingerprint.Fingerprint, optional
            What this run's results depend on (files read, resolved scenes); resuming a
            directory whose fingerprint differs is refused. The springfem version is
            always compared.
        fresh : bool
            Discard what a results directory holds (manifest, records, task files,
            checkpoints, quarantine) and start it again; never touches a folder that is
            not a results directory.

        Raises
        ------
        StoreError
            If ``path`` is not writable, is a non-empty folder that is not a results
            directory, holds a damaged manifest, or holds the results of a different scene,
            other inputs or another springfem version (resume refused, naming what changed).
        """
        path = writable_dir(path, "results directory")
        lock = _lock(path)
        try:
            if fresh:
                _discard(path)
            if (path / MANIFEST).is_file():
                manifest = cls._load_manifest(path)
                _check_resume(path, manifest, scene, params, fingerprint)
            else:
                manifest = _new_manifest(path, scene, scene_file)
            if fingerprint is not None:
                manifest["fingerprint"] = fingerprint.entry(manifest.get("fingerprint"))
            manifest["springfem"] = __version__  # the same, or no records were made before
        except BaseException:
            os.close(lock)
            raise
        store = cls(path, manifest)
        store._lock = lock
        for sub in ("records", "tasks"):
            (path / sub).mkdir(exist_ok=True)
        store._clean_temporaries()
        store._merge(params or {}, tasks or [])
        store.save_manifest()
        return store

    @classmethod
    def read(cls, path):
        """Open an existing results directory for reading (StoreError if it is none)."""
        path = Path(path)
        if not (path / MANIFEST).is_file():
            what = "does not exist" if not path.exists() else f"has no {MANIFEST}"
            raise StoreError(str(path), f"not a springfem results directory ({what})")
        return cls(path, cls._load_manifest(path))

    @staticmethod
    def _load_manifest(path):
        try:
            manifest = json.loads((path / MANIFEST).read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            raise StoreError(str(path), f"cannot read {MANIFEST}: {err}") from None
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
            raise StoreError(str(path), f"{MANIFEST} is not a springfem results manifest")
        why = _manifest_problem(manifest)
        if why is not None:
            raise StoreError(str(path), f"{MANIFEST} is damaged: {why}; restore it, or start "
                                        "the directory again with --fresh")
        return manifest

    def _clean_temporaries(self):
        for sub in ("records", "tasks", "."):
            for p in (self.path / sub).glob(f"{_TMP}*"):
                p.unlink(missing_ok=True)

    def _merge(self, params, tasks):
        m = self.manifest
        for key, values in params.items():
            _extend_new(m["params"].setdefault(key, []), values)
        known = {t["task"] for t in m["tasks"]}
        for p in tasks:
            tid = task_id(p)
            if tid not in known:
                m["tasks"].append({"task": tid, "params": p})
                known.add(tid)

    def save_manifest(self):
        """Write the manifest (atomically)."""
        text = json.dumps(self.manifest, indent=1, default=_json_default) + "\n"
        write_atomic(self.path / MANIFEST, text.encode())

    # -- runs, seeds -----------------------------------------------------------------

    def add_seeds(self, seeds):
        """Merge ``{dotted key: values}`` into the manifest's ``seeds``."""
        for key, values in seeds.items():
            old = self.manifest["seeds"].setdefault(key, [])
            _extend_new(old, values)
            old.sort()

    def add_run(self, **info):
        """Append one run's description and timings to the manifest and save it."""
        self.manifest["runs"].append(info)
        self.save_manifest()

    # -- records ---------------------------------------------------------------------

    def _record_path(self, tid):
        return self.path / "records" / f"{tid}.parquet"

    def done(self):
        """Task ids that have a record (finished tasks)."""
        return {p.stem for p in (self.path / "records").glob("*.parquet")}

    def task_dir(self, tid):
        """Folder of a task's files, ``DIR/tasks/<task>``."""
        return self.path / "tasks" / tid

    def checkpoint(self, tid):
        """The :class:`Checkpoint` of a task, ``DIR/checkpoints/<task>``."""
        return Checkpoint(self.path / "checkpoints" / tid)

    def write_record(self, params, result, *, time_s=None, host=None):
        """Commit a finished task: write its record atomically, drop its checkpoint.

        Parameters
        ----------
        params : dict
            Dotted parameter path -> value.
        result : dict
            The JSON-able result (:func:`springfem.scene.run_scene`); ``time_s`` is taken
            from it unless given.
        time_s : float, optional
        host : str, optional
            Where the task ran (default: the host name of the running process).

        Returns
        -------
        str
            The task id.

        Raises
        ------
        OSError
            If the record cannot be written (e.g. ``ENOSPC``: the disk is full); no
            partial record is left.
        """
        tid = task_id(params)
        extra = {"time_s": float(result.get("time_s", np.nan) if time_s is None else time_s),
                 "finished": timestamp(), "host": host or socket.gethostname()}
        table = _record_table(params, result, extra, self.manifest.get("scene_sha256"))
        write_atomic(self._record_path(tid), _to_bytes(table))
        self.checkpoint(tid).clear()
        return tid

    def record(self, tid):
        """The record of task ``tid`` as a dict, or None (also for a damaged record)."""
        path = self._record_path(tid)
        if not path.is_file():
            return None
        try:
            return _read_record(path, self.manifest.get("scene_sha256"))[0]
        except BadRecord:
            return None

    def _scan(self):
        """(good (path, row, params) in manifest task order, bad (path, why))."""
        order = {t["task"]: j for j, t in enumerate(self.manifest.get("tasks", []))}
        paths = sorted((self.path / "records").glob("*.parquet"),
                       key=lambda p: (order.get(p.stem, len(order)), p.stem))
        good, bad = [], []
        for p in paths:
            try:
                good.append((p, *_read_record(p, self.manifest.get("scene_sha256"))))
            except BadRecord as err:
                bad.append((p, str(err)))
        return good, bad

    def records(self, with_params=False, with_bad=False):
        """Every good record, in the manifest's task order (unknown tasks last, by id).

        Parameters
        ----------
        with_params : bool
            Also return the list of parameter columns.
        with_bad : bool
            Also return the damaged record files, a list of (path, why); without it a
            damaged record raises :class:`BadRecord` naming every one.
        """
        good, bad = self._scan()
        if bad and not with_bad:
            raise BadRecord("; ".join(f"{p}: {why}" for p, why in bad))
        rows, params = [row for _, row, _ in good], list(self.manifest.get("params", {}))
        for _, _, keys in good:
            params += [k for k in keys if k not in params]
        present = [k for k in params if any(k in r for r in rows)]
        out = (rows, present) if with_params else (rows,)
        out = (*out, bad) if with_bad else out
        return out if len(out) > 1 else out[0]

    def verify(self):
        """Check every record; move the damaged ones to ``DIR/quarantine/``.

        Returns
        -------
        list of (str, str)
            (where the file was moved, why it is bad), one per damaged record; their tasks
            count as not done.
        """
        _, bad = self._scan()
        moved = []
        if bad:
            folder = self.path / QUARANTINE
            folder.mkdir(exist_ok=True)
            stamp = timestamp().replace(":", "")
            for p, why in bad:
                dest = folder / f"{p.name}.{stamp}"
                os.replace(p, dest)
                moved.append((str(dest), why))
        return moved

    def missing(self):
        """Manifest tasks that have no record yet, as a list of parameter dicts."""
        done = self.done()
        return [t["params"] for t in self.manifest.get("tasks", []) if t["task"] not in done]

