"""What state a run folder is in, as `review` and `fuse` need to know it: how the survey ended (or that it
was killed, or is still running), and which of its files are missing or corrupt.

A survey writes `"status": "running"` into manifest.json when it starts and its end status when it ends,
however it ends, except when it is killed outright (kill -9, power loss): then the manifest still says
running. While it runs it holds DIR/.fieldsize.lock, naming its PID; so a manifest that says running
whose lock names no living process (or that has no lock) is a killed run.

Each problem is one line naming the file and what is wrong with it, never the file's content.
"""

from __future__ import annotations

import csv
import json
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fieldsize.errors import SourceError

LOCK_NAME = ".fieldsize.lock"


@dataclass(frozen=True)
class RunState:
    """How a run ended: `ended` is complete, interrupted, failed, killed, running or unknown (no readable
    manifest); `status` the manifest's own words; `pid` the survey holding the run while it runs."""

    ended: str
    status: str | None
    manifest_frames: int | None
    pid: int | None = None

    @property
    def cut_short(self) -> bool:
        """The outputs were not closed by the survey: they may end out of step with each other."""
        return self.ended in ("killed", "running")


@dataclass
class Problems:
    """Missing or corrupt files of a run, one line each."""

    lines: list[str] = field(default_factory=list)

    def add(self, line: str) -> None:
        self.lines.append(line)

    def __bool__(self) -> bool:
        return bool(self.lines)


def read_manifest(path: Path, problems: Problems) -> dict[str, Any] | None:
    """The manifest as a dict; None (and a problem) when it is missing or not a fieldsize manifest."""
    if not path.is_file():
        problems.add(f"{path.name} is missing: how the run ended and its frame count are unknown")
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        problems.add(f"{path.name} is corrupt: not UTF-8 text")
        return None
    except ValueError as exc:
        where = f" at line {exc.lineno}" if isinstance(exc, json.JSONDecodeError) else ""
        problems.add(f"{path.name} is corrupt: not valid JSON{where}")
        return None
    except (OSError, RecursionError) as exc:
        problems.add(f"{path.name} cannot be read: {getattr(exc, 'strerror', None) or type(exc).__name__}")
        return None
    if not isinstance(data, dict) or not isinstance(data.get("status"), str):
        problems.add(f"{path.name} is corrupt: not a fieldsize manifest (no status)")
        return None
    return data


def manifest_frames(manifest: dict[str, Any] | None) -> int | None:
    if manifest is None:
        return None
    stats = manifest.get("stats") if isinstance(manifest.get("stats"), dict) else {}
    frames = stats.get("frames", manifest.get("frames"))
    return int(frames) if isinstance(frames, (int, float)) and not isinstance(frames, bool) else None


def lock_pid(run_dir: Path) -> int | None:
    """The PID the run's lock file names (plain text or JSON with a `pid`); None without a lock."""
    try:
        text = (run_dir / LOCK_NAME).read_text(encoding="utf-8", errors="replace")
    except OSError:
        return None
    try:
        data = json.loads(text)
        if isinstance(data, dict) and isinstance(data.get("pid"), int):
            return int(data["pid"])
        if isinstance(data, int):
            return data
    except ValueError:
        pass
    found = re.search(r"\b(\d+)\b", text)
    return int(found.group(1)) if found else None


def pid_alive(pid: int) -> bool:
    """True while process `pid` runs (a zombie, killed and not yet reaped, does not)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rsplit(")", 1)[-1].split()[0] != "Z"


def held(run_dir: Path, pid: int | None) -> bool:
    """Whether a survey holds the run's lock now (fieldsize.run_lock: flock, else its PID still running)."""
    try:
        from fieldsize.run_lock import FolderInUseError, check_free
    except ImportError:  # a fieldsize without run locks: the PID alone tells
        return pid is not None and pid_alive(pid)
    try:
        check_free(run_dir)
    except FolderInUseError:
        return True
    except OSError:
        return pid is not None and pid_alive(pid)
    return False


def run_state(run_dir: Path, manifest: dict[str, Any] | None) -> RunState:
    if manifest is None:
        return RunState("unknown", None, None)
    status = " ".join(str(manifest["status"]).split())
    frames = manifest_frames(manifest)
    if status == "running":
        pid = lock_pid(run_dir)
        if held(run_dir, pid):
            return RunState("running", status, frames, pid)
        return RunState("killed", status, frames, pid)
    ended = status.split(":", 1)[0].split()[0] if status else "unknown"
    return RunState(ended if ended in ("complete", "interrupted", "failed") else "unknown", status, frames)


def read_detections(path: Path, problems: Problems) -> tuple[list[dict[str, Any]] | None, bool]:
    """detections.csv's rows, and whether a last row cut short (a killed survey) was left out; None (and
    a problem) when the file is missing or corrupt."""
    from fieldsize.sinks import read_detections_csv

    return _read_csv(path, problems, read_detections_csv, "detections")


def read_fruits(path: Path, problems: Problems) -> list[Any] | None:
    from fieldsize.sinks.fruits_csv import read_fruits_csv

    rows, _ = _read_csv(path, problems, read_fruits_csv, "fruits")
    return rows


def _read_csv(path: Path, problems: Problems, reader: Any, kind: str) -> tuple[Any, bool]:
    if not path.is_file():
        problems.add(f"{path.name} is missing")
        return None, False
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            if size:
                f.seek(size - 1)
            cut = size > 0 and f.read(1) != b"\n"
        if not cut:
            return reader(path), False
        # the last row was cut short: read the complete rows before it (the file itself is left as it is)
        with open(path, "rb") as f:
            complete = f.read().rsplit(b"\n", 1)[0] + b"\n"
        with tempfile.TemporaryDirectory(prefix="fieldsize-review-") as tmp:
            copy = Path(tmp) / path.name
            copy.write_bytes(complete)
            return reader(copy), True
    except SourceError as exc:
        problems.add(f"{path.name} is corrupt: {_reason(str(exc), kind)}")
    except UnicodeDecodeError:
        problems.add(f"{path.name} is corrupt: not UTF-8 text")
    except (csv.Error, ValueError) as exc:
        problems.add(f"{path.name} is corrupt: {'it holds NUL bytes' if 'NUL' in str(exc) else 'not a valid CSV'}")
    except OSError as exc:
        problems.add(f"{path.name} cannot be read: {exc.strerror or exc}")
    return None, False


def _reason(message: str, kind: str) -> str:
    """What a reader's error says is wrong, without the file content it may quote."""
    line = re.search(r"line (\d+)", message)
    if line:
        return f"malformed row at line {line.group(1)}"
    if "not a fieldsize" in message:
        return f"not a fieldsize {kind} CSV (its header)"
    return f"unreadable {kind} CSV"
