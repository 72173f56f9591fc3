"""Atomic output: write to a temporary file in the target folder, then rename.

A reader (or a crash, or Ctrl-C) sees either the previous file or the complete
new one, never a partial file: ``os.replace`` is atomic on POSIX and Windows
when source and target are on the same file system, which a sibling temporary
file guarantees.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from pincal.exceptions import InputError, UsageError

__all__ = ["atomic_write", "atomic_open", "check_writable"]


def check_writable(path: str | os.PathLike[str], *, force: bool) -> Path:
    """Refuse to overwrite an existing file unless ``force``; return the path."""
    p = Path(path)
    if p.exists() and not force:
        raise UsageError(f"{p}: exists; pass --force to overwrite it")
    if p.exists() and p.is_dir():
        raise UsageError(f"{p}: is a directory, expected a file path")
    return p


def _block_sigint() -> object | None:
    """Defer SIGINT while a temporary file is created (so its name is never lost)."""
    import signal
    import threading

    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        return None
    return signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})


def _restore(mask: object | None) -> None:
    if mask is not None:
        import signal

        signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # a deferred SIGINT is raised here


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w", **kwargs) -> Iterator[IO]:
    """Open a temporary sibling of ``path`` for writing; rename it over ``path`` on success.

    On any exception (including ``KeyboardInterrupt``) the temporary file is
    removed and ``path`` is left as it was. SIGINT is deferred for the instant
    the temporary file is being created, so an interrupt can never leave a
    temporary file behind whose name is unknown.
    """
    if "w" not in mode:
        raise ValueError("atomic_open is for writing; mode must contain 'w'")
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{target}: folder {folder} does not exist")
    tmp: Path | None = None
    fd: int | None = None
    mask = _block_sigint()
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
        tmp = Path(tmp_name)
        _restore(mask)
        mask = None
        fh = os.fdopen(fd, mode, **kwargs)
        fd = None  # owned by fh now
        with fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        # Keep the permissions a plain open() would have given.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, target)
        tmp = None
    except BaseException:
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)
        if tmp is not None:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
        raise
    finally:
        _restore(mask)


def atomic_write(path: str | os.PathLike[str], data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8, or bytes) to ``path`` atomically."""
    if isinstance(data, bytes):
        with atomic_open(path, "wb") as fh:
            fh.write(data)
    else:
        with atomic_open(path, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(data)
    return Path(path)
