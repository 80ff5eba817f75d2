"""What a result depends on: the fingerprint of a results directory.

A record is only as good as the inputs that made it. Besides the scene's tables as parsed
(``scene_sha256`` of the manifest), a result depends on

- the content of every file the scene reads (:data:`INPUT_KEYS`: the ``[lattice] file``
  mesh), by SHA-256 (``inputs``: resolved path -> digest);
- the defaults springfem fills in (:func:`springfem.scene.load_scene`): the digest of
  every task's resolved scene (``resolved``: task id -> digest; a file in it counts by its
  content, not its path, so a moved project resumes), and the whole resolved scene of one
  task (``example``), so that a change can be named key by key;
- the springfem version (``springfem`` of the manifest).

:class:`Fingerprint` holds them for the tasks of a run; :meth:`Fingerprint.changes` says,
one phrase per change, what differs from the fingerprint a manifest holds, and
:meth:`springfem.runs.store.Store.open` refuses to resume when anything does.
"""

from __future__ import annotations

import copy
import hashlib
import json

from springfem.errors import SceneError

__all__ = ["Fingerprint", "INPUT_KEYS", "file_digest", "input_files"]

#: (table, key) of the scene keys that name a file the scene reads.
INPUT_KEYS = (("lattice", "file"),)
#: How many changed keys of the resolved scene a message names.
_SHOWN = 3


def _digest(value):
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def file_digest(path):
    """SHA-256 (hex) of a file's content, read in blocks.

    Raises
    ------
    SceneError
        Naming the file, when it cannot be read.
    """
    sha = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                sha.update(block)
    except OSError as err:
        raise SceneError(str(path), f"cannot read the file the scene reads ({err.strerror or err})"
                         ) from None
    return sha.hexdigest()


def input_files(scene):
    """The files a resolved scene reads (:data:`INPUT_KEYS` that hold a path)."""
    return [scene[t][k] for t, k in INPUT_KEYS if scene.get(t, {}).get(k) is not None]


def _portable(scene, inputs):
    """A resolved scene with each file it reads replaced by the file's content digest."""
    out = copy.deepcopy(dict(scene))  # the tables, not the mesh a Scene holds
    for t, k in INPUT_KEYS:
        if out.get(t, {}).get(k) is not None:
            out[t][k] = f"sha256:{inputs[out[t][k]]}"
    return out


def _flat(scene):
    """``"[table] key"`` -> value of a resolved scene."""
    return {f"[{t}] {k}": v for t, table in scene.items() if isinstance(table, dict)
            for k, v in table.items()}


def _show(v):
    return "unset" if v is None else repr(v) if isinstance(v, str) else json.dumps(v)


def _describe(params):
    return ", ".join(f"{k}={v!r}" for k, v in params.items()) or "the scene"


class Fingerprint:
    """The fingerprint of the tasks of a run (see the module docstring).

    Parameters
    ----------
    tasks : list of dict
        ``{"task": id, "params": {...}, "scene": resolved scene}``, as
        :func:`springfem.runs.sweep.plan` gives them (at least one).
    resolve : callable, optional
        ``params -> resolved scene`` of any task of the run's scene; lets :meth:`changes`
        compare the example task of a manifest that this run does not include.
    """

    def __init__(self, tasks, resolve=None):
        self.inputs = {}
        for t in tasks:
            for path in input_files(t["scene"]):
                if path not in self.inputs:
                    self.inputs[path] = file_digest(path)
        self._scenes = {t["task"]: t for t in tasks}
        self.resolved = {t["task"]: _digest(_portable(t["scene"], self.inputs))[:16]
                         for t in tasks}
        first = tasks[0]
        self.example = {"task": first["task"], "params": first["params"],
                        "scene": _portable(first["scene"], self.inputs)}
        self._resolve = resolve

    def entry(self, old=None):
        """The manifest's ``fingerprint``: this one merged into ``old`` (a manifest's)."""
        old = old or {}
        return {"inputs": {**old.get("inputs", {}), **self.inputs},
                "resolved": {**old.get("resolved", {}), **self.resolved},
                "example": old.get("example", self.example)}

    def changes(self, old):
        """What differs from the fingerprint ``old`` of a manifest: a list of phrases.

        Files read by both runs are compared by content, tasks of both by their resolved
        scenes, and the manifest's example task key by key (resolved again for this run when
        it is not one of its tasks). An empty list: resuming is safe.
        """
        if not old:
            return ["it holds no fingerprint of its inputs (made by an older springfem)"]
        out = [f"the file {path} that the scene reads has changed (sha256 {was[:12]}... "
               f"then, {self.inputs[path][:12]}... now)"
               for path, was in old["inputs"].items()
               if path in self.inputs and self.inputs[path] != was]
        example = old["example"]
        now = self._example_now(example, out)
        if now is not None:
            flat_then, flat_now = _flat(example["scene"]), _flat(now)
            keys = [k for k in {**flat_then, **flat_now}
                    if flat_then.get(k) != flat_now.get(k)
                    and not (out and k in {f"[{t}] {n}" for t, n in INPUT_KEYS})]
            if keys:
                shown = ", ".join(f"{k} ({_show(flat_then.get(k))} then, "
                                  f"{_show(flat_now.get(k))} now)" for k in keys[:_SHOWN])
                more = f" and {len(keys) - _SHOWN} more" if len(keys) > _SHOWN else ""
                out.append(f"its resolved scene ({_describe(example['params'])}) differs in "
                           f"{shown}{more}")
        if not out:
            changed = [tid for tid, d in old["resolved"].items()
                       if tid in self.resolved and self.resolved[tid] != d]
            if changed:
                out.append(f"the resolved scene of task "
                           f"{_describe(self._scenes[changed[0]]['params'])} differs")
        return out

    def _example_now(self, example, out):
        """This run's portable resolved scene of the manifest's example task, or None."""
        task = self._scenes.get(example["task"])
        if task is not None:
            return _portable(task["scene"], self.inputs)
        if self._resolve is None:
            return None
        try:
            scene = self._resolve(example["params"])
            inputs = {p: self.inputs.get(p) or file_digest(p) for p in input_files(scene)}
        except SceneError as err:
            out.append(f"its task {_describe(example['params'])} is no longer a valid scene "
                       f"({err})")
            return None
        return _portable(scene, inputs)
