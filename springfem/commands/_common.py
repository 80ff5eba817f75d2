"""What the command line shares: the error and warning lines on stderr, and the exit status.

The exit statuses and the exceptions they stand for are defined once, in
:mod:`springfem.errors` (listed for users in ``docs/errors.md``).
"""

from __future__ import annotations

import sys

from springfem.errors import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    InputError,
    exit_status,
)

__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "EXIT_INTERRUPTED", "error", "warning",
           "fail"]


def error(message):
    """Print ``springfem: error: <message>`` on stderr (no traceback)."""
    print(f"springfem: error: {message}", file=sys.stderr)


def warning(message):
    """Print ``springfem: warning: <message>`` on stderr."""
    print(f"springfem: warning: {message}", file=sys.stderr)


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
