"""Output the user names: folders that are usable before any work starts, files that never
replace what the harness did not write.

:func:`output_dir` is the one way a command gets its ``--out`` (or ``--plot``) folder: it is
created with its parents, or the command stops with one line before it has run or written
anything (a regular file in the way, a path under ``/proc``, a name over the file system's
limit, no permission), and a folder it created on the way to failing is removed again.

Every command that writes a file a user named (``harness recover IN OUT`` and whatever adopts
:func:`write_new`) goes through here. The rules:

- An existing output is never replaced, unless ``force`` is given, and then only when it is a
  regular file: never a directory, a device, a FIFO, a socket or a symlink (as root, a
  rename onto ``/dev/null`` would replace the device node).
- The content is written to a new temporary file beside the output, created exclusively
  (``O_EXCL``, a random name), so no other file is opened for writing, truncated or, on
  failure, deleted: the clean-up removes only the temporary file this call created. A fixed
  temporary name (``OUT.partial``) could be the command's own input.
- Without ``force`` the temporary file is published with ``link`` (which fails if the output
  appeared meanwhile) instead of ``rename`` (which would replace it).

Errors are one-line :class:`~el_harness.errors.InputError` (exit 2): the output is unusable.
"""

from __future__ import annotations

import contextlib
import errno
import os
import pathlib
import stat
import tempfile
from collections.abc import Callable
from typing import BinaryIO, TypeVar

from el_harness.errors import InputError

T = TypeVar("T")

_KINDS = ((stat.S_ISREG, "a regular file"), (stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
          (stat.S_ISLNK, "a symbolic link"))


def _kind(mode: int) -> str:
    for test, name in _KINDS:
        if test(mode):
            return name
    return "not a regular file"


def output_dir(path, what: str = "--out") -> pathlib.Path:
    """The folder ``path``, created with its parents, writable; else ``InputError`` naming ``what``.

    Args:
        path: the folder a user named (or a command's default).
        what: how the user named it, for the message (``--out``, ``--plot``).

    Returns:
        ``path`` as a Path.
    """
    path = pathlib.Path(path)
    created = []
    p = path
    while not os.path.lexists(p) and p != p.parent:
        created.append(p)
        p = p.parent
    try:
        for folder in reversed(created):
            os.mkdir(folder)
    except OSError as e:
        for folder in created:  # only what this call made, deepest first
            with contextlib.suppress(OSError):
                os.rmdir(folder)
        why = "a file is in the way" if isinstance(e, (FileExistsError, NotADirectoryError)) else e.strerror or e
        raise InputError(f"{what} {path}: cannot create the folder: {why}") from None
    try:
        st = os.stat(path)
    except OSError as e:
        raise InputError(f"{what} {path}: {e.strerror or e}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise InputError(f"{what} {path}: exists and is {_kind(st.st_mode)}, not a folder")
    if not os.access(path, os.W_OK | os.X_OK):
        raise InputError(f"{what} {path}: the folder is not writable")
    return path


def check_target(path: pathlib.Path, *, force: bool = False) -> None:
    """Raises ``InputError`` unless ``path`` may be written (see the module docstring).

    Args:
        path: the output a user named.
        force: allow replacing an existing regular file.
    """
    path = pathlib.Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        parent = path.parent
        if not parent.is_dir():
            raise InputError(f"{path}: cannot write here: {parent} is not a directory") from None
        return
    except OSError as e:
        raise InputError(f"{path}: cannot write here: {e.strerror or e}") from None
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{path} exists and is {_kind(st.st_mode)}; not replaced (name a new file)")
    if not force:
        raise InputError(f"{path} exists; not replaced (name a new file, or --force to replace it)")


def write_new(path: pathlib.Path, write: Callable[[BinaryIO], T], *, force: bool = False) -> T:
    """Writes ``path`` through ``write(stream)`` and publishes it only when complete.

    Args:
        path: the output.
        write: fills a binary stream; its return value is returned. An exception from it
            leaves ``path`` untouched (and no temporary file) and propagates.
        force: replace an existing regular file.

    Returns:
        What ``write`` returned.

    Raises:
        InputError: the output exists (without ``force``) or is not a regular file, its
            folder is missing, or the file cannot be written (disk full, read-only, ...).
    """
    path = pathlib.Path(path)
    check_target(path, force=force)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name[:200]}.", suffix=".tmp", dir=path.parent)
    except OSError as e:
        raise InputError(f"{path}: cannot write here: {e.strerror or e}") from None
    tmp = pathlib.Path(tmp_name)
    published = False
    try:
        with os.fdopen(fd, "wb") as f:
            out = write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp's 0600 would hide a log from its readers
        _publish(tmp, path, force)
        published = True
    except OSError as e:
        raise InputError(f"{path}: cannot write: {e.strerror or e}") from None
    finally:
        if not published:
            with contextlib.suppress(OSError):
                tmp.unlink()
    fsync_dir(path.parent)
    return out


def _publish(tmp: pathlib.Path, path: pathlib.Path, force: bool) -> None:
    if force:
        check_target(path, force=True)  # what is there now, not what was there at the start
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise InputError(f"{path} appeared while it was being written; not replaced") from None
    except OSError as e:
        if e.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK):
            raise
        # no hard links on this file system: a check and a rename (a window the link closes)
        check_target(path)
        os.rename(tmp, path)
    else:
        tmp.unlink()


def _read_umask() -> int:
    mask = os.umask(0)  # the only way to read it; done once, at import, before any thread writes
    os.umask(mask)
    return mask


_UMASK = _read_umask()


def fsync_dir(path: pathlib.Path) -> None:
    """Makes a rename or link in ``path`` durable (best effort: not every file system allows it)."""
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
