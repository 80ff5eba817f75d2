"""What the command line shares: exit statuses and the error and warning lines on stderr."""

from __future__ import annotations

import sys

__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "error", "warning"]

#: Exit statuses: success, a run that failed, bad input.
EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def error(message):
    """Print ``springfem: error: <message>`` on stderr (no traceback)."""
    print(f"springfem: error: {message}", file=sys.stderr)


def warning(message):
    """Print ``springfem: warning: <message>`` on stderr."""
    print(f"springfem: warning: {message}", file=sys.stderr)
