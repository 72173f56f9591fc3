"""Result folders that appear whole or not at all.

:func:`folder_being_written` hands out a temporary folder beside the target;
when the block ends without an exception the temporary folder is renamed into
place, otherwise it is removed and the target is left as it was. An existing
target is replaced only with ``force``, and only if it is empty or is a pincal
result of the command's own kind (a :class:`FolderKind`): it holds the kind's
record (a file pincal wrote, checked by content, not by name alone) and
*nothing else* than what pincal writes into such a folder. A folder that also
holds one file of the user's is never replaced; the error lists what is
foreign. A symbolic link given as the folder is refused, with or without
``force`` (replacing the link would leave the folder it points to untouched,
replacing that folder would write outside the path given). An
:class:`OSError` on the way (permission, read-only file system, no space) is
raised as a :class:`~pincal.exceptions.FileSystemError` naming the target
folder, and nothing is left behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Any

from pincal.exceptions import FileSystemError, UsageError, warn
from pincal.io.atomic import temporary_name

__all__ = ["folder_being_written", "check_folder_target", "FolderKind", "foreign_entries",
           "pincal_record", "json_object"]

#: How many foreign entries an error message lists.
_LISTED = 5


def _any_file(path: Path) -> bool:
    return True


@dataclass(frozen=True)
class FolderKind:
    """What pincal writes into one kind of result folder (a calibration, a demo, a study).

    ``records`` are the kind's record files with a test of their content (``None``:
    any file of that name); a folder is of this kind when it holds at least one that
    passes (a kind without records, e.g. a ``figures/`` folder, needs none). ``files``
    are ``fnmatch`` patterns (case-sensitive) of the other regular files pincal writes
    there; ``pincal_json`` admits any further ``*.json`` that is a pincal record of one
    of these schema kinds (e.g. ``pincal validate -o NAME.json``); ``folders`` maps
    sub-folder name patterns to the kind of their content.
    """

    what: str
    records: tuple[tuple[str, Callable[[Path], bool] | None], ...] = ()
    files: tuple[str, ...] = ()
    pincal_json: tuple[str, ...] = ()
    folders: tuple[tuple[str, FolderKind], ...] = ()

    @property
    def record_names(self) -> str:
        return " or ".join(name for name, _ in self.records)


def _head(path: Path, size: int = 4096) -> str:
    try:
        with open(path, "rb") as fh:
            return fh.read(size).decode("utf-8", errors="replace")
    except OSError:
        return ""


def pincal_record(*kinds: str) -> Callable[[Path], bool]:
    """A test: the file is a pincal record (:mod:`pincal.io.records`) whose schema is of
    one of ``kinds`` (``"calibration"`` for ``pincal.calibration/N``). Reads the file's
    first bytes only (a record's ``schema`` comes first)."""
    pattern = re.compile(r'\A\s*\{\s*"schema"\s*:\s*"pincal\.(' + "|".join(map(re.escape, kinds))
                         + r')/')
    return lambda path: bool(pattern.match(_head(path)))


def json_object(test: Callable[[Mapping[str, Any]], bool],
                max_bytes: int = 64 * 1024 * 1024) -> Callable[[Path], bool]:
    """A test: the file parses as a JSON object (at most ``max_bytes``) that ``test``
    accepts (for records without a schema: pincal's older files, demo and study)."""
    def check(path: Path) -> bool:
        try:
            if path.stat().st_size > max_bytes:
                return False
            with open(path, encoding="utf-8") as fh:
                data = json.load(fh)
        except (OSError, ValueError):
            return False
        try:
            return isinstance(data, dict) and bool(test(data))
        except (KeyError, TypeError, AttributeError):
            return False
    return check


def _is_record(path: Path, test: Callable[[Path], bool] | None) -> bool:
    return path.is_file() and not path.is_symlink() and (test is None or test(path))


def foreign_entries(folder: Path, kind: FolderKind, prefix: str = "") -> tuple[list[str], bool]:
    """The entries of ``folder`` pincal does not write into a folder of ``kind`` (paths
    relative to ``folder``, a sub-folder with a trailing ``/``), and whether the folder
    holds the kind's record. Symbolic links are always foreign (never followed)."""
    foreign: list[str] = []
    has_record = not kind.records
    records = dict(kind.records)
    with os.scandir(folder) as it:
        entries = sorted(it, key=lambda e: e.name)
    for entry in entries:
        name, rel = entry.name, prefix + entry.name
        path = Path(entry.path)
        if entry.is_symlink():
            foreign.append(f"{rel} (a symbolic link)")
        elif entry.is_dir(follow_symlinks=False):
            sub = next((k for pattern, k in kind.folders if fnmatchcase(name, pattern)), None)
            if sub is None:
                foreign.append(rel + "/")
                continue
            inner, sub_record = foreign_entries(path, sub, rel + "/")
            if not sub_record:
                foreign.append(f"{rel}/ (no {sub.record_names}: not a pincal {sub.what})")
            else:
                foreign += inner
        elif not entry.is_file(follow_symlinks=False):
            foreign.append(f"{rel} (not a regular file)")
        elif name in records:
            if _is_record(path, records[name]):
                has_record = True
            else:
                foreign.append(f"{rel} (not pincal's {name})")
        elif any(fnmatchcase(name, pattern) for pattern in kind.files):
            pass
        elif (kind.pincal_json and name.endswith(".json")
              and pincal_record(*kind.pincal_json)(path)):
            pass
        else:
            foreign.append(rel)
    return foreign, has_record


def _refuse_unless_replaceable(target: Path, kind: FolderKind) -> None:
    try:
        foreign, has_record = foreign_entries(target, kind)
        empty = not any(target.iterdir())
    except OSError as err:
        raise FileSystemError.from_os_error(err, target, "read") from None
    if empty or (has_record and not foreign):
        return
    reasons = []
    if not has_record:
        reasons.append(f"no {kind.record_names} written by pincal")
    if foreign:
        listed = ", ".join(foreign[:_LISTED])
        more = f" and {len(foreign) - _LISTED} more" if len(foreign) > _LISTED else ""
        reasons.append(f"{len(foreign)} entr{'y' if len(foreign) == 1 else 'ies'} pincal "
                       f"does not write into a {kind.what}: {listed}{more}")
    raise UsageError(
        f"{target}: exists and holds files that are not a pincal result ("
        + "; ".join(reasons) + "); it is not replaced, even with --force: write to another "
        "folder (-o) or " + ("remove them first" if foreign else "empty it first"))


def check_folder_target(folder: str | os.PathLike[str], *, force: bool,
                        kind: FolderKind | None = None) -> Path:
    """Refuse a target that exists (without ``force``), is a symbolic link, is not a
    folder, or is a folder that is neither empty nor a pincal result of ``kind`` (its
    record and nothing foreign: :func:`foreign_entries`); return it. Without ``kind``
    only an empty folder is replaced."""
    target = Path(folder)
    try:
        os.lstat(target)
    except FileNotFoundError:
        return _check_parent(target)
    except OSError as err:
        raise FileSystemError.from_os_error(err, target, "write") from None
    if target.is_symlink():
        if not target.exists():
            raise UsageError(f"{target}: is a dangling symbolic link; remove it or choose "
                             "another folder")
        raise UsageError(f"{target}: is a symbolic link (to {os.readlink(target)}); a result "
                         "folder is written as a real folder and a link is never replaced, even "
                         "with --force: give the folder it points to "
                         f"(-o {target.resolve()}) or remove the link")
    if not target.is_dir():
        raise UsageError(f"{target}: exists and is not a folder")
    if not force:
        raise UsageError(f"{target}: exists; pass --force to replace it")
    _refuse_unless_replaceable(target, kind or FolderKind("result folder"))
    return _check_parent(target)


def _check_parent(target: Path) -> Path:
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


_LEFTOVER = re.compile(r"^\.(?P<name>.+)\.[0-9a-f]{12}\.old$")


def leftover_folders(folder: str | os.PathLike[str]) -> list[Path]:
    """Hidden ``.NAME.RANDOM.old`` siblings of ``folder``: previous versions of it that a
    replacement moved aside and could not remove (an interrupt, a file held open)."""
    target = Path(folder)
    parent = target.parent if str(target.parent) else Path(".")
    try:
        entries = sorted(os.listdir(parent))
    except OSError:
        return []
    out = []
    for e in entries:
        m = _LEFTOVER.match(e)
        if m and m.group("name") == target.name and (parent / e).is_dir():
            out.append(parent / e)
    return out


def warn_leftovers(folder: str | os.PathLike[str]) -> list[Path]:
    """Warn about each :func:`leftover_folders` of ``folder``, naming it; return them."""
    found = leftover_folders(folder)
    for old in found:
        warn(f"{old}: a previous version of {Path(folder).name} left behind when it was "
             "replaced (its removal was interrupted or incomplete); it is not part of the "
             f"result: remove it by hand (rm -r {old})")
    return found


@contextlib.contextmanager
def folder_being_written(folder: str | os.PathLike[str], *, force: bool,
                         kind: FolderKind | None = None) -> Iterator[Path]:
    """A temporary sibling of ``folder`` to fill; renamed to ``folder`` when the block ends.

    The target is checked (:func:`check_folder_target`) before the block and again just
    before it is replaced: a file put into it meanwhile is not lost."""
    target = check_folder_target(folder, force=force, kind=kind)
    warn_leftovers(target)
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
        if os.path.lexists(target):
            check_folder_target(target, force=force, kind=kind)
            # Replace: move the old folder aside, the new one in, then drop the old one.
            old = temporary_name(target, ".old")
            os.replace(target, old)
            try:
                os.replace(tmp, target)
            except BaseException:
                os.replace(old, target)
                raise
            shutil.rmtree(old, ignore_errors=True)
            if os.path.lexists(old):
                warn(f"{target}: replaced, but the previous folder could not be removed "
                     f"completely; remove {old} by hand")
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
