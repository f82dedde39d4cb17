"""A CSV of boxes: a header with `image, x, y, w, h` (pixels, x and y the top-left corner) and optionally
`class_name` and `confidence`; other columns are ignored. A row with only `image` filled marks an image
labelled with nothing on it.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

from fieldsize_builtin.detectors._labels.model import (
    ImageLabels,
    Label,
    confidence,
    image_stem,
    malformed,
    number,
    read_text,
)

REQUIRED = ("image", "x", "y", "w", "h")
BOX = ("x", "y", "w", "h")


def read_csv(path: Path) -> dict[str, ImageLabels]:
    """Every image's labels, by file stem."""
    reader = csv.reader(io.StringIO(read_text(path, encoding="utf-8-sig")))  # -sig: Excel's byte-order mark
    try:
        header = [name.strip().lower() for name in next(reader, [])]
        missing = [name for name in REQUIRED if name not in header]
        if missing:
            raise malformed(f"{path} line 1", f"no column {', '.join(missing)}: the header needs "
                            f"{', '.join(REQUIRED)} (and optionally class_name, confidence)")
        column = {name: header.index(name) for name in (*REQUIRED, "class_name", "confidence") if name in header}
        labels: dict[str, list[Label]] = {}
        images: dict[str, str] = {}
        for row in reader:
            if not any(cell.strip() for cell in row):
                continue
            where = f"{path} line {reader.line_num}"
            if len(row) < len(header):
                raise malformed(where, f"{len(row)} values for {len(header)} columns")
            cell = {name: row[i].strip() for name, i in column.items()}
            image = cell["image"]
            if not image:
                raise malformed(where, "no image")
            stem = image_stem(image)
            if images.setdefault(stem, image) != image:
                raise malformed(where, f"{image!r} and {images[stem]!r} have the same stem: labels match frames by stem")
            rows = labels.setdefault(stem, [])
            if not any(cell[name] for name in BOX):
                continue
            if not all(cell[name] for name in BOX):
                raise malformed(where, "give all of x, y, w, h (or none, for an image with nothing on it)")
            x, y, w, h = (number(cell[name], where, name) for name in BOX)
            rows.append(Label(
                where,
                (x, y, x + w, y + h),
                class_name=cell.get("class_name") or None,
                confidence=confidence(cell["confidence"], where) if cell.get("confidence") else 1.0,
            ))
    except csv.Error as exc:
        raise malformed(f"{path} line {reader.line_num}", f"not a valid CSV ({exc})") from None
    return {stem: ImageLabels(path, tuple(rows)) for stem, rows in labels.items()}
