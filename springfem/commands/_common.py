"""What the command modules share: the error line on stderr."""

from __future__ import annotations

import sys

__all__ = ["error"]


def error(message):
    """Print ``springfem: error: <message>`` on stderr (no traceback)."""
    print(f"springfem: error: {message}", file=sys.stderr)
