"""A one-line progress display for long relaxations, usable as a ``relax`` callback.

The display writes ``(iteration, energy, gradient max-norm, elapsed time)`` on a single line
of stderr that is rewritten in place (carriage return), and only when that stream is a
terminal and the display is not quiet: piped output, logs and ``--json`` runs stay clean.
Short runs print nothing at all (see ``delay``). A protocol that reports its steps instead
(a result with ``quantities``) gets ``(step, those quantities, elapsed time)``.

Examples
--------
>>> import io, springfem
>>> from springfem.runs.progress import Progress
>>> lat = springfem.lattices.random(4, 4)
>>> with Progress(stream=io.StringIO()) as progress:   # not a TTY: silent
...     res = springfem.relax(springfem.Model(lat), lat.points, callback=progress)
>>> progress.calls == res.nit
True
"""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """Callable progress line: pass it as ``callback=`` to :func:`springfem.relax`.

    Parameters
    ----------
    stream : file-like, optional
        Where to write (default ``sys.stderr`` at construction time).
    quiet : bool
        Never write anything.
    delay : float
        Seconds after the first call before anything is shown, so that short runs stay silent.
    interval : float
        Minimum seconds between two refreshes of the line.
    label : str
        Text put in front of the numbers, e.g. the protocol step.

    Attributes
    ----------
    calls : int
        Number of times the display was called (shown or not).
    stage : int
        Which relaxation is running: it counts up when the iteration number drops, as it
        does when a protocol starts its next relaxation.
    enabled : bool
        Whether anything can be written (stream is a TTY and not quiet).

    Notes
    -----
    Calling the object never stops a run: it returns None, which ``relax`` reads as
    "continue". Use it as a context manager (or call :meth:`close`) so that the line is
    cleared at the end.
    """

    def __init__(self, stream=None, *, quiet=False, delay=0.5, interval=0.1, label=""):
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.enabled = not quiet and bool(isatty is not None and isatty())
        self.delay = float(delay)
        self.interval = float(interval)
        self.label = label
        self.calls = 0
        self._t0 = None
        self._last = -float("inf")
        self._width = 0
        self._nit = -1
        self.stage = 1

    def __call__(self, result):
        """Record one iteration of ``result`` (a RelaxResult) and maybe refresh the line."""
        now = time.perf_counter()
        if self._t0 is None:
            self._t0 = now
        self.calls += 1
        nit = int(getattr(result, "nit", self.calls))
        if nit < self._nit:  # a new relaxation began (protocols run several)
            self.stage += 1
        self._nit = nit
        elapsed = now - self._t0
        if not self.enabled or elapsed < self.delay or now - self._last < self.interval:
            return None
        self._last = now
        self._write(self.format(result, elapsed))
        return None

    def format(self, result, elapsed):
        """The text of one progress line for ``result`` after ``elapsed`` seconds.

        A relaxation's iteration shows its energy and gradient; a step of a stepwise
        protocol (a result with a non-empty ``quantities`` mapping, name -> number, see
        :class:`springfem.protocols.stepwise.StepReport`) shows those numbers instead.
        """
        nit = int(getattr(result, "nit", self.calls))
        energy = float(getattr(result, "energy", float("nan")))
        gnorm = float(getattr(result, "grad_norm", float("nan")))
        head = f"{self.label}: " if self.label else ""
        quantities = getattr(result, "quantities", None)
        if quantities:  # a protocol's step: the numbers it names
            shown = "".join(f"  {name} = {float(value): .6e}" for name, value in quantities.items())
            return f"{head}step {nit:5d}{shown}  {elapsed:7.1f} s"
        head += f"run {self.stage}, " if self.stage > 1 else ""
        return f"{head}it {nit:6d}  E = {energy: .10e}  |g|max = {gnorm:.3e}  {elapsed:7.1f} s"

    def _write(self, text):
        pad = " " * max(self._width - len(text), 0)
        self.stream.write("\r" + text + pad)
        self.stream.flush()
        self._width = len(text)

    def close(self):
        """Clear the progress line (if one was written)."""
        if self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
