"""`review --summary`: what a run's recording holds, read back through Rerun's reader, beside the same
numbers computed from its CSVs and manifest, so a reader can see that the recording and the tables agree.

The CSVs round sizes to 0.01 mm, so a mean or SD from them may differ from the recording's by up to
that much and still agree; counts must be equal.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fieldsize.errors import SourceError
from fieldsize.review.run_dir import RunFolder
from fieldsize.sinks import read_detections_csv, read_rrd_summary
from fieldsize.sinks.fruits_csv import read_fruits_csv

MM_TOLERANCE = 0.01  # the CSVs' rounding


@dataclass(frozen=True)
class Line:
    """One number of the summary: from the recording, from the CSVs (None where that side lacks it)."""

    name: str
    recording: float | None
    csv: float | None
    unit: str = ""

    @property
    def agrees(self) -> bool | None:
        if self.recording is None or self.csv is None:
            return None
        if math.isnan(self.recording) and math.isnan(self.csv):
            return True
        tolerance = MM_TOLERANCE if self.unit == "mm" else 0.0
        return abs(self.recording - self.csv) <= tolerance


@dataclass(frozen=True)
class ReviewSummary:
    run: str
    recording_path: str
    finalized: bool
    lines: list[Line]

    @property
    def disagreements(self) -> list[str]:
        return [line.name for line in self.lines if line.agrees is False]

    def to_dict(self) -> dict[str, Any]:
        return {
            "run": self.run,
            "recording": self.recording_path,
            "finalized": self.finalized,
            "numbers": {
                line.name: {"recording": _json_number(line.recording), "csv": _json_number(line.csv),
                            "unit": line.unit, "agrees": line.agrees}
                for line in self.lines
            },
            "disagreements": self.disagreements,
        }


def _json_number(value: float | None) -> float | None:
    return None if value is None or math.isnan(value) else value


def _mean_sd(values: list[float] | np.ndarray) -> tuple[float, float]:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    mean = float(v.mean()) if v.size else math.nan
    sd = float(v.std(ddof=1)) if v.size > 1 else math.nan
    return mean, sd


@dataclass(frozen=True)
class _Side:
    """The raw numbers one side (recording or CSVs) holds; None for what it lacks."""

    frames: int | None
    box_height_mm: list[float] | None  # one per detection
    box_width_mm: list[float] | None
    track_ids: list[int] | None  # one per detection, -1 for none
    fruit_sized: list[bool] | None  # one per fused fruit
    fruit_height_mm: list[float] | None
    fruit_width_mm: list[float] | None


def _recording_side(run: RunFolder) -> tuple[_Side, bool]:
    rec = read_rrd_summary(run.recording)
    boxes, fruits = rec["per_detection"], rec["fruits"]
    side = _Side(
        frames=rec["frames"],
        box_height_mm=boxes["height_mm"],
        box_width_mm=boxes["width_mm"],
        track_ids=boxes["track_id"] if len(boxes["track_id"]) == len(boxes["height_mm"]) else None,
        fruit_sized=fruits["sized"] if fruits is not None else None,
        fruit_height_mm=fruits["height_mm"] if fruits is not None else None,
        fruit_width_mm=fruits["width_mm"] if fruits is not None else None,
    )
    return side, bool(rec["finalized"])


def _csv_side(run: RunFolder) -> _Side:
    rows = read_detections_csv(run.detections_csv) if run.detections_csv.is_file() else None
    fruits = read_fruits_csv(run.fruits_csv) if run.fruits_csv.is_file() else None
    tracked = rows is not None and all("track_id" in r for r in rows)
    return _Side(
        frames=_manifest_frames(run.manifest),
        box_height_mm=[r["height_mm"] for r in rows] if rows is not None else None,
        box_width_mm=[r["width_mm"] for r in rows] if rows is not None else None,
        track_ids=[r["track_id"] for r in rows] if rows is not None and tracked else None,
        fruit_sized=[r.sized for r in fruits] if fruits is not None else None,
        fruit_height_mm=[r.height_mm for r in fruits] if fruits is not None else None,
        fruit_width_mm=[r.width_mm for r in fruits] if fruits is not None else None,
    )


def _numbers(side: _Side) -> dict[str, tuple[float | None, str]]:
    """name -> (value, unit) for every Line, in display order."""

    def count(values: list[Any] | None) -> float | None:
        return None if values is None else float(len(values))

    def sized(h: list[float] | None, w: list[float] | None) -> float | None:
        if h is None or w is None:
            return None
        return float(np.sum(np.isfinite(np.asarray(h, float)) & np.isfinite(np.asarray(w, float))))

    def of_sized_fruit(values: list[float] | None) -> list[float] | None:
        if values is None or side.fruit_sized is None:
            return None
        return [v for v, ok in zip(values, side.fruit_sized) if ok]

    numbers: dict[str, tuple[float | None, str]] = {
        "frames": (None if side.frames is None else float(side.frames), ""),
        "detections": (count(side.box_height_mm), ""),
        "detections sized": (sized(side.box_height_mm, side.box_width_mm), ""),
        "track ids": (None if side.track_ids is None else float(len({t for t in side.track_ids if t >= 0})), ""),
        "fruit": (count(side.fruit_sized), ""),
        "fruit sized": (None if side.fruit_sized is None else float(sum(side.fruit_sized)), ""),
    }
    for prefix, height, width in (
        ("detection", side.box_height_mm, side.box_width_mm),
        ("fruit", of_sized_fruit(side.fruit_height_mm), of_sized_fruit(side.fruit_width_mm)),
    ):
        for name, values in (("height", height), ("width", width)):
            mean, sd = _mean_sd(values) if values is not None else (None, None)
            numbers[f"{prefix} {name} mean"] = (mean, "mm")
            numbers[f"{prefix} {name} SD"] = (sd, "mm")
    return numbers


def _manifest_frames(path: Path) -> int | None:
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    frames = (manifest.get("stats") or {}).get("frames", manifest.get("frames"))
    return int(frames) if frames is not None else None


def summarize(run: RunFolder) -> ReviewSummary:
    recording, finalized = _recording_side(run)
    from_recording, from_csvs = _numbers(recording), _numbers(_csv_side(run))
    lines = [Line(name, value, from_csvs[name][0], unit) for name, (value, unit) in from_recording.items()]
    return ReviewSummary(str(run.path), str(run.recording), finalized, lines)


def format_summary(summary: ReviewSummary) -> str:
    """A plain-text table: number, recording, CSVs, and a mark where they disagree."""

    def cell(value: float | None, unit: str) -> str:
        if value is None:
            return "-"
        if math.isnan(value):
            return "n/a"
        return f"{value:.2f}" if unit == "mm" else f"{value:.0f}"

    header = ("", "recording", "CSVs", "")
    body = [
        (f"{line.name}{' (mm)' if line.unit else ''}", cell(line.recording, line.unit), cell(line.csv, line.unit),
         {True: "", None: "", False: "DISAGREE"}[line.agrees])
        for line in summary.lines
    ]
    widths = [max(len(row[i]) for row in [header, *body]) for i in range(4)]
    cut_short = "" if summary.finalized else " (not finalized: the run was cut short)"
    text = [f"recording: {summary.recording_path}{cut_short}"]
    for row in [header, *body]:
        text.append(f"{row[0]:<{widths[0]}}  {row[1]:>{widths[1]}}  {row[2]:>{widths[2]}}  {row[3]}".rstrip())
    problems = summary.disagreements
    text.append(f"recording and CSVs disagree on: {', '.join(problems)}" if problems else "recording and CSVs agree")
    return "\n".join(text)
