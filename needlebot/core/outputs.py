"""Output paths checked before any work (stdlib only): a file to write is not a folder and not
a FIFO or device, its folder exists or can be made (no file in the way), and a file can really
be created there (a probe file, so that a read-only filesystem is found even for root, whom
permission bits do not stop). Each message names the option, the path and the problem.
"""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from collections.abc import Sequence
from pathlib import Path

from needlebot.core.errors import UserError

#: errno values of a full disk or an exceeded quota.
DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)


def disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` is a write that failed because the disk (or quota) is full."""
    return isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS


def disk_full_message(exc: OSError) -> str:
    """One line for a full disk: what could not be written and that a rerun resumes."""
    where = f" writing {exc.filename}" if exc.filename else ""
    return (
        f"the disk is full ({exc.strerror or 'no space left'}{where}); free some space and run "
        "the same command again: the finished work is kept and the run resumes"
    )


def _nearest_existing(path: Path) -> Path:
    p = Path(os.path.abspath(path))
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def _reason(exc: OSError) -> str:
    if exc.errno == errno.EROFS:
        return "read-only filesystem"
    if exc.errno == errno.ENOSPC:
        return "the disk is full"
    return exc.strerror or type(exc).__name__


def check_output_dir(folder: str | os.PathLike[str], what: str) -> Path:
    """``folder`` is (or can be made as) a folder where files can be written; returns it.

    Raises:
        UserError: a file is in the way, or nothing can be written there (read-only, no
            permission, full disk).
    """
    folder = Path(folder)
    if str(folder).strip() == "":
        raise UserError(f"{what} names no folder")
    base = _nearest_existing(folder)
    if not base.is_dir():
        raise UserError(f"{what}: {folder} cannot be created: {base} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=base, prefix=".needlebot-probe-")
    except OSError as exc:
        raise UserError(f"{what}: cannot write in {base} ({_reason(exc)})") from None
    os.close(fd)
    os.unlink(probe)
    return folder


def check_output_file(
    path: str | os.PathLike[str], what: str, suffixes: Sequence[str] = ()
) -> Path:
    """``path`` is a file that can be written (replaced if it exists); returns it.

    ``suffixes``: the accepted endings (lower case, with the dot), none to accept any.

    Raises:
        UserError: an empty path, a folder, a FIFO or device, a wrong ending, or a folder
            where nothing can be written.
    """
    text = str(path)
    if text.strip() == "":
        raise UserError(f"{what} names no file")
    path = Path(path)
    example = "out" + (suffixes[0] if suffixes else "")
    if path.is_dir() or text.endswith(os.sep):
        raise UserError(
            f"{what} is the file to write, got the folder {text!r}; e.g. {path / example}"
        )
    if os.path.lexists(path):
        mode = os.stat(path).st_mode if path.exists() else 0
        if path.exists() and not stat.S_ISREG(mode):
            raise UserError(f"{what}: {text} is not a regular file (a FIFO, socket or device)")
    if suffixes and path.suffix.lower() not in suffixes:
        raise UserError(f"{what} must end in {' or '.join(suffixes)}, got {text!r}")
    check_output_dir(path.parent, what)
    return path


def check_input_file(path: str | os.PathLike[str], what: str) -> Path:
    """``path`` exists and is a regular file (not a folder, FIFO or device); returns it.

    Raises:
        UserError: it does not exist, or is not a regular file.
    """
    path = Path(path)
    if not os.path.lexists(path) or not path.exists():
        raise UserError(f"{what} {path} does not exist")
    if path.is_dir():
        raise UserError(f"{what} {path} is a folder, not a file")
    if not stat.S_ISREG(os.stat(path).st_mode):
        raise UserError(f"{what} {path} is not a regular file (a FIFO, socket or device)")
    return path


__all__ = [
    "DISK_FULL_ERRNOS",
    "check_input_file",
    "check_output_dir",
    "check_output_file",
    "disk_full",
    "disk_full_message",
]
