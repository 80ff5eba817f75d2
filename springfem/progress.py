"""Progress of long runs: named stages, with a bar and ETA when the count is known.

A *stage* is one named piece of work ("relax", "modes", "hysteresis", "sweep"). Open one
with :func:`stage`; it shows

- a bar with its total and ETA when the number of steps is known (protocol steps,
  strengths, kicks, sweep tasks);
- a live line with the iteration, energy and gradient max-norm when it is not (a
  relaxation: :meth:`Stage.callback` is a ``relax`` callback).

Where it is shown depends on the stream (``sys.stderr`` by default):

- a terminal: a `tqdm <https://tqdm.github.io>`_ bar rewritten in place; stages opened
  inside another one get their own line below it, cleared when they end;
- a Jupyter notebook (a kernel's own ``sys.stdout`` / ``sys.stderr``): tqdm's widget, one
  per stage, those inside another one removed when they end; it needs ``ipywidgets``.
  Without it (or in a Qt console or Spyder, which show no widgets), one text bar rewritten
  in place, of the outermost stage only: a notebook cannot move back up a line, so a
  bar below another would add lines;
- anything else (a pipe, a log file, ``io.StringIO``): plain lines, one every
  :data:`LINES` tenth of a known total, or every :data:`EVERY` iterations of a count
  without a total, and one when the stage ends. Only the outermost stage writes there, so
  that a log holds one line per protocol step, not one per Newton iteration. Lines are
  counted in steps, never in seconds: the same run writes the same lines.

Nothing is shown unless asked: every library function takes ``progress=None`` (the
setting of the code around it, off by default), ``False`` (off), ``True`` (on, on
``sys.stderr``) or a stream. :func:`showing` sets it for a block of code; the ``springfem``
command sets it on unless ``--quiet``.

Examples
--------
>>> import io
>>> from springfem import progress
>>> log = io.StringIO()
>>> with progress.stage("steps", total=4, progress=log) as bar:
...     for _ in range(4):
...         bar.update()
>>> print(log.getvalue().splitlines()[-1].split("  ")[0])
steps: 4/4 (100%)
>>> with progress.stage("silent", total=4) as bar:   # nothing asked: nothing shown
...     bar.update(4)
>>> bar.n, bar.shown
(4, False)
"""

from __future__ import annotations

import contextlib
import contextvars
import math
import os
import sys
import time

__all__ = ["stage", "showing", "display", "Stage", "EVERY", "LINES"]

#: Plain lines: one every this many iterations of a stage without a total.
EVERY = 50
#: Plain lines: a stage with a total writes about this many lines (one per 1/LINES of it).
LINES = 10

# None (off), or the stream that stages opened without progress= write to
_SETTING = contextvars.ContextVar("springfem_progress", default=None)
# how many shown stages are open around the current code (their depth)
_DEPTH = contextvars.ContextVar("springfem_progress_depth", default=0)


def _stream(progress):
    """The stream that ``progress`` (None, bool or a stream) asks for, or None for none."""
    if progress is None:
        return _SETTING.get()
    if progress is True:
        return sys.stderr
    if progress is False:
        return None
    if not callable(getattr(progress, "write", None)):
        raise TypeError(f"progress must be None, True, False or a stream, got {progress!r}")
    return progress


@contextlib.contextmanager
def showing(progress=True):
    """Show (or hide) the stages opened inside this block without their own ``progress=``.

    Parameters
    ----------
    progress : bool or file-like
        True: on ``sys.stderr``; False: nothing; a stream: there.

    Examples
    --------
    >>> import io, springfem
    >>> log = io.StringIO()
    >>> lat = springfem.lattices.random(4, 4)
    >>> with showing(log):
    ...     res = springfem.relax(springfem.Model(lat), lat.points)
    >>> log.getvalue().startswith("relax: ")
    True
    """
    token = _SETTING.set(_stream(progress))
    try:
        yield
    finally:
        _SETTING.reset(token)


