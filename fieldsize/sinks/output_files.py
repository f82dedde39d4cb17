"""Opening a run's output files: never through a symbolic link; temporary files under unique names.

A link named detections.csv (or any other output) in the run folder would send the survey's writes to
wherever it points, outside the folder: outputs are opened with O_NOFOLLOW, and a link is refused by
name (`refuse_link`). A file replaced whole (manifest.json, fruits.csv) is written to a temporary file
of its own beside it (`.NAME.<random>.tmp`, created with O_EXCL, so never through a link either),
fsynced and renamed over it. The temporary files being written are listed in PENDING, so that a process
told to exit at once (fieldsize.signals) removes them first.
"""

from __future__ import annotations

import errno
import os
import secrets
from pathlib import Path

from fieldsize.errors import SinkError

O_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
O_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
O_BINARY = getattr(os, "O_BINARY", 0)  # Windows: no newline translation
PENDING: set[Path] = set()  # temporary files being written now


class LinkedOutputError(SinkError):
    """An output's name in the run folder is a symbolic link."""


def link_error(path: Path) -> LinkedOutputError:
    try:
        target = f" (to {os.readlink(path)})"
    except OSError:
        target = ""
    return LinkedOutputError(
        f"{path} is a symbolic link{target}: fieldsize writes its outputs only as plain files in the run folder; "
        "remove the link or choose another --out"
    )


def refuse_link(path: Path) -> None:
    if path.is_symlink():
        raise link_error(path)


def temp_pattern(name: str) -> str:
    """The glob of the temporary files of output `name` (those a killed process left behind)."""
    return f".{name}.*.tmp"


def open_output(path: Path, append: bool = False) -> int:
    """A file descriptor writing `path` from empty (created or truncated), never through a link; with
    `append`, every write goes to the end (so that cutting the file back needs no seek)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | O_NOFOLLOW | O_CLOEXEC | O_BINARY | (os.O_APPEND if append else 0)
    refuse_link(path)
    try:
        return os.open(path, flags, 0o666)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise link_error(path) from None
        raise SinkError(f"cannot write {path}: {exc.strerror or exc}") from None


def write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _new_temp(path: Path) -> tuple[Path, int]:
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | O_NOFOLLOW | O_CLOEXEC | O_BINARY
    while True:
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
        PENDING.add(tmp)  # before it exists: an exit at once in between removes nothing that matters
        try:
            return tmp, os.open(tmp, flags, 0o666)
        except FileExistsError:
            PENDING.discard(tmp)
        except OSError:
            PENDING.discard(tmp)
            raise


def replace_atomically(path: Path, data: bytes) -> None:
    """Replace `path` by `data` whole: a unique temporary file beside it, fsync, rename. SinkError if not."""
    tmp: Path | None = None
    try:
        tmp, fd = _new_temp(path)
        try:
            write_all(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)  # a rename replaces a link itself, never what it points to
    except OSError as exc:
        if tmp is not None:
            try:
                tmp.unlink(missing_ok=True)
            except OSError:
                pass  # the folder itself is unwritable; the error below says so
        raise SinkError(f"cannot write {path}: {exc.strerror or exc}") from None
    finally:
        if tmp is not None:
            PENDING.discard(tmp)


def remove_pending() -> None:
    """Remove the temporary files being written (before an exit at once)."""
    for tmp in list(PENDING):
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
