"""A survey run folder, as `fieldsize review` finds it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from fieldsize.errors import SourceError


@dataclass(frozen=True)
class RunFolder:
    path: Path

    @property
    def recording(self) -> Path:
        return self.path / "recording.rrd"

    @property
    def detections_csv(self) -> Path:
        return self.path / "detections.csv"

    @property
    def fruits_csv(self) -> Path:
        return self.path / "fruits.csv"

    @property
    def manifest(self) -> Path:
        return self.path / "manifest.json"

    @property
    def blueprint(self) -> Path:
        return self.path / "review.rbl"


def open_run(path: str | Path) -> RunFolder:
    """RUN is the survey's --out folder, or its recording.rrd."""
    path = Path(path)
    if path.is_file() and path.suffix == ".rrd":
        path = path.parent
    if not path.is_dir():
        raise SourceError(f"run folder not found: {path}")
    run = RunFolder(path)
    if not run.recording.is_file():
        raise SourceError(f"no recording.rrd in {path} (was the survey run with the recording turned off?)")
    return run
