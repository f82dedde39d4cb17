"""A reference sample for an export: fruit measured another way (calipers and scales, or a synthetic
row's ground truth), graded on the same scheme so each size class shows the reference count beside the
measured one.

A CSV with one row per fruit: `height_mm` and/or `width_mm` (and `mass_g` for the mass axis);
`class_name` when the runs hold more than one fruit class; rows sharing a `fruit_id` are one fruit (a
synth truth CSV lists each fruit once per frame).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from fieldsize.errors import ConfigError, SourceError
from fieldsize.export.checks import read_complete_rows, unsize_impossible
from fieldsize.export.runs import FruitRecord

SIZE_COLUMNS = ("height_mm", "width_mm", "mass_g")


class ReferenceSample(list):  # list[FruitRecord]
    """The reference fruit, and a line for each thing left out of the file (`problems`)."""

    def __init__(self, fruits: list[FruitRecord], problems: list[str]) -> None:
        super().__init__(fruits)
        self.problems = problems


def _number(row: dict[str, str | None], key: str, where: str) -> float:
    cell = (row.get(key) or "").strip()
    if not cell:
        return math.nan
    try:
        return float(cell)
    except ValueError:
        raise SourceError(f"{where}: {key} is not a number") from None  # the cell is not echoed: any file may be given


def _rows(path: Path) -> tuple[list[str], list[dict[str, str | None]]]:
    """(the columns, the rows) of the CSV at `path`; SourceError naming the problem, never the file's text."""
    if path.is_dir():
        raise SourceError(f"--reference {path} is a folder, not a CSV file")
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            columns = list(reader.fieldnames or [])
            if not any(c in columns for c in SIZE_COLUMNS):
                raise SourceError(f"--reference {path}: not a reference CSV (no {', '.join(SIZE_COLUMNS)} column)")
            return columns, list(reader)
    except OSError as exc:
        raise SourceError(f"cannot read --reference {path}: {exc.strerror or type(exc).__name__}") from None
    except UnicodeDecodeError:
        raise SourceError(f"--reference {path}: not a CSV text file (not UTF-8)") from None
    except csv.Error as exc:
        raise SourceError(f"--reference {path}: not a readable CSV ({exc})") from None  # csv's messages quote no text


def read_reference(path: Path, class_names: list[str]) -> ReferenceSample:
    """The reference fruit of `path`, each of one of the runs' `class_names`. A last row cut short, and sizes
    no fruit can have, are left out with a line in the sample's `problems`."""
    problems: list[str] = []
    columns, rows = read_complete_rows(path, _rows, problems)
    if "class_name" not in columns and len(class_names) > 1:
        raise ConfigError(
            f"--reference {path}: the runs hold {', '.join(class_names)}; give each reference fruit a class_name"
        )
    fruits, seen = [], set()
    for k, row in enumerate(rows):
        if None in row:
            raise SourceError(f"--reference {path} line {k + 2}: more cells than columns")
        key = row.get("fruit_id") or f"row {k}"
        if key in seen:
            continue
        seen.add(key)
        name = row.get("class_name") or class_names[0]
        h, w, m = (_number(row, c, f"--reference {path} line {k + 2}") for c in SIZE_COLUMNS)
        fruits.append(FruitRecord("reference", k, name, True, h, w, 0.0, 0.0, m))
    fruits = unsize_impossible(fruits, path, problems)
    if not fruits:
        raise SourceError(f"--reference {path}: no fruit in it")
    return ReferenceSample(fruits, problems)
