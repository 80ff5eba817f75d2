"""Errors of bad input, and the exit statuses of the ``springfem`` command.

Every error a user can fix by changing what they gave springfem derives from
:class:`InputError` and names the offending input first:

- :class:`SceneError`: a scene key, e.g. ``[lattice] rows: expected an integer >= 2``;
- :class:`StoreError`: a results directory, e.g. ``out: made by a different scene ...``;
- :class:`SchedulerError`: the Dask scheduler of a sweep, e.g. ``--scheduler tcp://...``.

The command line maps exceptions to exit statuses in one place, :func:`exit_status`; the
statuses are listed for users in ``docs/errors.md``.

Examples
--------
>>> err = SceneError("[lattice] rows", "expected an integer >= 2, got 'eight'")
>>> str(err), err.key, exit_status(err)
("[lattice] rows: expected an integer >= 2, got 'eight'", '[lattice] rows', 2)
>>> exit_status(RuntimeError("no convergence")), exit_status(KeyboardInterrupt())
(1, 130)
"""

from __future__ import annotations

__all__ = ["InputError", "ConvergenceWarning", "SceneError", "StoreError", "SchedulerError",
           "exit_status", "EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "EXIT_INTERRUPTED"]

#: Success.
EXIT_OK = 0
#: The run failed: a solver error, no convergence with ``[solver] require_converged``, an
#: output that could not be written, a failed task of a sweep, a damaged record.
EXIT_FAILED = 1
#: Bad input: an invalid scene, a missing file, a TOML syntax error, a bad command line,
#: a results directory of another scene, an unreachable scheduler (any :class:`InputError`).
EXIT_USAGE = 2
#: Interrupted (Ctrl-C): 128 + SIGINT, as shells report it.
EXIT_INTERRUPTED = 130


class ConvergenceWarning(RuntimeWarning):
    """A relaxation stopped at its iteration limit before it converged."""


class InputError(ValueError):
    """Bad input, fixable by the user. ``key`` names the input, e.g. ``"[lattice] rows"``.

    Parameters
    ----------
    key : str
        The offending input (a scene key, a directory, a command-line option); may be empty.
    message : str
        What is wrong with it, without the key.
    """

    def __init__(self, key, message):
        self.key = key
        self.message = message  # without the key
        super().__init__(f"{key}: {message}" if key else message)

    def __reduce__(self):
        # Rebuild from the fields (not the joined message) so the error survives pickling,
        # e.g. from a Dask worker.
        return (type(self), (self.key, self.message))


class SceneError(InputError):
    """An invalid scene. ``key`` names the offending key, e.g. ``"[lattice] rows"``."""


class StoreError(InputError):
    """A results directory that cannot be used. ``key`` is the directory."""


class SchedulerError(InputError):
    """A Dask scheduler that cannot be reached or started. ``key`` is the option."""


def exit_status(err):
    """The exit status of the ``springfem`` command for an exception that ended a command.

    Parameters
    ----------
    err : BaseException

    Returns
    -------
    int
        :data:`EXIT_USAGE` for an :class:`InputError`, :data:`EXIT_INTERRUPTED` for
        ``KeyboardInterrupt``, :data:`EXIT_FAILED` for anything else.
    """
    if isinstance(err, InputError):
        return EXIT_USAGE
    if isinstance(err, KeyboardInterrupt):
        return EXIT_INTERRUPTED
    return EXIT_FAILED
