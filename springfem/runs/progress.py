"""A progress display to pass as a ``callback``: the live line of :mod:`springfem.progress`.

Prefer ``progress=True`` (or :func:`springfem.progress.showing`), which every long library
call takes and which names its stages and knows their totals. :class:`Progress` is for code
that holds a callback slot only: it shows what it is called with, one stage per
relaxation, on a terminal as a live tqdm line (iteration, energy, gradient max-norm) and
elsewhere as plain lines, one every ``every`` iterations and one at the end of each
relaxation. A protocol that reports its steps instead (a result with ``quantities``) gets
its step number and those quantities.

Examples
--------
>>> import io, springfem
>>> from springfem.runs.progress import Progress
>>> lat = springfem.lattices.random(4, 4)
>>> log = io.StringIO()
>>> with Progress(stream=log) as progress:
...     res = springfem.relax(springfem.Model(lat), lat.points, callback=progress)
>>> progress.calls == res.nit, log.getvalue().startswith("relax: it ")
(True, True)
"""

from __future__ import annotations

import sys

from springfem.progress import EVERY, Stage, display

__all__ = ["Progress"]


class Progress:
    """Callable progress display: pass it as ``callback=`` to :func:`springfem.relax`.

    Parameters
    ----------
    stream : file-like, optional
        Where to write (default ``sys.stderr`` at construction time).
    quiet : bool
        Never write anything.
    delay, interval : float
        Accepted for older code; no effect (what is shown is counted in iterations, never
        in seconds).
    label : str
        The stage's name (default ``"relax"``, or ``"step"`` for a protocol's steps).
    every : int
        Off a terminal: a plain line every this many iterations.

    Attributes
    ----------
    calls : int
        Number of times the display was called (shown or not).
    stage : int
        Which relaxation is running: it counts up when the iteration number drops, as it
        does when a protocol starts its next relaxation.
    enabled : bool
        Whether anything is written (not quiet).

    Notes
    -----
    Calling the object never stops a run: it returns None, which ``relax`` reads as
    "continue". Use it as a context manager (or call :meth:`close`) so that the last line
    is written and a bar closed.
    """

    def __init__(self, stream=None, *, quiet=False, delay=0.5, interval=0.1, label="",
                 every=EVERY):
        self.stream = sys.stderr if stream is None else stream
        self.enabled = not quiet
        self.label, self.every = label, int(every)
        self.calls, self.stage = 0, 1
        self._nit, self._shown = -1, None

    def __call__(self, result):
        """Record one iteration of ``result`` (a RelaxResult, or a protocol's step report)."""
        self.calls += 1
        nit = int(getattr(result, "nit", self.calls))
        if nit < self._nit:  # a new relaxation began (protocols run several)
            self.stage += 1
            self.close()
        self._nit = nit
        if not self.enabled:
            return None
        quantities = getattr(result, "quantities", None)
        if self._shown is None:
            self._shown = self._open(quantities)
        if quantities:
            self._shown.status(nit, **quantities)
        else:
            self._shown.callback(result)
        return None

    def _open(self, steps):
        name = self.label or ("step" if steps else "relax")
        if self.stage > 1 and not steps:
            name += f" {self.stage}"
        shown = Stage(name, None, self.stream, display(self.stream), 0,
                      unit="step" if steps else "it")
        shown.every = self.every
        return shown

    def close(self):
        """End the shown relaxation: its last line, or its bar closed."""
        if self._shown is not None:
            self._shown.close()
            self._shown = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
