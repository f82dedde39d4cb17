"""Ground truth from the scene geometry (never from the depth image): one row per frame and fruit in view.

Coordinates: the fruit centre in the COLOUR camera frame (mm; x right, y down, z forward); height and width
are the fruit's true diameters. The box is the projected silhouette of the whole fruit in colour pixels
(pixel centres at integer coordinates, the pinhole model's convention), clipped to the pixel centres of
the image, [0, W-1] x [0, H-1]. `visible_fraction` = silhouette pixels where the fruit is the nearest
surface / all its silhouette pixels, counting those beyond the image edge as not visible. `skin_px` and
`blush_px` count the visible pixels of its skin colour and of its blush colour (where the blush makes up
over half the colour; sepals are neither): what colour the camera can see of it, whatever the light.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from fieldsize.errors import SourceError
from fieldsize.synth.objects import Fruit
from fieldsize.synth.raycast import View
from fieldsize.synth.rig import rays_beyond
from fieldsize.synth.shading import fruit_skin

COLUMNS: tuple[str, ...] = (
    "frame", "fruit_id", "class_name", "ripeness", "x_mm", "y_mm", "z_mm", "height_mm", "width_mm",
    "x1", "y1", "x2", "y2", "visible_fraction", "skin_px", "blush_px",
)
OPTIONAL = ("skin_px", "blush_px")  # absent from truth files written before them: read as -1
DTYPE = np.dtype([
    ("frame", np.int64), ("fruit_id", np.int64), ("class_name", "U32"), ("ripeness", "U16"),
    ("x_mm", np.float64), ("y_mm", np.float64), ("z_mm", np.float64), ("height_mm", np.float64),
    ("width_mm", np.float64), ("x1", np.float64), ("y1", np.float64), ("x2", np.float64), ("y2", np.float64),
    ("visible_fraction", np.float64), ("skin_px", np.int64), ("blush_px", np.int64),
])
_FORMATS = {"x_mm": "{:.3f}", "y_mm": "{:.3f}", "z_mm": "{:.3f}", "height_mm": "{:.3f}", "width_mm": "{:.3f}",
            "x1": "{:.3f}", "y1": "{:.3f}", "x2": "{:.3f}", "y2": "{:.3f}", "visible_fraction": "{:.4f}"}


def truth_rows(frame: int, view: View) -> list[dict[str, object]]:
    """The truth rows of one frame from the colour camera's view."""
    intr = view.intrinsics
    w, h = intr.width, intr.height
    rows = []
    for index, obj in view.objects.items():
        if not isinstance(obj, Fruit):
            continue
        box = obj.image_box(intr)
        if box is None:
            continue
        x1, y1, x2, y2 = box
        if x2 < 0 or y2 < 0 or x1 > w - 1 or y1 > h - 1:
            continue
        cols = range(int(np.ceil(x1)), int(np.floor(x2)) + 1)
        lines = range(int(np.ceil(y1)), int(np.floor(y2)) + 1)
        whole = 0
        if cols and lines:  # every silhouette pixel, also those beyond the image edge
            whole = int(np.count_nonzero(np.isfinite(obj.intersect(*rays_beyond(intr, lines, cols)))))
        roi = view.rois.get(index)
        seen = int(np.count_nonzero(view.ids[roi] == index)) if roi is not None else 0
        skin_px = blush_px = 0
        hits = view.hits(index)
        if hits is not None:
            mix, _, sepals = fruit_skin(obj, hits[2])
            blush_px = int(np.count_nonzero((mix > 0.5) & ~sepals))
            skin_px = int(np.count_nonzero((mix <= 0.5) & ~sepals))
        rows.append({
            "frame": frame,
            "fruit_id": obj.fruit_id,
            "class_name": obj.class_name,
            "ripeness": obj.ripeness,
            "x_mm": obj.center[0],
            "y_mm": obj.center[1],
            "z_mm": obj.center[2],
            "height_mm": obj.height_mm,
            "width_mm": obj.width_mm,
            "x1": float(np.clip(x1, 0, w - 1)),
            "y1": float(np.clip(y1, 0, h - 1)),
            "x2": float(np.clip(x2, 0, w - 1)),
            "y2": float(np.clip(y2, 0, h - 1)),
            "visible_fraction": seen / whole if whole else 0.0,
            "skin_px": skin_px,
            "blush_px": blush_px,
        })
    return rows


class TruthWriter:
    """Streams rows to the truth CSV with fixed number formats (the same seed gives the same bytes)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file = open(path, "w", newline="", encoding="utf-8")
        self._writer = csv.writer(self._file, lineterminator="\n")
        self._writer.writerow(COLUMNS)
        self.fruit_ids: set[int] = set()

    def write(self, rows: list[dict[str, object]]) -> None:
        for row in rows:
            self.fruit_ids.add(int(row["fruit_id"]))  # type: ignore[call-overload]
            self._writer.writerow([_FORMATS[c].format(row[c]) if c in _FORMATS else row[c] for c in COLUMNS])

    def close(self) -> None:
        self._file.close()


def load_truth(path: str | Path) -> np.ndarray:
    """A truth CSV as a numpy structured array with the fields of `COLUMNS` (zero rows for a scene without fruit)."""
    try:
        f = open(path, newline="", encoding="utf-8")
    except OSError as exc:
        raise SourceError(f"{path}: cannot read the truth file ({exc.strerror})") from None
    with f:
        reader = csv.DictReader(f)
        missing = [c for c in COLUMNS if c not in (reader.fieldnames or []) and c not in OPTIONAL]
        if missing:
            raise SourceError(f"{path}: not a synth truth file, it lacks columns {', '.join(missing)}")
        records = [tuple(row.get(c, "-1") for c in COLUMNS) for row in reader]
    return np.array(records, dtype=DTYPE) if records else np.zeros(0, dtype=DTYPE)
