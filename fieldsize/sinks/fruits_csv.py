"""DIR/fruits.csv: one row per fruit (a fused track), rewritten atomically during and at the end of a
survey; and its reader, for export, review and the benchmarks.

The file is replaced whenever the fruit stage hands over a new fruit table (every `rewrite_every` frames
or so, and at least every second or so while the table is quick to make) and when the survey ends (a
temporary file of its own, fsync, os.replace: fieldsize.sinks.output_files), so an interrupt, even
kill -9, leaves a complete CSV of the fruit found until the last table.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from fieldsize.errors import SourceError
from fieldsize.fruit_table import Fruit, FruitTable
from fieldsize.sinks.output_files import refuse_link, replace_atomically

if TYPE_CHECKING:
    from fieldsize.survey_end import SurveyEnd
    from fieldsize.types import FrameResult

COLUMNS = (
    "fruit_id", "class_name", "sightings", "sized", "first_frame", "last_frame", "x_mm", "y_mm", "z_mm",
    "height_mm", "width_mm", "height_ci95_mm", "width_ci95_mm", "mass_g", "flags",
    "track_ids", "row_x_mm", "row_y_mm", "row_z_mm",
)
WORLD_COLUMNS = ("world_x_mm", "world_y_mm", "world_z_mm")  # when the survey has a mount
REQUIRED = ("fruit_id", "class_name", "sized", "height_mm", "width_mm", "height_ci95_mm", "width_ci95_mm", "mass_g")


def _number(value: float, decimals: int) -> str:
    return f"{value:.{decimals}f}" if math.isfinite(value) else ""


def fruit_row(f: Fruit, world_columns: bool = False) -> list[str]:
    world = [_number(v, 2) for v in f.world_center_mm or (math.nan,) * 3] if world_columns else []
    return [
        str(f.fruit_id), f.class_name, str(f.sightings), "1" if f.sized else "0", str(f.first_frame),
        str(f.last_frame), *(_number(v, 2) for v in f.center_mm), _number(f.height_mm, 2), _number(f.width_mm, 2),
        _number(f.height_ci95_mm, 2), _number(f.width_ci95_mm, 2), _number(f.mass_g, 1), "|".join(f.flags),
        "|".join(map(str, f.track_ids)), *(_number(v, 2) for v in f.row_center_mm), *world,
    ]


def write_fruits_csv(path: Path, fruits: tuple[Fruit, ...] | list[Fruit], world_columns: bool = False) -> None:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(COLUMNS + (WORLD_COLUMNS if world_columns else ()))
    writer.writerows(fruit_row(f, world_columns) for f in fruits)
    replace_atomically(path, buffer.getvalue().encode("utf-8"))


class FruitsSink:
    """Writes each fruit table the fruit stage hands over, and the final one at the survey's end.

    The file starts as an empty table, so a survey stopped before its first table still has one.
    """

    def __init__(self, path: str | Path, world_columns: bool = False) -> None:
        self.path = Path(path)
        self.world_columns = world_columns
        self.table: FruitTable | None = None  # the last table written
        refuse_link(self.path)
        write_fruits_csv(self.path, [], world_columns)

    def write(self, result: FrameResult) -> None:
        if result.fruits is not None:
            self._write(result.fruits)

    def undo_last_write(self) -> None:
        """Nothing to give back: a fruit table holds the tracks up to its frame, and the final table (made
        from every frame the fruit stage saw) is written over it at the survey's end."""

    def finish(self, end: SurveyEnd) -> None:
        if end.fruits is not None:
            self._write(end.fruits)

    def _write(self, table: FruitTable) -> None:
        write_fruits_csv(self.path, table.fruits, self.world_columns)
        self.table = table

    def __enter__(self) -> FruitsSink:
        return self

    def __exit__(self, *exc: object) -> None:
        pass  # every write is already complete on disk


@dataclass(frozen=True)
class FruitRow:
    """One row of a fruits.csv as read back: numbers as float (NaN where empty), ids as int."""

    fruit_id: int
    class_name: str
    sized: bool
    height_mm: float
    width_mm: float
    height_ci95_mm: float
    width_ci95_mm: float
    mass_g: float
    sightings: int = 0
    first_frame: int = -1
    last_frame: int = -1
    center_mm: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    flags: tuple[str, ...] = ()
    track_ids: tuple[int, ...] = ()  # the fragments joined into the fruit (fruit_id first); () in older files
    row_center_mm: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    world_center_mm: tuple[float, float, float] | None = None


def _float(cell: str | None) -> float:
    return float(cell) if cell is not None and cell.strip() else math.nan


def _int(cell: str | None, default: int) -> int:
    return int(cell) if cell is not None and cell.strip() else default


def _parse_row(r: dict[str, str]) -> FruitRow:
    def xyz(prefix: str) -> tuple[float, float, float]:
        return (_float(r.get(f"{prefix}x_mm")), _float(r.get(f"{prefix}y_mm")), _float(r.get(f"{prefix}z_mm")))

    return FruitRow(
        fruit_id=int(r["fruit_id"]), class_name=r["class_name"], sized=r["sized"] == "1",
        height_mm=_float(r["height_mm"]), width_mm=_float(r["width_mm"]),
        height_ci95_mm=_float(r["height_ci95_mm"]), width_ci95_mm=_float(r["width_ci95_mm"]), mass_g=_float(r["mass_g"]),
        sightings=_int(r.get("sightings"), 0), first_frame=_int(r.get("first_frame"), -1),
        last_frame=_int(r.get("last_frame"), -1), center_mm=xyz(""),
        flags=tuple(f for f in (r.get("flags") or "").split("|") if f),
        track_ids=tuple(int(i) for i in (r.get("track_ids") or "").split("|") if i.strip()),
        row_center_mm=xyz("row_"), world_center_mm=xyz("world_") if "world_x_mm" in r else None,
    )


def read_fruits_csv(path: str | Path) -> list[FruitRow]:
    """The rows of a fruits.csv written by any fieldsize version that wrote one; SourceError when the file
    is unreadable or not a fruits CSV."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            missing = [c for c in REQUIRED if c not in (reader.fieldnames or [])]
            if missing:
                raise SourceError(f"{path}: not a fieldsize fruits CSV (lacks {', '.join(missing)})")
            return [_parse_row(r) for r in reader]
    except (ValueError, KeyError, TypeError, csv.Error) as exc:
        raise SourceError(f"{path}: unreadable fruits CSV ({exc})") from None
    except OSError as exc:
        raise SourceError(f"cannot read {path}: {exc.strerror or exc}") from None
