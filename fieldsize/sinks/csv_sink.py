"""DIR/detections.csv: one row per detection per frame, flushed after every frame.

A failed write truncates the file back to the end of the last complete frame, so whatever stopped the
run (a full disk, Ctrl-C, a crash in a later frame) the file is a valid CSV of every finished frame.
The file is never opened through a symbolic link (fieldsize.sinks.output_files).
Non-finite numbers are written as empty cells.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np

from fieldsize.errors import SinkError, SourceError
from fieldsize.sinks.output_files import open_output, write_all
from fieldsize.types import Flag, FrameResult

if TYPE_CHECKING:
    from fieldsize.survey_end import SurveyEnd

# column -> decimals (None: written as is)
COLUMNS: dict[str, int | None] = {
    "frame": None,
    "timestamp_s": 6,
    "class_name": None,
    "confidence": 3,
    "x1": 1,
    "y1": 1,
    "x2": 1,
    "y2": 1,
    "x_mm": 2,
    "y_mm": 2,
    "z_mm": 2,
    "height_mm": 2,
    "width_mm": 2,
    "mass_g": 1,
    "depth_mm": 2,
    "depth_valid_fraction": 3,
    "flags": None,
    "track_id": None,  # empty without a tracker; -1 for a detection no track took
    "outline_visible": 3,  # share of an occluded fruit's outline seen (samplers that measure it), for `fuse`
}
# Columns of older files, which still read: before outline_visible, and before tracking too.
OLDER_COLUMNS = (
    [c for c in COLUMNS if c != "outline_visible"],
    [c for c in COLUMNS if c not in ("outline_visible", "track_id")],
)
# Added after COLUMNS when the survey's calibration has a mount (the world stage: fieldsize.world).
WORLD_COLUMNS: dict[str, int | None] = {"world_x_mm": 2, "world_y_mm": 2, "world_z_mm": 2}
TEXT_COLUMNS = ("class_name", "flags")


def _number(value: float, decimals: int) -> str:
    value = float(value)
    return f"{value:.{decimals}f}" if math.isfinite(value) else ""


def frame_rows(result: FrameResult, world_columns: bool = False) -> list[list[str]]:
    """The CSV rows of one frame, in COLUMNS order, already formatted; with `world_columns` the
    WORLD_COLUMNS follow (empty where the measurements have no world position)."""
    frame, det, samples, meas = result.frame, result.detections, result.samples, result.measurements
    flags = result.flags
    columns = {**COLUMNS, **WORLD_COLUMNS} if world_columns else COLUMNS
    world = meas.world_mm if meas.world_mm is not None else np.full((len(result), 3), math.nan)
    visible = samples.outline_visible if samples.outline_visible is not None else np.full(len(result), math.nan)
    rows = []
    for i in range(len(result)):
        values: dict[str, Any] = {
            "frame": str(frame.index),
            "timestamp_s": frame.timestamp_s,
            "class_name": str(det.class_name[i]),
            "confidence": det.confidence[i],
            "x1": det.xyxy[i, 0],
            "y1": det.xyxy[i, 1],
            "x2": det.xyxy[i, 2],
            "y2": det.xyxy[i, 3],
            "x_mm": meas.center_mm[i, 0],
            "y_mm": meas.center_mm[i, 1],
            "z_mm": meas.center_mm[i, 2],
            "height_mm": meas.height_mm[i],
            "width_mm": meas.width_mm[i],
            "mass_g": meas.mass_g[i] if meas.mass_g is not None else math.nan,
            "depth_mm": samples.depth_mm[i],
            "depth_valid_fraction": samples.valid_fraction[i],
            "flags": Flag.describe(int(flags[i])),
            "track_id": "" if det.track_id is None else str(int(det.track_id[i])),
            "outline_visible": visible[i],
            "world_x_mm": world[i, 0],
            "world_y_mm": world[i, 1],
            "world_z_mm": world[i, 2],
        }
        rows.append(
            [values[name] if decimals is None else _number(values[name], decimals) for name, decimals in columns.items()]
        )
    return rows


def _csv_text(rows: list[list[str]]) -> str:
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerows(rows)
    return buffer.getvalue()


class CsvSink:
    """Writes detections.csv as frames arrive. Opens (and writes the header) on construction.

    Each frame's rows go out in one write straight to the file (no buffer in the process), so an interrupt
    never leaves part of a frame, and a killed process leaves every frame written. The file is opened
    without following a symbolic link. `undo_last_write` cuts the last frame off again (another sink could
    not take it). `world_columns`: the survey has a world stage, so the world position columns are written.
    """

    def __init__(self, path: str | Path, world_columns: bool = False) -> None:
        self.path = Path(path)
        self.world_columns = world_columns
        self.rows_written = 0
        self._good_size = 0  # the file's size at the end of the last complete frame
        self._last_frame = (0, 0)  # (size before, rows) of the last frame written
        self._fd: int | None = open_output(self.path, append=True)
        self._append(_csv_text([list(COLUMNS) + (list(WORLD_COLUMNS) if world_columns else [])]))

    def write(self, result: FrameResult) -> None:
        if self._fd is None:
            raise SinkError(f"cannot write {self.path}: the CSV sink is closed")
        rows = frame_rows(result, self.world_columns)
        self._last_frame = (self._good_size, len(rows))
        if rows:
            self._append(_csv_text(rows))
            self.rows_written += len(rows)

    def undo_last_write(self) -> None:
        """Cut the file back to before the last frame written (a write failure cut it back already)."""
        size, rows = self._last_frame
        self._last_frame = (self._good_size, 0)
        if self._fd is None or size == self._good_size:
            return
        try:
            os.ftruncate(self._fd, size)
        except OSError as exc:
            self._abandon()
            raise SinkError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        self._good_size = size
        self.rows_written -= rows

    def _append(self, text: str) -> None:
        """Write; on failure cut the file back to the last complete frame and raise SinkError."""
        assert self._fd is not None
        data = text.encode("utf-8")
        try:
            write_all(self._fd, data)
        except OSError as exc:
            self._abandon()
            raise SinkError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        self._good_size += len(data)

    def _abandon(self) -> None:
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            os.ftruncate(fd, self._good_size)
        except OSError:
            pass  # nothing more can be done for a file that cannot be written at all
        try:
            os.close(fd)
        except OSError:
            pass

    def finish(self, end: SurveyEnd) -> None:
        self.close()

    def close(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            try:
                os.close(fd)
            except OSError as exc:
                raise SinkError(f"cannot write {self.path}: {exc.strerror or exc}") from None

    def __enter__(self) -> CsvSink:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def read_detections_csv(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a detections.csv: `frame` and `track_id` int (-1 if empty), text columns str, every other
    column float (NaN if empty).

    The world columns are read when the file has them; a file from before outline_visible, or from before
    tracking (no track_id either), reads too.
    """
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            names = reader.fieldnames or []
            base = [c for c in names if c not in WORLD_COLUMNS]
            world = [c for c in names if c in WORLD_COLUMNS]
            older = OLDER_COLUMNS[-1]
            if base not in (list(COLUMNS), *OLDER_COLUMNS) or world not in ([], list(WORLD_COLUMNS)) or names[: len(base)] != base:
                missing = [c for c in older if c not in names]
                what = f"it lacks columns {', '.join(missing)}" if missing and len(missing) < len(older) else "its header is not that of one"
                raise SourceError(f"{path}: not a fieldsize detections CSV ({what})")
            rows = []
            for line, raw in enumerate(reader, start=2):
                try:
                    row: dict[str, Any] = {}
                    for name in names:
                        cell = raw[name]
                        if name in TEXT_COLUMNS:
                            row[name] = cell
                        elif name == "frame":
                            row[name] = int(cell)
                        elif name == "track_id":
                            row[name] = int(cell) if cell != "" else -1
                        else:
                            row[name] = float(cell) if cell != "" else math.nan
                except (TypeError, ValueError):
                    raise SourceError(f"{path}: malformed row at line {line}") from None
                rows.append(row)
            return rows
    except OSError as exc:
        raise SourceError(f"cannot read {path}: {exc.strerror or exc}") from None
