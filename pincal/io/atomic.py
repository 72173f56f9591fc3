"""Atomic output: write to a temporary file in the target folder, then rename.

A reader (or a crash, or Ctrl-C) sees either the previous file or the complete
new one, never a partial file: ``os.replace`` is atomic on POSIX and Windows
when source and target are on the same file system, which a sibling temporary
file guarantees.

Every :class:`OSError` while reading or writing (permission, read-only file
system, no space, file size limit, a folder where a file is expected) becomes a
:class:`~pincal.exceptions.FileSystemError` naming the path and the cause; the
temporary file is removed, so a failed write leaves the old file as it was.
Outputs are only ever regular files: a path that is a folder, a device, a FIFO
or a socket (or a symbolic link to one) is refused, with or without ``force``;
a symbolic link, even a dangling one, counts as an existing output.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
from pathlib import Path
from typing import IO

from pincal.exceptions import FileSystemError, UsageError

__all__ = ["atomic_write", "atomic_open", "check_writable", "read_bytes", "file_kind"]


def file_kind(mode: int) -> str:
    """What an ``st_mode`` is, in words (``"a folder"``, ``"a character device"``, ...)."""
    for test, name in ((stat.S_ISREG, "a regular file"), (stat.S_ISDIR, "a folder"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISLNK, "a symbolic link")):
        if test(mode):
            return name
    return "not a regular file"


def _not_regular(p: Path, what: str) -> FileSystemError:
    return FileSystemError(
        f"{p}: is {what}, not a regular file; pincal writes its outputs as regular files and "
        "never replaces a folder, device, FIFO or socket, even with --force: choose another "
        "path", path=str(p))


def check_writable(path: str | os.PathLike[str], *, force: bool) -> Path:
    """Refuse an output path that exists (without ``force``) or is not a regular file.

    A symbolic link counts as existing even if it dangles; with ``force`` the link itself
    is replaced (never what it points to), and only if it points to a regular file or
    nowhere.
    """
    p = Path(path)
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        return p
    except OSError as err:
        raise FileSystemError.from_os_error(err, p, "write") from None
    if stat.S_ISLNK(st.st_mode):
        try:
            target_mode: int | None = os.stat(p).st_mode
        except FileNotFoundError:
            target_mode = None
        except OSError as err:
            raise FileSystemError.from_os_error(err, p, "write") from None
        if target_mode is not None and not stat.S_ISREG(target_mode):
            raise _not_regular(p, f"a symbolic link to {file_kind(target_mode)}")
        if not force:
            what = "a dangling symbolic link" if target_mode is None else "a symbolic link"
            raise UsageError(f"{p}: exists ({what}); pass --force to replace it")
        return p
    if not stat.S_ISREG(st.st_mode):
        raise _not_regular(p, file_kind(st.st_mode))
    if not force:
        raise UsageError(f"{p}: exists; pass --force to overwrite it")
    return p


def read_bytes(path: str | os.PathLike[str]) -> bytes:
    """The bytes of ``path``; an :class:`OSError` becomes a :class:`FileSystemError`."""
    try:
        with open(path, "rb") as fh:
            return fh.read()
    except OSError as err:
        raise FileSystemError.from_os_error(err, path, "read") from None


def temporary_name(target: Path, suffix: str = ".tmp") -> Path:
    """A fresh hidden sibling name for ``target`` (``.NAME.RANDOM.tmp``).

    The caller records the name *before* creating the file or folder, so that an
    interrupt at any instant leaves nothing whose name is unknown. (Blocking SIGINT
    around ``tempfile.mkstemp`` is not enough: the mask is per thread, the kernel may
    hand the signal to a BLAS thread, and Python then raises KeyboardInterrupt in the
    main thread at its next check -- possibly inside mkstemp, after the file exists.)
    """
    folder = target.parent if str(target.parent) else Path(".")
    return folder / f".{target.name}.{os.urandom(6).hex()}{suffix}"


def _check_replaceable(target: Path) -> None:
    """Just before the rename: the target must still be absent, a regular file or a link."""
    try:
        st = os.lstat(target)
    except FileNotFoundError:
        return
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode)):
        raise _not_regular(target, file_kind(st.st_mode))


class _AtomicFile:
    """The context manager :func:`atomic_open` returns (a class, not a generator, so that
    no moment exists at which the temporary file exists but nothing will remove it: an
    interrupt inside ``__enter__`` cleans up there, one after it reaches ``__exit__``)."""

    def __init__(self, target: Path, mode: str, kwargs: dict) -> None:
        self.target, self.mode, self.kwargs = target, mode, kwargs
        self.tmp: Path | None = None
        self.fh: IO | None = None

    def __enter__(self) -> IO:
        target = self.target
        folder = target.parent if str(target.parent) else Path(".")
        if not folder.is_dir():
            what = "is not a folder" if folder.exists() else "does not exist"
            raise FileSystemError(f"{target}: cannot write: folder {folder} {what}",
                                  path=str(target))
        fd: int | None = None
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0) | \
            getattr(os, "O_BINARY", 0)
        try:
            for _ in range(100):
                self.tmp = temporary_name(target)  # known before the file exists
                try:
                    fd = os.open(self.tmp, flags, 0o600)
                    break
                except FileExistsError:
                    self.tmp = None
            else:
                raise FileExistsError(errno.EEXIST, "no free temporary name", str(target))
            self.fh = os.fdopen(fd, self.mode, **self.kwargs)
            fd = None  # owned by fh now
            return self.fh
        except BaseException as exc:
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
            self._discard()
            if isinstance(exc, OSError):
                raise FileSystemError.from_os_error(exc, target, "write") from exc
            raise

    def _discard(self) -> None:
        if self.fh is not None:
            with contextlib.suppress(OSError):
                self.fh.close()
        if self.tmp is not None:
            with contextlib.suppress(OSError):
                self.tmp.unlink()
            self.tmp = None

    def __del__(self) -> None:
        # A last resort: an interrupt at the very edge of __enter__ or __exit__.
        if getattr(self, "tmp", None) is not None:
            self._discard()

    def __exit__(self, exc_type, exc, tb) -> bool:  # noqa: ANN001
        try:
            fh, tmp = self.fh, self.tmp
            assert fh is not None and tmp is not None
            if exc_type is not None:
                self._discard()
                if issubclass(exc_type, OSError):
                    raise FileSystemError.from_os_error(exc, self.target, "write") from exc
                return False
            fh.flush()
            os.fsync(fh.fileno())
            fh.close()
            # Keep the permissions a plain open() would have given.
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)
            _check_replaceable(self.target)
            os.replace(tmp, self.target)
            self.tmp = None
        except BaseException as err:
            self._discard()
            if isinstance(err, OSError):
                raise FileSystemError.from_os_error(err, self.target, "write") from err
            raise
        return False


def atomic_open(path: str | os.PathLike[str], mode: str = "w", **kwargs) -> _AtomicFile:
    """Open a temporary sibling of ``path`` for writing; rename it over ``path`` on success.

    Use as ``with atomic_open(path) as fh: ...``. On any exception (including
    ``KeyboardInterrupt``) the temporary file is removed and ``path`` is left as it
    was; an :class:`OSError` is raised as a :class:`FileSystemError` naming ``path``.
    The temporary file's name is recorded before it is created, so an interrupt can
    never leave a temporary file behind whose name is unknown.
    """
    if "w" not in mode:
        raise ValueError("atomic_open is for writing; mode must contain 'w'")
    return _AtomicFile(Path(path), mode, kwargs)


def atomic_write(path: str | os.PathLike[str], data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8, or bytes) to ``path`` atomically."""
    if isinstance(data, bytes):
        with atomic_open(path, "wb") as fh:
            fh.write(data)
    else:
        with atomic_open(path, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(data)
    return Path(path)
