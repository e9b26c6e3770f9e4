"""Crash-safe file writes: the one helper every output of pwactl goes through.

A file is written complete under a temporary name in its own directory, fsynced,
``os.replace``'d into place, and the directory is fsynced: a reader (or a killed writer's
successor) sees the old file or the new one, never a half-written one.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

from pwactl.errors import OutputError

__all__ = ["atomic_path", "atomic_write", "atomic_write_all", "check_output_path"]


@contextmanager
def atomic_path(path):
    """Yield a temporary path next to ``path`` to write to (by name: h5py, a compiler,
    matplotlib); when the block ends normally it replaces ``path``, else it is removed.
    Missing directories of ``path`` are made; a directory at ``path`` is refused
    (:class:`~pwactl.errors.OutputError`)."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a directory; expected a file name")
    blocker = next((p for p in [path.parent, *path.parent.parents] if p.exists()), None)
    if blocker is not None and not blocker.is_dir():
        raise OutputError(f"{path}: {blocker} is a file, not a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)  # as `synth -o new/dir/out.h5` does
    except OSError as exc:
        raise OutputError(f"{path}: cannot make its directory ({exc.strerror or exc})") from None
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def atomic_write(path, data) -> None:
    """Write ``data`` (bytes, or str as UTF-8) to ``path`` atomically."""
    if isinstance(data, str):
        data = data.encode("utf-8")
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def check_output_path(path, inputs=(), what="-o"):
    """Refuse, before any work, an output ``path`` that cannot take the file: a directory,
    one of the ``inputs`` (the spec: ``-o spec.toml`` would replace it with HDF5), or a
    directory that cannot be made or written (:class:`~pwactl.errors.OutputError`)."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{what} {path}: is a directory; expected a file name")
    for given in inputs:
        if isinstance(given, (str, os.PathLike)) and Path(given).exists() and path.exists() \
                and os.path.samefile(given, path):
            raise OutputError(f"{what} {path}: is the input {given}; name another file")
    blocker = next((p for p in [path.parent, *path.parent.parents] if p.exists()), None)
    if blocker is not None and not blocker.is_dir():
        raise OutputError(f"{what} {path}: {blocker} is a file, not a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{what} {path}: cannot make its directory "
                          f"({exc.strerror or exc})") from None
    if not os.access(path.parent, os.W_OK):
        raise OutputError(f"{what} {path}: cannot write in {path.parent}")


def atomic_write_all(files) -> None:
    """Write several files (``{path: bytes or str}``) so that none is replaced unless every
    one was written: all are written and fsynced under temporary names first, then renamed
    into place one after the other (a header never lands beside a stale source)."""
    staged = []
    try:
        for path, data in files.items():
            path = Path(path)
            if path.is_dir():
                raise OutputError(f"{path}: is a directory; expected a file name")
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise OutputError(f"{path}: cannot make its directory "
                                  f"({exc.strerror or exc})") from None
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            staged.append((tmp, path))
            with open(tmp, "wb") as fh:
                fh.write(data.encode("utf-8") if isinstance(data, str) else data)
                fh.flush()
                os.fsync(fh.fileno())
    except BaseException:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        raise
    for tmp, path in staged:
        os.replace(tmp, path)
    for parent in {path.parent for _, path in staged}:
        _fsync_dir(parent)


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - file systems that refuse it
        pass
    finally:
        os.close(fd)
