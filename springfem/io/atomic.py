"""Atomic files: written under temporary names, renamed over the final names only when complete."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

__all__ = ["atomic_files"]


def _tmp_name(path):
    """A temporary name beside ``path`` (same folder and suffix), never a written name."""
    import uuid

    return path.with_name(f".tmp-{path.stem}.{uuid.uuid4().hex[:8]}{path.suffix}")


def _commit(pairs):
    """fsync then rename every (temporary, final) pair; on error remove the temporaries."""
    try:
        for tmp, _ in pairs:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        for tmp, final in pairs:
            os.replace(tmp, final)
    except BaseException:
        _discard(pairs)
        raise


def _discard(pairs):
    for tmp, _ in pairs:
        Path(tmp).unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_files(*paths):
    """Write files under temporary names, renamed over ``paths`` only when all are complete.

    Yields the temporary paths (same folders and suffixes). On any error, including a full
    disk, the temporaries are removed and the files at ``paths`` are left as they were.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = pathlib.Path(d) / "a.txt"
    ...     with atomic_files(path) as (tmp,):
    ...         _ = tmp.write_text("complete")
    ...     path.read_text(), sorted(p.name for p in path.parent.iterdir())
    ('complete', ['a.txt'])
    """
    paths = [Path(p) for p in paths]
    pairs = [(_tmp_name(p), p) for p in paths]
    try:
        yield [tmp for tmp, _ in pairs]
    except BaseException:
        _discard(pairs)
        raise
    _commit(pairs)
