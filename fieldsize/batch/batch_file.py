"""--out/batch.json: the batch manifest. Every run of the batch: its name (the run folder under --out), its
input, the input's sha256, its status and error. Rewritten atomically whenever a run ends, so the file is
always complete JSON.

Run status: `complete`, `skipped` (complete before, same input sha256, profile and fieldsize version),
`failed`, `interrupted` (Ctrl-C: the survey stopped, or never started), `refused` (the folder holds a
complete run made otherwise: `--redo` replaces it), `pending` or `running` (the batch is still going)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import fieldsize
from fieldsize.errors import SourceError
from fieldsize.sinks.manifest import utc_now, write_json_atomically

BATCH_FILE = "batch.json"
FORMAT = 1
DONE = ("complete", "skipped")


@dataclass
class RunEntry:
    name: str
    input: str
    folder: str
    status: str = "pending"
    error: str | None = None
    sha256: str | None = None
    frames: int | None = None
    detections: int | None = None
    fruits: int | None = None
    max_frames: int | None = None
    started: str | None = None
    ended: str | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status in DONE


@dataclass
class BatchFile:
    path: Path
    profile: str
    profile_overrides: list[str]
    runner: str  # "local (N jobs)" or "dask tcp://..."
    runs: list[RunEntry] = field(default_factory=list)
    status: str = "running"
    start_time: str = field(default_factory=utc_now)
    end_time: str | None = None

    def save(self) -> None:
        data: dict[str, Any] = {
            "format": FORMAT,
            "status": self.status,
            "start_time": self.start_time,
            "end_time": self.end_time,
            "updated_time": utc_now(),
            "fieldsize": fieldsize.__version__,
            "profile": self.profile,
            "profile_overrides": self.profile_overrides,
            "runner": self.runner,
            "runs": [asdict(run) for run in self.runs],
        }
        write_json_atomically(self.path, data)

    def end(self, status: str) -> None:
        self.status = status
        self.end_time = utc_now()
        self.save()


def read_batch(path: Path) -> dict[str, Any] | None:
    """A batch.json as written, or None when there is none. SourceError when it cannot be read."""
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise SourceError(f"{path}: unreadable batch manifest ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("runs"), list):
        raise SourceError(f"{path}: not a fieldsize batch manifest (no list of runs)")
    return data


def earlier_entries(path: Path) -> dict[str, dict[str, Any]]:
    """The runs of an earlier batch.json, by resolved input path."""
    data = read_batch(path) or {"runs": []}
    entries = {}
    for run in data["runs"]:
        if isinstance(run, dict) and isinstance(run.get("input"), str) and isinstance(run.get("name"), str):
            entries[str(Path(run["input"]).expanduser().resolve())] = run
    return entries
