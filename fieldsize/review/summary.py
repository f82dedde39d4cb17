"""`review --summary`: what a run's recording holds, read back through Rerun's reader, beside the same
numbers computed from its CSVs and manifest, so a reader can see that the recording and the tables agree.
A missing or corrupt file is named as such (the run cannot be checked then); a killed run is compared
over the frames its recording holds whole, and said to be killed (fieldsize.review.run_state).

The CSVs round sizes to 0.01 mm, so a mean or SD from them may differ from the recording's by up to
that much and still agree; counts must be equal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fieldsize.review.run_dir import RunFolder
from fieldsize.review.run_state import Problems, RunState, read_detections, read_fruits, read_manifest, run_state
from fieldsize.sinks import read_rrd_summary

MM_TOLERANCE = 0.01  # the CSVs' rounding


@dataclass(frozen=True)
class Line:
    """One number of the summary: from the recording, from the CSVs (None where that side lacks it).
    `compared` is False for a number the two sides cannot be expected to share (a killed run's frame
    count: the manifest was last written a moment before the end)."""

    name: str
    recording: float | None
    csv: float | None
    unit: str = ""
    compared: bool = True

    @property
    def agrees(self) -> bool | None:
        if not self.compared or self.recording is None or self.csv is None:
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
    state: RunState = RunState("unknown", None, None)
    problems: list[str] = field(default_factory=list)  # missing or corrupt files, one line each
    last_frame: int | None = None  # the last frame either the recording or detections.csv holds
    compared_up_to: int | None = None  # a run cut short: the frames compared (those the recording holds whole)
    rows_after: int = 0  # detections.csv rows after compared_up_to
    notes: list[str] = field(default_factory=list)

    @property
    def disagreements(self) -> list[str]:
        return [line.name for line in self.lines if line.agrees is False]

    @property
    def checkable(self) -> bool:
        """False when a file the check needs is missing or corrupt: then "agree" would mean nothing."""
        return not self.problems

    def to_dict(self) -> dict[str, Any]:
        return {
            "run": self.run,
            "recording": self.recording_path,
            "finalized": self.finalized,
            "ended": self.state.ended,
            "status": self.state.status,
            "pid": self.state.pid,
            "last_frame": self.last_frame,
            "compared_up_to_frame": self.compared_up_to,
            "numbers": {
                line.name: {"recording": _json_number(line.recording), "csv": _json_number(line.csv),
                            "unit": line.unit, "agrees": line.agrees}
                for line in self.lines
            },
            "disagreements": self.disagreements,
            "problems": self.problems,
            "notes": self.notes,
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


def _recording_side(rec: dict[str, Any], up_to: int | None) -> _Side:
    boxes, fruits = rec["per_detection"], rec["fruits"]
    keep = [up_to is None or f <= up_to for f in boxes["frame"]]

    def kept(values: list[Any]) -> list[Any]:
        return [v for v, ok in zip(values, keep) if ok]

    return _Side(
        frames=rec["frames"],
        box_height_mm=kept(boxes["height_mm"]),
        box_width_mm=kept(boxes["width_mm"]),
        track_ids=kept(boxes["track_id"]) if len(boxes["track_id"]) == len(boxes["height_mm"]) else None,
        fruit_sized=fruits["sized"] if fruits is not None else None,
        fruit_height_mm=fruits["height_mm"] if fruits is not None else None,
        fruit_width_mm=fruits["width_mm"] if fruits is not None else None,
    )


def _csv_side(rows: list[dict[str, Any]] | None, fruits: list[Any] | None, frames: int | None,
              up_to: int | None) -> _Side:
    if rows is not None and up_to is not None:
        rows = [r for r in rows if r["frame"] <= up_to]
    tracked = rows is not None and all("track_id" in r for r in rows)
    return _Side(
        frames=frames,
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


def _tracks(manifest: dict[str, Any] | None) -> bool:
    """Whether the run's profile has a tracker (so that it should have a fruits.csv)."""
    if manifest is None:
        return False
    plugins = manifest.get("plugins") if isinstance(manifest.get("plugins"), dict) else {}
    profile = manifest.get("profile") if isinstance(manifest.get("profile"), dict) else {}
    return bool(plugins.get("tracker") or profile.get("tracker"))


