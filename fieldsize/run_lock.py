"""One survey per output folder: DIR/.fieldsize.lock, held while a survey writes into DIR.

Two surveys writing into one folder corrupt each other's files and both report success. The lock file
holds its holder's PID, host and start time, and whether it is a survey or a batch (JSON); it is held
with flock (released by the kernel when its holder dies, however it dies), and a second survey (or
batch: fieldsize.batch.runner) into a locked folder is refused with one line naming the holder. A lock
file left behind by a process that is gone is taken over with a warning. The lock file is removed when
the survey ends.

Where flock is missing (Windows) or does nothing (some network file systems), the PID stands in for it:
a lock whose holder on this host is still running is respected.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from fieldsize.errors import SinkError
from fieldsize.sinks.manifest import utc_now
from fieldsize.sinks.output_files import O_CLOEXEC, O_NOFOLLOW, link_error, write_all

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None  # type: ignore[assignment]

LOCK_NAME = ".fieldsize.lock"


class FolderInUseError(SinkError):
    """Another survey is writing into the output folder."""


@dataclass(frozen=True)
class Holder:
    pid: int
    host: str
    started: str  # UTC, ISO 8601
    process_start: str | None = None  # the kernel's start time of the PID (Linux), against PID reuse
    what: str = "survey"  # or "batch": who holds the folder

    def describe(self) -> str:
        return f"PID {self.pid} on {self.host}, started {self.started}"

    def running(self) -> bool:
        """Whether the holder may still be running (always, for one on another host: it cannot be told)."""
        if self.host != socket.gethostname():
            return True
        if self.pid == os.getpid():
            return False  # this process: a lock of an earlier survey of its own, which ended without removing it
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            pass  # another user's process
        except OSError:
            return True
        now = process_start(self.pid)
        if now == "zombie":
            return False
        return self.process_start is None or now is None or now == self.process_start


def process_start(pid: int) -> str | None:
    """The start time of process `pid` in clock ticks since boot ("zombie" for one that has ended); None
    where /proc cannot tell."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (OSError, ValueError):
        return None
    fields = stat[stat.rfind(")") + 2:].split()  # after "pid (command name)"
    if len(fields) < 20:
        return None
    return "zombie" if fields[0] in ("Z", "X") else fields[19]


def _read_holder(fd: int, wait_s: float = 0.0) -> Holder | None:
    """The lock's record; with `wait_s`, an empty one (its holder is writing it) is read again a while."""
    deadline = time.monotonic() + wait_s
    while (holder := _read_record(fd)) is None and time.monotonic() < deadline:
        time.sleep(0.02)
    return holder


def _read_record(fd: int) -> Holder | None:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        data = json.loads(os.read(fd, 1 << 16).decode("utf-8"))
        return Holder(int(data["pid"]), str(data["host"]), str(data["started"]), data.get("process_start"),
                      str(data.get("what") or "survey"))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None  # empty (being written, or its writer was killed at once) or not a lock of ours


def _in_use(out_dir: Path, holder: Holder | None, what: str = "survey") -> FolderInUseError:
    """The refusal, naming the holder (a survey or a batch, as its lock file says)."""
    who = holder.describe() if holder else "its lock file is being written"
    what = holder.what if holder else what
    return FolderInUseError(
        f"{out_dir} is in use by another {what} ({who}): wait for it to end or choose another --out "
        f"(if no such {what} is running, remove {out_dir / LOCK_NAME})"
    )


def _open(path: Path) -> int:
    try:
        return os.open(path, os.O_RDWR | os.O_CREAT | O_NOFOLLOW | O_CLOEXEC, 0o644)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise link_error(path) from None
        raise SinkError(f"cannot write {path}: {exc.strerror or exc}") from None


def _same_file(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(path, follow_symlinks=False)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


class RunLock:
    """The lock of one output folder, held from `acquire` until `release`; `what` holds it (a survey, or a
    batch in the folder of a batch's runs: fieldsize.batch.runner)."""

    def __init__(self, out_dir: Path, what: str = "survey") -> None:
        self.out_dir = out_dir
        self.path = out_dir / LOCK_NAME
        self.what = what
        self._fd: int | None = None

    def acquire(self, warn: Callable[[str], None]) -> None:
        """Take the lock, or raise FolderInUseError naming its holder; `warn` is told of a lock taken over."""
        for _ in range(100):
            fd = _open(self.path)
            try:
                if fcntl is not None:
                    try:
                        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    except BlockingIOError:
                        raise _in_use(self.out_dir, _read_holder(fd, wait_s=1.0), self.what) from None
                    except OSError:
                        pass  # a file system without flock: the PID below decides
                if not _same_file(fd, self.path):
                    os.close(fd)  # its holder removed it between our open and flock: try the new one
                    continue
                previous = _read_holder(fd)
                if previous is not None and previous.running():
                    raise _in_use(self.out_dir, previous, self.what)
                self._write_record(fd)
            except BaseException:
                os.close(fd)
                raise
            self._fd = fd
            if previous is not None and previous.pid != os.getpid():
                warn(f"took over the lock of {self.out_dir}, left by a {previous.what} that is no longer running "
                     f"({previous.describe()})")
            return
        raise _in_use(self.out_dir, None, self.what)

    def _write_record(self, fd: int) -> None:
        record = {"pid": os.getpid(), "host": socket.gethostname(), "started": utc_now(),
                  "process_start": process_start(os.getpid()), "what": self.what}
        try:
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            write_all(fd, (json.dumps(record) + "\n").encode("utf-8"))
            os.fsync(fd)
        except OSError as exc:
            raise SinkError(f"cannot write {self.path}: {exc.strerror or exc}") from None

    def release(self) -> None:
        """Remove the lock file (while still holding it, so nobody takes the file being removed)."""
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            if _same_file(fd, self.path):
                self.path.unlink()
        except OSError:
            pass  # a lock file left behind is taken over by the next survey, with a warning
        finally:
            os.close(fd)


def check_free(out_dir: Path) -> None:
    """Refuse, before anything is done, a folder another survey holds (its lock is taken later: `hold`)."""
    path = out_dir / LOCK_NAME
    if path.is_symlink():
        raise link_error(path)
    try:
        fd = os.open(path, os.O_RDONLY | O_NOFOLLOW | O_CLOEXEC)
    except OSError:
        return  # no lock (or no folder yet)
    try:
        holder = _read_holder(fd)
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                raise _in_use(out_dir, holder or _read_holder(fd, wait_s=1.0)) from None
            except OSError:
                pass
        if holder is not None and holder.running():
            raise _in_use(out_dir, holder)
    finally:
        os.close(fd)


@contextlib.contextmanager
def hold(out_dir: Path, warn: Callable[[str], None], what: str = "survey") -> Iterator[RunLock]:
    """Hold the lock of `out_dir` (which exists) for the block."""
    lock = RunLock(out_dir, what)
    lock.acquire(warn)
    try:
        yield lock
    finally:
        lock.release()
