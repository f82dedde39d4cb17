"""DIR/fruits.csv: one row per fruit (a fused track), rewritten atomically during and at the end of a survey.

The file is replaced every `rewrite_every` frames (further apart on a long survey, so that rewriting
costs at most a tenth of its time) and when the survey ends (a temporary file, fsync, os.replace), so an
interrupt leaves a complete CSV of the fruit found until the last rewrite.
"""

from __future__ import annotations

import csv
import io
import math
import os
import time
from pathlib import Path
from typing import Any

from fieldsize.errors import SinkError
from fieldsize.fusion import Fruit, FusionOptions, fuse_all
from fieldsize.types import FrameResult

COLUMNS = (
    "fruit_id", "class_name", "sightings", "sized", "first_frame", "last_frame", "x_mm", "y_mm", "z_mm",
    "height_mm", "width_mm", "height_ci95_mm", "width_ci95_mm", "mass_g", "flags",
    "track_ids", "row_x_mm", "row_y_mm", "row_z_mm",
)


MAX_REWRITE_SHARE = 0.1


def _number(value: float, decimals: int) -> str:
    return f"{value:.{decimals}f}" if math.isfinite(value) else ""


def fruit_row(f: Fruit) -> list[str]:
    return [
        str(f.fruit_id), f.class_name, str(f.sightings), "1" if f.sized else "0", str(f.first_frame),
        str(f.last_frame), *(_number(v, 2) for v in f.center_mm), _number(f.height_mm, 2), _number(f.width_mm, 2),
        _number(f.height_ci95_mm, 2), _number(f.width_ci95_mm, 2), _number(f.mass_g, 1), "|".join(f.flags),
        "|".join(map(str, f.track_ids)), *(_number(v, 2) for v in f.row_center_mm),
    ]


def write_fruits_csv(path: Path, fruits: list[Fruit]) -> None:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(COLUMNS)
    writer.writerows(fruit_row(f) for f in fruits)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w", newline="", encoding="utf-8") as file:
            file.write(buffer.getvalue())
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise SinkError(f"cannot write {path}: {exc.strerror or exc}") from None


class FruitsSink:
    """Fuses the tracker's tracks into fruits.csv; `finish` ends the tracks and gives the final fruit."""

    def __init__(self, path: str | Path, tracker: Any, options: FusionOptions) -> None:
        self.path = Path(path)
        self.tracker = tracker
        self.options = options
        self.frames = 0
        self.fruits: list[Fruit] | None = None
        self._next_rewrite = options.rewrite_every
        self._last_rewrite = (0, time.perf_counter())  # frame count and time when the last rewrite ended
        write_fruits_csv(self.path, [])

    def write(self, result: FrameResult) -> None:
        self.frames += 1
        if self.frames < self._next_rewrite:
            return
        started = time.perf_counter()
        write_fruits_csv(self.path, fuse_all(self.tracker.tracks(), self.options))
        took = time.perf_counter() - started
        # A rewrite re-fuses every track so far; on a long survey it grows, so it is spaced out to cost at
        # most MAX_REWRITE_SHARE of the survey's time.
        frames, since = self._last_rewrite
        frames_per_second = (self.frames - frames) / max(started - since, 1e-9)
        spacing = max(self.options.rewrite_every, int(took / MAX_REWRITE_SHARE * frames_per_second))
        self._next_rewrite, self._last_rewrite = self.frames + spacing, (self.frames, time.perf_counter())

    def finish(self) -> list[Fruit]:
        if self.fruits is None:
            self.fruits = fuse_all(self.tracker.finish(), self.options)
            write_fruits_csv(self.path, self.fruits)
        return self.fruits

    def close(self) -> None:
        self.finish()

    def __enter__(self) -> FruitsSink:
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.close()
        except SinkError:
            if exc[0] is None:
                raise