def _in_notebook(stream):
    """True in a Jupyter kernel, for its own stdout / stderr (what tqdm.auto checks)."""
    if stream not in (sys.stdout, sys.stderr) or "ipykernel" not in sys.modules:
        return False
    return "IPKernelApp" in getattr(_shell(), "config", {})


def _shell():
    ipython = sys.modules.get("IPython")
    return ipython.get_ipython() if ipython is not None else None


def _widgets():
    """Whether the kernel's front end can show tqdm's widget: ipywidgets is there and the
    kernel is no Qt console or Spyder (the test of tqdm.autonotebook)."""
    if any(k == "QT_API" or k.startswith("SPYDER") for k in os.environ):
        return False
    kind = type(_shell()).__name__.lower()
    if "qt" in kind or "spyder" in kind:
        return False
    try:
        from tqdm.notebook import IProgress  # None when ipywidgets is missing
    except ImportError:
        return False
    return IProgress is not None


def display(stream, depth=0):
    """How a stage ``depth`` stages deep writes to ``stream``: None, "plain", "tty",
    "notebook" (a widget) or "text" (a notebook's one text bar; see the module notes)."""
    if stream is None:
        return None
    if _in_notebook(stream):
        if _widgets():
            return "notebook"
        return "text" if depth == 0 else None
    isatty = getattr(stream, "isatty", None)
    if isatty is not None and isatty():
        return "tty"
    return "plain" if depth == 0 else None


@contextlib.contextmanager
def stage(name, total=None, *, progress=None, unit="it", limit=None):
    """Open a named stage of work; yield its :class:`Stage`.

    Parameters
    ----------
    name : str
        What runs, e.g. ``"relax"``, ``"modes"``, ``"hysteresis"``.
    total : int, optional
        The number of steps when it is known: a bar with ETA. None: a live count.
    progress : None, bool or file-like
        None: as the code around it (:func:`showing`; off by default); False: off;
        True: on ``sys.stderr``; a stream: there.
    unit : str
        What a step is (``"it"``, ``"step"``, ``"task"``), shown with the counts.
    limit : int, optional
        An upper bound that is not a total (a relaxation's ``maxiter``), shown as such.

    Yields
    ------
    Stage
        Call :meth:`Stage.update` per step (or :meth:`Stage.callback` per iteration).
        Stages opened inside the block (the relaxations of a protocol step) are shown
        as this one is, unless they say otherwise.
    """
    stream = _stream(progress)
    depth = _DEPTH.get()
    s = Stage(name, total, stream, display(stream, depth), depth, unit, limit)
    # only a shown stage makes those inside it nested: a silent one leaves them outermost
    setting, deeper = _SETTING.set(stream), _DEPTH.set(depth + s.shown)
    try:
        yield s
    finally:
        _DEPTH.reset(deeper)
        _SETTING.reset(setting)
        s.close()


