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
from fieldsize.export.runs import FruitRecord

SIZE_COLUMNS = ("height_mm", "width_mm", "mass_g")


def _number(row: dict[str, str], key: str) -> float:
    cell = (row.get(key) or "").strip()
    return float(cell) if cell else math.nan


def read_reference(path: Path, class_names: list[str]) -> list[FruitRecord]:
    """The reference fruit of `path`, each of one of the runs' `class_names`."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            columns = reader.fieldnames or []
            if not any(c in columns for c in SIZE_COLUMNS):
                raise SourceError(f"--reference {path}: no {', '.join(SIZE_COLUMNS)} column")
            rows = list(reader)
    except OSError as exc:
        raise SourceError(f"cannot read --reference {path}: {exc.strerror}") from None
    if "class_name" not in columns and len(class_names) > 1:
        raise ConfigError(
            f"--reference {path}: the runs hold {', '.join(class_names)}; give each reference fruit a class_name"
        )
    fruits, seen = [], set()
    try:
        for k, row in enumerate(rows):
            key = row.get("fruit_id") or f"row {k}"
            if key in seen:
                continue
            seen.add(key)
            name = row.get("class_name") or class_names[0]
            h, w, m = (_number(row, c) for c in SIZE_COLUMNS)
            fruits.append(FruitRecord("reference", k, name, True, h, w, 0.0, 0.0, m))
    except ValueError as exc:
        raise SourceError(f"--reference {path}: not a number ({exc})") from None
    if not fruits:
        raise SourceError(f"--reference {path}: no fruit in it")
    return fruits
