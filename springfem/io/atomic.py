"""Atomic files: every file springfem writes goes under a temporary name, renamed when complete.

One naming scheme for every temporary file, :func:`tmp_name`
(``.tmp-<stem>.<host>-<pid>-<8 hex><suffix>`` beside the final name: a digest of the host
name and the PID of the writing process), so that readers skip them (:data:`TMP_PREFIX`)
and a later run can find what an interrupted one left (:func:`leftover_temporaries`: those
of processes of this host that have ended), never what another run writes at the same time
into the same folder:

- :func:`write_atomic`: bytes to one file (write, fsync, ``os.replace``);
- :func:`atomic_files`: several files written by other code (meshio, pyvista), renamed over
  their final names only when all are complete;
- :func:`writable_dir`: a folder created if needed and checked to take files.

A crash or a full disk at any moment leaves the old file or the whole new one.
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import os
import re
import socket
import uuid
from pathlib import Path

from springfem.errors import StoreError

__all__ = ["atomic_files", "write_atomic", "writable_dir", "tmp_name", "leftover_temporaries",
           "TMP_PREFIX"]

#: Prefix of temporary files; never matches a record (``*.parquet``) or a written name.
TMP_PREFIX = ".tmp-"


def _host():
    """6 hex digits of the host name: tells the temporaries of hosts sharing a folder apart."""
    return hashlib.sha256(socket.gethostname().encode()).hexdigest()[:6]


def tmp_name(path):
    """A temporary name beside ``path`` (same folder and suffix), never a written name.

    The name carries the host (:func:`_host`) and the PID of this process.

    Examples
    --------
    >>> tmp_name(Path("out/a.vtu")).name.startswith(".tmp-a."), tmp_name(Path("a.vtu")).suffix
    (True, '.vtu')
    """
    path = Path(path)
    return path.with_name(f"{TMP_PREFIX}{path.stem}.{_host()}-{os.getpid()}-"
                          f"{uuid.uuid4().hex[:8]}{path.suffix}")


def _ended(pid):
    """True when no process ``pid`` runs (on this host); a PID of 0 never counts as ended."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # someone else's process
        return False
    return False


def leftover_temporaries(path):
    """The temporaries of ``path`` left by processes of this host that have ended.

    Only names made by :func:`tmp_name`; those of a running process (this one included,
    and any other run writing into the same folder) or of another host are not leftovers.
    """
    path = Path(path)
    pattern = (rf"{re.escape(TMP_PREFIX + path.stem)}\.([0-9a-f]{{6}})-(\d+)-[0-9a-f]{{8}}"
               rf"{re.escape(path.suffix)}")
    found = (re.fullmatch(pattern, tmp.name) for tmp in path.parent.glob(
        f"{glob.escape(TMP_PREFIX + path.stem)}.*{glob.escape(path.suffix)}"))
    return [path.with_name(m[0]) for m in found
            if m is not None and m[1] == _host() and _ended(int(m[2]))]


def _write_fd(fd, data):
    """Write all of ``data`` to file descriptor ``fd`` (the one place bytes hit the disk)."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _fsync(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path, data):
    """Write ``data`` to ``path`` so that readers see the old file or the whole new one.

    The bytes go to a temporary file in the same folder, which is flushed to disk and then
    renamed over ``path`` (``os.replace``). On any error (a full disk, say) the temporary
    file is removed and the error propagates; ``path`` is untouched.

    Parameters
    ----------
    path : path-like
    data : bytes
    """
    path = Path(path)
    tmp = tmp_name(path)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    try:
        try:
            _write_fd(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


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
    pairs = [(tmp_name(p), Path(p)) for p in paths]
    try:
        yield [tmp for tmp, _ in pairs]
        for tmp, _ in pairs:
            _fsync(tmp)
        for tmp, final in pairs:
            os.replace(tmp, final)
    except BaseException:
        for tmp, _ in pairs:
            tmp.unlink(missing_ok=True)
        raise


def writable_dir(path, what="output directory"):
    """Create ``path`` if needed and check that files can be written there.

    Raises
    ------
    StoreError
        Naming the path, if it is not a directory or a probe file cannot be created (the
        check works for root too, for whom permission bits say little).
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = tmp_name(path / "probe")
        probe.write_bytes(b"")
        probe.unlink(missing_ok=True)
    except OSError as err:
        why = err.strerror or type(err).__name__
        if isinstance(err, FileExistsError | NotADirectoryError):
            why = "a file is in the way (not a directory)"
        raise StoreError(str(path), f"{what} is not writable: {why}") from None
    return path