def summarize(run: RunFolder) -> ReviewSummary:
    """The recording's numbers beside the CSVs'. A run cut short (killed, or still running) is compared
    over the frames the recording holds whole: up to the last frame both its images and its boxes reached
    (a killed writer's last chunks may hold one and not the other), and not its last frame (a survey
    writing one chunk per frame may have been killed in it)."""
    problems = Problems()
    manifest = read_manifest(run.manifest, problems)
    state = run_state(run.path, manifest)
    rows, csv_cut = read_detections(run.detections_csv, problems)
    fruits = None
    if run.fruits_csv.is_file() or _tracks(manifest):
        fruits = read_fruits(run.fruits_csv, problems)
    rec = read_rrd_summary(run.recording)
    finalized = bool(rec["finalized"])
    indices: list[int] = rec["frame_indices"]
    csv_last = max((r["frame"] for r in rows), default=None) if rows is not None else None
    last_frame = max([i for i in (indices[-1] if indices else None, csv_last) if i is not None], default=None)
    up_to = None
    if state.cut_short:
        whole = [i for i in indices if i <= rec["whole_up_to"]]
        up_to = whole[-2] if len(whole) >= 2 else -1
    rows_after = sum(r["frame"] > up_to for r in rows) if rows is not None and up_to is not None else 0
    from_recording = _numbers(_recording_side(rec, up_to))
    from_csvs = _numbers(_csv_side(rows, fruits, state.manifest_frames, up_to))
    lines = [Line(name, value, from_csvs[name][0], unit, compared=not (state.cut_short and name == "frames"))
             for name, (value, unit) in from_recording.items()]
    notes = []
    if rec.get("cut_bytes"):
        notes.append(f"recording.rrd ends in a message cut short ({rec['cut_bytes']} bytes): read up to it")
    if csv_cut:
        notes.append("detections.csv ends in a row cut short: left out")
    rebuilt = manifest.get("fruit_table") if manifest is not None else None
    if isinstance(rebuilt, str):
        notes.append(f"fruits.csv: {rebuilt} (fieldsize fuse)")
    return ReviewSummary(str(run.path), str(run.recording), finalized, lines, state, problems.lines, last_frame,
                         up_to, rows_after, notes)


def _state_line(summary: ReviewSummary) -> str | None:
    state, at = summary.state, summary.last_frame
    frame = f"frame {at}" if at is not None else "its start (no frame written)"
    lag = f" at {state.manifest_frames} frames" if state.manifest_frames is not None else ""
    compared = (f"compared up to frame {summary.compared_up_to}" if summary.compared_up_to is not None
                and summary.compared_up_to >= 0 else "no frame compared")
    after = f" ({summary.rows_after} detection rows after it left out)" if summary.rows_after else ""
    if state.ended == "killed":
        holder = f"its lock names PID {state.pid}, which is gone" if state.pid is not None else "it holds no lock"
        fuse = "" if any(n.startswith("fruits.csv: rebuilt") for n in summary.notes) else (
            f"; `fieldsize fuse {summary.run} --overwrite` rebuilds its fruit table from detections.csv")
        return (f"run: killed at {frame} (the manifest still says running, last written{lag}; {holder}): "
                f"{compared}{after}{fuse}")
    if state.ended == "running":
        return f"run: still running (PID {state.pid}), at {frame}: {compared}{after}"
    if state.status is not None and state.ended != "complete":
        return f"run: {state.status}"
    return None


def format_summary(summary: ReviewSummary) -> str:
    """A plain-text table: number, recording, CSVs, and a mark where they disagree."""

    def cell(value: float | None, unit: str) -> str:
        if value is None:
            return "-"
        if math.isnan(value):
            return "n/a"
        return f"{value:.2f}" if unit == "mm" else f"{value:.0f}"

    def mark(line: Line) -> str:
        if not line.compared:
            return "(not compared)"
        return {True: "", None: "", False: "DISAGREE"}[line.agrees]

    header = ("", "recording", "CSVs", "")
    body = [
        (f"{line.name}{' (mm)' if line.unit else ''}", cell(line.recording, line.unit), cell(line.csv, line.unit),
         mark(line))
        for line in summary.lines
    ]
    widths = [max(len(row[i]) for row in [header, *body]) for i in range(4)]
    cut_short = "" if summary.finalized else " (not finalized: the run was cut short)"
    text = [f"recording: {summary.recording_path}{cut_short}"]
    state = _state_line(summary)
    if state:
        text.append(state)
    text.extend(f"note: {note}" for note in summary.notes)
    for row in [header, *body]:
        text.append(f"{row[0]:<{widths[0]}}  {row[1]:>{widths[1]}}  {row[2]:>{widths[2]}}  {row[3]}".rstrip())
    text.extend(f"problem: {problem}" for problem in summary.problems)
    problems = summary.disagreements
    if problems:
        text.append(f"recording and CSVs disagree on: {', '.join(problems)}")
    elif not summary.checkable:
        text.append("the run cannot be checked: the files above are missing or corrupt")
    elif summary.compared_up_to is not None and summary.compared_up_to < 0:
        text.append("nothing to compare yet: the recording holds no whole frame")
    else:
        text.append("recording and CSVs agree")
    return "\n".join(text)
