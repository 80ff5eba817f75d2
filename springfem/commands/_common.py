"""What the command line shares: the error and warning lines on stderr, the exit status, and
where the library's log records and progress go.

The exit statuses and the exceptions they stand for are defined once, in
:mod:`springfem.errors` (listed for users in ``docs/errors.md``). The library speaks through
the ``springfem`` logger (:mod:`logging`); :func:`messages` shows its records on stderr as
``springfem: <message>`` (``springfem: warning: <message>`` from WARNING up).
"""

from __future__ import annotations

import contextlib
import logging
import sys

from tqdm.std import tqdm

from springfem.errors import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    InputError,
    exit_status,
)

__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "EXIT_INTERRUPTED", "counted", "error",
           "warning", "fail", "messages", "say"]


def say(line):
    """One line on stderr, above any progress bar there (which is drawn again below it)."""
    if getattr(tqdm, "_instances", None):  # a bar is drawn: tqdm clears and redraws it
        tqdm.write(line, file=sys.stderr)
    else:
        print(line, file=sys.stderr, flush=True)


def error(message):
    """Print ``springfem: error: <message>`` on stderr (no traceback)."""
    say(f"springfem: error: {message}")


def warning(message):
    """Print ``springfem: warning: <message>`` on stderr."""
    say(f"springfem: warning: {message}")


class _Lines(logging.Handler):
    """The ``springfem`` logger's records as the command's own lines on stderr."""

    def emit(self, record):
        try:
            text = record.getMessage()
            say(f"springfem: warning: {text}" if record.levelno >= logging.WARNING
                 else f"springfem: {text}")
        except Exception:  # a broken record must not end the run
            self.handleError(record)


@contextlib.contextmanager
def messages(quiet=False):
    """Show the library's log records on stderr while the command runs.

    Parameters
    ----------
    quiet : bool
        Warnings and errors only (``--quiet``); otherwise INFO too (e.g. "already done").
    """
    logger = logging.getLogger("springfem")
    handler, before = _Lines(), (logger.level, logger.propagate)
    logger.addHandler(handler)
    logger.setLevel(logging.WARNING if quiet else logging.INFO)
    logger.propagate = False  # the command's lines only, not those of a root handler too
    try:
        yield logger
    finally:
        logger.removeHandler(handler)
        logger.level, logger.propagate = before


def fail(err, what="run", interrupted="interrupted"):
    """Report the exception that ended a command on stderr; return its exit status.

    Parameters
    ----------
    err : BaseException
        An :class:`~springfem.errors.InputError` is printed as it is (it names the input),
        ``KeyboardInterrupt`` as ``interrupted``, anything else as ``<what> failed: <type>:
        <message>``.
    what : str
        What failed, e.g. ``"run"`` or ``"reproduce bistability"``.
    interrupted : str
        The line for ``KeyboardInterrupt``.

    Returns
    -------
    int
        :func:`springfem.errors.exit_status` of ``err``.
    """
    if isinstance(err, InputError):
        error(err)
    elif isinstance(err, KeyboardInterrupt):
        error(interrupted)
    else:
        error(f"{what} failed: {type(err).__name__}: {err}")
    return exit_status(err)


def counted(bar):
    """A ``callback(done, total)`` (an experiment's, a design search's) shown on ``bar``, a
    :func:`springfem.progress.stage`: its total set on the first call, then the count done."""
    def update(done, total):
        if total != bar.total:
            bar.set_total(total)
        bar.status(done)
    return update