class Stage:
    """One named stage on the way: counts steps and shows them (see :func:`stage`).

    Attributes
    ----------
    name : str
    total : int or None
    n : int
        Steps done so far.
    values : dict
        The last numbers given to :meth:`update` or :meth:`status` (name -> float).
    note : str
        What runs now (:meth:`phase`).
    mode : {None, "plain", "tty", "notebook", "text"}
        How it is shown (None: not at all; see :func:`display`).
    lines : int
        Plain lines written.
    every : int
        Without a total: a plain line every this many steps (default :data:`EVERY`).
    """

    def __init__(self, name, total, stream, mode, depth, unit="it", limit=None):
        self.name, self.unit, self.limit = str(name), unit, limit
        self.total = None if total is None else int(total)
        self.stream, self.mode, self.n, self.values, self.lines = stream, mode, 0, {}, 0
        self.note, self._phased, self.every = "", False, EVERY
        self._t0, self._written, self._bar = time.perf_counter(), -1, None
        if mode in ("tty", "notebook", "text"):
            desc = self.name if limit is None else f"{self.name} (max {limit} {unit})"
            self._bar = _tqdm(mode)(total=self.total, desc=desc, unit=unit,
                                    file=None if mode == "notebook" else stream, position=depth,
                                    leave=depth == 0, dynamic_ncols=True)

    @property
    def shown(self):
        """Whether this stage writes anything."""
        return self.mode is not None

    def update(self, n=1, **values):
        """Count ``n`` more steps; ``values`` (name -> number) are shown beside the count."""
        self.n += int(n)
        self.note = ""  # the phase that ran is over
        self.values.update({k: float(v) for k, v in values.items()})
        if self._bar is not None:
            self._bar.set_postfix_str(self._postfix(), refresh=False)
            self._bar.update(int(n))
        elif self.mode == "plain" and self._due():
            self._line()

    def set_total(self, total):
        """Give (or change) the number of steps, once it is known."""
        self.total = None if total is None else int(total)
        if self._bar is not None:
            self._bar.total = self.total
            self._bar.refresh()

    def status(self, nit, **values):
        """Set the count to ``nit`` (an iteration number) and show ``values`` beside it."""
        self.update(int(nit) - self.n, **values)

    def callback(self, result):
        """A ``relax`` callback: show the iteration, energy and gradient max-norm."""
        self.status(getattr(result, "nit", self.n + 1),
                    E=getattr(result, "energy", math.nan),
                    g=getattr(result, "grad_norm", math.nan))

    def phase(self, text):
        """Say what runs now (a part of a stage with no count of its own, e.g. an eigensolve).

        A plain stream gets one line per phase, a bar shows it beside its count.
        """
        self.note, self._phased = str(text), True
        if self._bar is not None:
            self._bar.set_postfix_str(self._postfix(), refresh=True)
        elif self.mode == "plain":
            self._line()

    def write(self, text):
        """Write one line of text without breaking the bar."""
        if self._bar is not None:
            self._bar.write(text, file=self.stream)
        elif self.stream is not None:
            print(text, file=self.stream, flush=True)

    def close(self):
        """End the stage: the last plain line, or the bar closed."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif self.mode == "plain" and self._written != self.n:
            self._line(done=True)

    def _due(self):
        if self._phased:  # each phase had its line when it began: only the end now
            return self.n == self.total
        if self.total:
            every = max(1, math.ceil(self.total / LINES))
            return self.n // every > max(self._written, 0) // every or self.n == self.total
        return self.n // self.every > max(self._written, 0) // self.every

    def _postfix(self):
        names = {"E": "E", "g": "|g|max"}
        fmt = {"E": ".10e", "g": ".3e"}
        shown = [f"{names.get(k, k)} = {v:{fmt.get(k, '.6g')}}" for k, v in self.values.items()]
        return "  ".join([self.note] + shown if self.note else shown)

    def _line(self, done=False):
        elapsed = time.perf_counter() - self._t0
        if self.total:
            head = f"{self.name}: {self.n}/{self.total} ({100 * self.n / self.total:.0f}%)"
            left = elapsed / self.n * (self.total - self.n) if self.n else math.nan
            estimate = self.n and not self.note and self.n < self.total and not done
            tail = f"{elapsed:.1f} s" + (f", ETA {left:.0f} s" if estimate else "")
        else:
            of = f" (max {self.limit})" if self.limit is not None else ""
            head = f"{self.name}: {self.unit} {self.n}{of}" + (", done" if done else "")
            tail = f"{elapsed:.1f} s"
        parts = [head, self._postfix(), tail]
        print("  ".join(p for p in parts if p), file=self.stream, flush=True)
        self._written, self.lines = self.n, self.lines + 1


def _tqdm(mode):
    """tqdm's notebook widget for "notebook", its console bar for the others."""
    if mode == "notebook":
        from tqdm.notebook import tqdm
    else:
        from tqdm.std import tqdm
    return tqdm
