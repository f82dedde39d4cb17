"""Reading survey runs: DIR/fruits.csv (one row per fruit) and the profile and status recorded in
DIR/manifest.json.

A run without fruits.csv (a single photo, or a profile without a tracker) is read from DIR/detections.csv:
each detection that passes the fruit table's trust rules (not `not_fruit`, not a `reference` object; see
fieldsize.fusion.is_fruit) is one fruit, sized when none of its flags bars sizing (fusion's NOT_FOR_SIZE)
and it has a height and width; its interval is unknown (0), so it is in one size class only. Without
tracking a fruit seen in several frames is counted once per frame: the run's `source` says `detections`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from fieldsize.errors import ConfigError, SourceError
from fieldsize.export.checks import read_complete_rows, unsize_impossible
from fieldsize.sinks.fruits_csv import read_fruits_csv
from fieldsize.types import Flag

FRUITS = "fruits"  # a run's fruit come from fruits.csv (tracked and fused)
DETECTIONS = "detections"  # ... or from detections.csv, one fruit per trusted detection
COMPLETE = "complete"  # the manifest's status of a survey that finished
NOT_A_FRUIT = Flag.NOT_FRUIT | Flag.REFERENCE  # a detection the fruit table would not count (fusion.is_fruit)


@dataclass(frozen=True)
class FruitRecord:
    run: str
    fruit_id: int
    class_name: str
    sized: bool
    height_mm: float  # NaN when not sized
    width_mm: float
    height_ci95_mm: float
    width_ci95_mm: float
    mass_g: float


@dataclass
class Run:
    path: Path
    name: str
    profile: dict[str, Any]  # as recorded in the manifest; {} without one
    fruits: list[FruitRecord]
    source: str = FRUITS  # FRUITS or DETECTIONS (no fruits.csv: one fruit per trusted detection)
    status: str | None = None  # the manifest's status (complete, interrupted, running, failed: ...); None without
    frames: int = 0  # frames with a detection, for a DETECTIONS run
    problems: list[str] = field(default_factory=list)  # what was left out of its files, one line each

    @property
    def finished(self) -> bool:
        """False when the manifest says the survey did not finish (interrupted, failed, or still running)."""
        return self.status is None or self.status == COMPLETE

    def note(self) -> str | None:
        """One line on how this run's fruit were counted, when not from fruits.csv."""
        if self.source != DETECTIONS:
            return None
        repeat = (f"; without tracking a fruit seen in several of its {self.frames} frames is counted in each"
                  if self.frames > 1 else "")
        return (f"{self.path} has no fruits.csv: each trusted detection in its detections.csv is counted as one "
                f"fruit, sized ones by their single measurement (no interval){repeat}")


def read_fruits(path: Path, run: str, problems: list[str] | None = None) -> list[FruitRecord]:
    """The fruit of a fruits.csv; a cut last row and impossible sizes are left out with a line in `problems`."""
    problems = [] if problems is None else problems
    rows = read_complete_rows(path, read_fruits_csv, problems)
    fruits = [
        FruitRecord(run, r.fruit_id, r.class_name, r.sized, r.height_mm, r.width_mm, r.height_ci95_mm,
                    r.width_ci95_mm, r.mass_g)
        for r in rows
    ]
    return unsize_impossible(fruits, path, problems)


def _flags(text: str, path: Path) -> int:
    bits = 0
    for name in filter(None, (text or "").split("|")):
        try:
            bits |= Flag[name.upper()]
        except KeyError:
            raise SourceError(f"{path}: unknown flag '{name}'") from None
    return int(bits)


def read_detections(path: Path, run: str, problems: list[str] | None = None) -> tuple[list[FruitRecord], int]:
    """One fruit per trusted detection of a detections.csv, and the number of frames with a detection; a cut
    last row and impossible sizes are left out with a line in `problems`."""
    from fieldsize.fusion import NOT_FOR_SIZE  # the fruit table's rule: these flags never size a fruit
    from fieldsize.sinks.csv_sink import read_detections_csv

    problems = [] if problems is None else problems
    fruits, frames = [], set()
    for k, row in enumerate(read_complete_rows(path, read_detections_csv, problems)):
        frames.add(row["frame"])
        flags = _flags(row.get("flags", ""), path)
        if flags & NOT_A_FRUIT:
            continue
        h, w, m = row["height_mm"], row["width_mm"], row["mass_g"]
        sized = not flags & NOT_FOR_SIZE and math.isfinite(h) and math.isfinite(w)
        nan = math.nan
        fruits.append(FruitRecord(run, k, row["class_name"], sized, h if sized else nan, w if sized else nan,
                                  0.0, 0.0, m if sized else nan))
    return unsize_impossible(fruits, path, problems), len(frames)


def read_run(path: Path) -> Run:
    if not path.is_dir():
        raise SourceError(f"run folder not found: {path}")
    fruits_csv, detections_csv = path / "fruits.csv", path / "detections.csv"
    if not fruits_csv.is_file() and not detections_csv.is_file():
        raise SourceError(f"{path} has neither fruits.csv nor detections.csv: give a run folder that `fieldsize survey` wrote")
    manifest_data: dict[str, Any] = {}
    manifest = path / "manifest.json"
    if manifest.is_file():
        try:
            manifest_data = json.loads(manifest.read_text(encoding="utf-8"))
        except OSError as exc:
            raise SourceError(f"cannot read {manifest}: {exc.strerror or type(exc).__name__}") from None
        except UnicodeDecodeError:
            raise SourceError(f"{manifest}: unreadable manifest (not UTF-8 text)") from None
        except json.JSONDecodeError as exc:
            raise SourceError(f"{manifest}: unreadable manifest (not JSON: {exc.msg} at line {exc.lineno})") from None
        except RecursionError:
            raise SourceError(f"{manifest}: unreadable manifest (nested too deep)") from None
        if not isinstance(manifest_data, dict):
            raise SourceError(f"{manifest}: unreadable manifest (not a JSON object)")
    profile = manifest_data.get("profile") or {}
    if not isinstance(profile, dict):
        raise SourceError(f"{manifest}: unreadable manifest ('profile' is not a mapping)")
    status = manifest_data.get("status")
    status = " ".join(str(status).split()) if status is not None else None
    problems: list[str] = []
    if fruits_csv.is_file():
        return Run(path, path.name, profile, read_fruits(fruits_csv, path.name, problems), FRUITS, status,
                   problems=problems)
    fruits, frames = read_detections(detections_csv, path.name, problems)
    return Run(path, path.name, profile, fruits, DETECTIONS, status, frames, problems)


def read_runs(paths: list[Path]) -> list[Run]:
    if not paths:
        raise SourceError("no run folders given")
    seen: dict[Path, Path] = {}
    for p in map(Path, paths):
        key = p.resolve()
        if key in seen:
            again = f"{p}" if str(p) == str(seen[key]) else f"{seen[key]} and {p}"
            raise ConfigError(f"run folder given twice ({again}): each run is counted once, give it once")
        seen[key] = p
    runs = [read_run(Path(p)) for p in paths]
    names = [r.name for r in runs]
    for run in runs:  # runs from different parents with the same folder name stay apart
        if names.count(run.name) > 1:
            run.name = str(run.path)
            run.fruits = [replace(f, run=run.name) for f in run.fruits]
    if not any(r.fruits for r in runs):
        raise SourceError(f"no fruit in {', '.join(str(p) for p in paths)}: nothing to export")
    return runs
