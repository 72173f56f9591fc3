"""Result folders that appear whole or not at all.

:func:`folder_being_written` hands out a temporary folder beside the target;
when the block ends without an exception the temporary folder is renamed into
place, otherwise it is removed and the target is left as it was. An existing
target is replaced only with ``force``, and only if it is empty or holds one of
the ``markers`` (the record file of a pincal result): a folder of the user's
own files is never replaced. An :class:`OSError` on the way (permission,
read-only file system, no space) is raised as a
:class:`~pincal.exceptions.FileSystemError` naming the target folder, and
nothing is left behind.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator, Sequence
from pathlib import Path

from pincal.exceptions import FileSystemError, UsageError
from pincal.io.atomic import temporary_name

__all__ = ["folder_being_written", "check_folder_target"]


def check_folder_target(folder: str | os.PathLike[str], *, force: bool,
                        markers: Sequence[str] = ()) -> Path:
    """Refuse a target that exists (without ``force``), is not a folder, or is a folder
    that is neither empty nor a pincal result (no file of ``markers``); return it."""
    target = Path(folder)
    try:
        os.lstat(target)
    except FileNotFoundError:
        pass
    except OSError as err:
        raise FileSystemError.from_os_error(err, target, "write") from None
    if target.is_symlink() and not target.exists():
        raise UsageError(f"{target}: is a dangling symbolic link; remove it or choose another "
                         "folder")
    if target.exists():
        if not target.is_dir():
            raise UsageError(f"{target}: exists and is not a folder")
        if not force:
            raise UsageError(f"{target}: exists; pass --force to replace it")
        if any(target.iterdir()) and not any((target / m).is_file() for m in markers):
            raise UsageError(f"{target}: exists and holds files that are not a pincal result "
                             f"(no {' or '.join(markers) or 'record file'}); it is not replaced, "
                             "even with --force: choose a new or empty folder")
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        what = "is not a folder" if parent.exists() else "does not exist"
        raise FileSystemError(f"{target}: cannot write: folder {parent} {what}", path=str(target))
    return target


def _as_fs_error(err: OSError, tmp: Path, target: Path) -> FileSystemError:
    """The error of a file inside the temporary folder, named by its place in the target."""
    name = str(err.filename) if err.filename is not None else str(target)
    if name.startswith(str(tmp)):
        name = str(target) + name[len(str(tmp)):]
    return FileSystemError.from_os_error(err, name, "write")


@contextlib.contextmanager
def folder_being_written(folder: str | os.PathLike[str], *, force: bool,
                         markers: Sequence[str] = ()) -> Iterator[Path]:
    """A temporary sibling of ``folder`` to fill; renamed to ``folder`` when the block ends."""
    target = check_folder_target(folder, force=force, markers=markers)
    tmp = temporary_name(target)  # known before it exists: an interrupt leaves nothing unnamed
    try:
        os.mkdir(tmp, 0o700)
    except BaseException as err:
        if not isinstance(err, FileExistsError):
            with contextlib.suppress(OSError):
                os.rmdir(tmp)
        if isinstance(err, OSError):
            raise FileSystemError.from_os_error(err, target, "write") from None
        raise
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)
        if target.exists():
            # Replace: move the old folder aside, the new one in, then drop the old one.
            old = temporary_name(target, ".old")
            os.replace(target, old)
            try:
                os.replace(tmp, target)
            except BaseException:
                os.replace(old, target)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, target)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(exc, FileSystemError) and exc.path and exc.path.startswith(str(tmp)):
            raise FileSystemError(str(exc).replace(str(tmp), str(target)),
                                  path=str(target) + exc.path[len(str(tmp)):],
                                  errno=exc.errno) from exc
        if isinstance(exc, OSError):
            raise _as_fs_error(exc, tmp, target) from exc
        raise
