"""Reading survey runs: DIR/fruits.csv (one row per fruit) and the profile recorded in DIR/manifest.json."""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from fieldsize.errors import SourceError
from fieldsize.sinks.fruits_csv import read_fruits_csv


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


def read_fruits(path: Path, run: str) -> list[FruitRecord]:
    return [
        FruitRecord(run, r.fruit_id, r.class_name, r.sized, r.height_mm, r.width_mm, r.height_ci95_mm,
                    r.width_ci95_mm, r.mass_g)
        for r in read_fruits_csv(path)
    ]


def read_run(path: Path) -> Run:
    if not path.is_dir():
        raise SourceError(f"run folder not found: {path}")
    fruits_csv = path / "fruits.csv"
    if not fruits_csv.is_file():
        raise SourceError(
            f"{path} has no fruits.csv: survey it with a profile that has a tracker (e.g. tracker: {{name: iou-3d}})"
        )
    profile: dict[str, Any] = {}
    manifest = path / "manifest.json"
    if manifest.is_file():
        try:
            profile = json.loads(manifest.read_text(encoding="utf-8")).get("profile") or {}
        except (OSError, json.JSONDecodeError) as exc:
            raise SourceError(f"{manifest}: unreadable manifest ({exc})") from None
    return Run(path, path.name, profile, read_fruits(fruits_csv, path.name))


def read_runs(paths: list[Path]) -> list[Run]:
    if not paths:
        raise SourceError("no run folders given")
    runs = [read_run(Path(p)) for p in paths]
    names = [r.name for r in runs]
    for run in runs:  # runs from different parents with the same folder name stay apart
        if names.count(run.name) > 1:
            run.name = str(run.path)
            run.fruits = [replace(f, run=run.name) for f in run.fruits]
    if not any(r.fruits for r in runs):
        raise SourceError(f"no fruit in {', '.join(str(p) for p in paths)}: nothing to export")
    return runs
