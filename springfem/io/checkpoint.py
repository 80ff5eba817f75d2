"""Checkpoints of long protocols, and the fingerprints that tell their inputs apart.

A long protocol (hysteresis, springback, continuation) saves its state after every step, so
that a re-run with the same inputs continues where an interrupted one stopped:

- :func:`resume` opens a protocol's :class:`Checkpoint` and returns the steps saved for the
  same inputs (told apart by :func:`fingerprint`);
- :meth:`Checkpoint.save` writes one step, through :func:`springfem.io.atomic.write_atomic`
  (write a temporary file, fsync, ``os.replace``): a crash at any moment leaves the whole
  step or none.

This module sits below the protocols and the results directory (:mod:`springfem.runs.store`,
which keeps each task's checkpoint in ``DIR/checkpoints/<task>``).
"""

from __future__ import annotations

import hashlib
import io
import json
import shutil
from pathlib import Path

import numpy as np

from springfem.io.atomic import write_atomic

__all__ = ["Checkpoint", "resume", "fingerprint"]


def fingerprint(*parts):
    """SHA-256 of arrays (their dtype, shape and bytes) and of other values (their repr).

    Used by the protocols to tell whether a checkpoint was written for the same inputs.
    """
    h = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            a = np.ascontiguousarray(part)
            h.update(f"{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
        else:
            h.update(repr(part).encode())
        h.update(b"\0")
    return h.hexdigest()


class Checkpoint:
    """Per-step state of a long protocol, so that a re-run continues where it stopped.

    Step ``k`` is one ``step-<k>.npz`` file (arrays and scalars, no pickles), written
    atomically; ``meta.json`` holds the fingerprint of the protocol's inputs. A protocol
    calls :meth:`resume` once with that fingerprint and gets the saved steps back (only
    when the fingerprint matches: otherwise the stale steps are discarded), then
    :meth:`save` after every new step.

    Parameters
    ----------
    path : path-like
        Folder of the checkpoint (created when needed).

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     ck = Checkpoint(d)
    ...     ck.resume("abc"), ck.save(0, x=np.zeros(2), ok=True)
    ...     [float(s["x"].sum()) for s in Checkpoint(d).resume("abc")], Checkpoint(d).resume("x")
    ([], None)
    ([0.0], [])
    """

    def __init__(self, path):
        self.path = Path(path)

    @classmethod
    def of(cls, checkpoint):
        """None, a Checkpoint, or a path (made into a Checkpoint)."""
        if checkpoint is None or isinstance(checkpoint, Checkpoint):
            return checkpoint
        return cls(checkpoint)

    def _step(self, k):
        return self.path / f"step-{k:06d}.npz"

    def resume(self, key):
        """The saved steps (list of dicts, step 0 first) if written for inputs ``key``."""
        meta = self.path / "meta.json"
        try:
            same = json.loads(meta.read_text())["fingerprint"] == key
        except (OSError, ValueError, KeyError):
            same = False
        if not same:
            self.clear()
            self.path.mkdir(parents=True, exist_ok=True)
            write_atomic(meta, json.dumps({"fingerprint": key}).encode())
            return []
        steps = []
        while self._step(len(steps)).is_file():
            with np.load(self._step(len(steps)), allow_pickle=False) as data:
                steps.append({k: data[k][()] if data[k].ndim == 0 else data[k] for k in data})
        return steps

    def save(self, k, **values):
        """Save step ``k`` (arrays or scalars)."""
        buf = io.BytesIO()
        np.savez(buf, **{name: np.asarray(v) for name, v in values.items()})
        write_atomic(self._step(k), buf.getvalue())

    def clear(self):
        """Remove the checkpoint."""
        shutil.rmtree(self.path, ignore_errors=True)


def resume(checkpoint, model, x, *inputs):
    """Open a protocol's checkpoint and return the steps saved for these inputs.

    Parameters
    ----------
    checkpoint : None, path-like or Checkpoint
    model : springfem.Model
    x : ndarray
        The protocol's start state.
    *inputs
        Everything else the steps depend on (arrays, numbers, strings, dicts of relax
        options: a ``callback`` entry is ignored).

    Returns
    -------
    checkpoint : Checkpoint or None
    saved : list of dict
        The saved steps, empty when there are none or they were written for other inputs.
    """
    checkpoint = Checkpoint.of(checkpoint)
    if checkpoint is None:
        return None, []
    lat = model.lattice
    parts = [sorted((k, v) for k, v in p.items() if k != "callback") if isinstance(p, dict)
             else p for p in inputs]
    key = fingerprint(np.asarray(x, dtype=float), lat.springs, lat.rest_length, lat.stiffness,
                      float(model.energy(x)), model.n_hinges, *parts)
    return checkpoint, checkpoint.resume(key)
