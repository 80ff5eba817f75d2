"""Recording a relaxation for a work-precision diagram, and measuring it afterwards.

:class:`Recorder` is a ``relax`` callback that samples (time, iteration, E, |g|, x) on a grid
of iterations, without skewing the clock; :func:`measure` turns its samples into errors
against a minimum, and :func:`time_to` reads the time at which an error first reaches a
target. Used by :mod:`springfem.bench.precision` (which re-exports them).
"""

from __future__ import annotations

import math
import time

import numpy as np

from springfem.analysis.geometry import kabsch

__all__ = ["Recorder", "measure", "time_to", "aligned_rms", "rms"]


class Recorder:
    """``relax`` callback that samples (time, iteration, E, |g|, x) without skewing the clock.

    Parameters
    ----------
    budget : float
        Wall-time budget (s): the callback asks the run to stop once it is exceeded.
    first : int
        Calls recorded unconditionally at the start.
    ratio : float
        Afterwards a sample is kept when the number of calls has grown by this factor since
        the last kept one (and the last call is always kept as well, see :meth:`samples`).
    max_bytes : float
        Memory for stored positions; when full, every other sample is dropped and ``ratio``
        squared.
    patience : int
        Stop once the gradient max-norm has not improved for this many calls and is below
        ``floor_below`` (the round-off floor; None: never).
    callback : callable, optional
        Also called with each result (a :class:`springfem.runs.progress.Progress`).

    Notes
    -----
    Which calls are kept depends on the call count only, never on the clock: the same run
    gives the same samples on a fast, a slow or a busy machine. ``time_s`` of a sample is the
    wall time since :meth:`start` minus the time spent inside this callback, so copying
    positions does not count against the solver; only the budget reads the clock.
    """

    def __init__(self, budget, first=40, ratio=1.05, max_bytes=1.5e9, patience=None,
                 floor_below=1e-6, callback=None):
        self.budget, self.first, self.ratio = float(budget), int(first), float(ratio)
        self.max_bytes, self.patience, self.floor_below = max_bytes, patience, floor_below
        self.callback = callback
        self.start()

    def start(self):
        """Reset and start the clock."""
        self.rows, self.xs = [], []
        self.calls, self.overhead, self._next = 0, 0.0, 0
        self._last, self._best, self._since_best = None, np.inf, 0
        self.over_budget = self.at_floor = False
        self.t0 = time.perf_counter()

    def elapsed(self):
        """Solver wall time so far (s), callback time excluded."""
        return time.perf_counter() - self.t0 - self.overhead

    def __call__(self, res):
        t_in = time.perf_counter()
        t = t_in - self.t0 - self.overhead
        self.calls += 1
        gn = float(res.grad_norm)
        row = (t, int(self.calls), float(res.energy), gn)
        if self.calls <= self.first or self.calls >= self._next:
            self._keep(row, res.x)
            self._next = max(self.calls + 1, math.ceil(self.calls * self.ratio - 1e-9))
            self._last = None
        else:
            self._last = (row, res.x)  # a fresh array per call: keeping a reference is free
        if gn < self._best * (1 - 1e-3):
            self._best, self._since_best = gn, 0
        else:
            self._since_best += 1
        self.at_floor = (self.patience is not None and self._since_best >= self.patience
                         and self._best < self.floor_below)
        self.over_budget = t > self.budget
        if self.callback is not None:
            self.callback(res)
        self.overhead += time.perf_counter() - t_in
        return self.over_budget or self.at_floor

    def _keep(self, row, x):
        self.rows.append(row)
        self.xs.append(np.array(x, dtype=float, copy=True))
        if len(self.xs) * self.xs[-1].nbytes > self.max_bytes and len(self.xs) > 8:
            self.rows, self.xs = self.rows[::2], self.xs[::2]
            self.ratio *= self.ratio

    def samples(self, final=None):
        """Recorded rows and positions, with the last call (or ``final``) appended.

        Parameters
        ----------
        final : (row, x), optional
            The run's end state, appended if it differs from the last sample.

        Returns
        -------
        rows : list of (time_s, iteration, energy, grad_norm)
        xs : list of ndarray, shape (N, 3)
        """
        rows, xs = list(self.rows), list(self.xs)
        if self._last is not None:
            rows.append(self._last[0])
            xs.append(self._last[1])
        if final is not None and (not xs or not np.array_equal(xs[-1], final[1])):
            rows.append(final[0])
            xs.append(final[1])
        return rows, xs


def aligned_rms(x, y):
    """Rms distance over nodes (units of length) after the best rigid alignment (Kabsch)."""
    return float(kabsch(np.asarray(x, dtype=float), np.asarray(y, dtype=float))[2])


def rms(x, y):
    """Rms distance over nodes (units of length)."""
    return float(np.sqrt(np.mean(np.sum((np.asarray(x) - np.asarray(y)) ** 2, axis=1))))


def measure(rows, xs, x_ref, E_ref, align=True):
    """Errors of recorded samples against a minimum.

    Parameters
    ----------
    rows : list of (time_s, iteration, energy, grad_norm)
    xs : list of ndarray, shape (N, 3)
    x_ref : ndarray, shape (N, 3), or None
        None: no minimum to measure against (the errors are NaN).
    E_ref : float
    align : bool
        Rigidly align each sample onto ``x_ref`` first (free sheets); without it the plain
        rms distance.

    Returns
    -------
    dict of 1-D arrays
        ``time_s``, ``iteration``, ``energy``, ``energy_error`` (E - E_ref),
        ``position_error`` (rms over nodes, units of length), ``grad_norm``.
    """
    r = np.array(rows, dtype=float).reshape(-1, 4)
    if x_ref is None:
        pos, E_ref = np.full(len(r), np.nan), np.nan
    else:
        pos = np.array([aligned_rms(x, x_ref) if align else rms(x, x_ref) for x in xs])
    return {"time_s": r[:, 0], "iteration": r[:, 1].astype(int), "energy": r[:, 2],
            "energy_error": r[:, 2] - E_ref, "position_error": pos, "grad_norm": r[:, 3]}


def time_to(times, errors, target):
    """First time at which ``errors <= target``, or None if never."""
    hit = np.flatnonzero(np.asarray(errors) <= target)
    return float(np.asarray(times)[hit[0]]) if len(hit) else None
