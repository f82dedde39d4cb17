"""Read a fieldsize recording back through Rerun's own reader, for tests and `review --summary`.

`rr.chunk.RrdReader(path).stream()` -> filter/drop -> `.collect()` (a ChunkStore) -> `.reader(index=...,
contents=...)` (a datafusion DataFrame) -> `.to_arrow_table()`. `index=None` gives the static data.
A run that was interrupted leaves a file without Rerun's footer; it still reads (whole-file scan)
and the summary says `finalized: False`.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import rerun as rr
from datafusion import col, lit

from fieldsize.errors import SourceError
from fieldsize.sinks.rerun_sink import (
    CALIBRATION,
    CAMERA,
    COLOR,
    DEPTH,
    DETECTIONS,
    FUSED_FRUITS,
    HEIGHT_SERIES,
    WIDTH_SERIES,
)

IMAGE_PAYLOADS = ["EncodedImage:blob", "DepthImage:buffer"]
WORLD_FIELDS = ("world_x_mm", "world_y_mm", "world_z_mm")  # empty lists in a survey without a mount
PER_BOX = ("height_mm", "width_mm", "depth_mm", "confidence", "flags", "track_id", *WORLD_FIELDS)
FRUIT_FIELDS = (
    "fruit_id", "class_name", "sightings", "sized", "height_mm", "width_mm", "flags", "row_x_mm", "row_y_mm", "row_z_mm",
    *WORLD_FIELDS,
)


@dataclass(frozen=True)
class RecordedFrame:
    index: int
    color: np.ndarray | None  # (H, W, 3) uint8 RGB, decoded from the JPEG
    depth: np.ndarray | None  # (H, W) uint16 raw units
    depth_meter: float | None  # raw units per metre
    boxes_xyxy: np.ndarray  # (N, 4)
    labels: list[str]


def _column(name: str, component: str) -> str:
    return f"/{name}:{component}"


def _reader(path: Path) -> rr.chunk.RrdReader:
    if not path.is_file():
        raise SourceError(f"recording not found: {path}")
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="RRD file has no footer")
            return rr.chunk.RrdReader(path)
    except (RuntimeError, ValueError, OSError) as exc:
        raise _fail(path, exc) from None


def _fail(path: Path, exc: BaseException) -> SourceError:
    return SourceError(f"cannot read recording {path}: {str(exc).splitlines()[0]}")


def _is_finalized(reader: rr.chunk.RrdReader) -> bool:
    try:
        reader.store()
    except RuntimeError:  # "Legacy RRD without footer": the writer never closed the file
        return False
    return True


def _rows(store: rr.chunk.ChunkStore, index: str | None, contents: list[str]) -> list[dict[str, Any]]:
    try:
        return store.reader(index=index, contents=contents).to_arrow_table().to_pylist()
    except ValueError:  # the index does not exist: no frame was ever logged
        return []


def _camera(static: dict[str, Any]) -> dict[str, Any] | None:
    matrix = static.get(_column(CAMERA, "Pinhole:image_from_camera"))
    resolution = static.get(_column(CAMERA, "Pinhole:resolution"))
    if not matrix or not resolution:
        return None
    k = np.asarray(matrix[0], dtype=np.float64).reshape(3, 3).T  # Rerun stores the 3x3 column-major
    width, height = resolution[0]
    return {
        "width": int(width),
        "height": int(height),
        "fx": float(k[0, 0]),
        "fy": float(k[1, 1]),
        "cx": float(k[0, 2]),
        "cy": float(k[1, 2]),
    }


def read_rrd_summary(path: str | Path) -> dict[str, Any]:
    """What a recording holds, without decoding images.

    frames: distinct `frame` indices with a colour image; detections_per_frame aligned with
    frame_indices (box counts); camera from the static Pinhole; calibration the static JSON;
    mean_height_mm / mean_width_mm per frame index (frames with a size only); per_detection: every
    box's logged height_mm, width_mm, depth_mm, confidence, flags, track_id in frame order (track_id is
    missing from recordings made before it was logged); fruits: the static fused fruit table as
    {field: list} (FRUIT_FIELDS), or None when the survey logged none (no tracker, or interrupted).
    """
    path = Path(path)
    reader = _reader(path)
    try:
        store = reader.stream().drop(components=IMAGE_PAYLOADS).collect()
        recordings = reader.recordings()
        finalized = _is_finalized(reader)
    except (RuntimeError, ValueError) as exc:
        raise _fail(path, exc) from None
    static_rows = _rows(store, None, [f"/{CAMERA}", f"/{CALIBRATION}", f"/{FUSED_FRUITS}"])
    static = static_rows[0] if static_rows else {}
    calibration_text = static.get(_column(CALIBRATION, "TextDocument:text"))
    rows = _rows(store, "frame", [f"/{COLOR}", f"/{DETECTIONS}", f"/{HEIGHT_SERIES}", f"/{WIDTH_SERIES}"])

    frame_indices: list[int] = []
    boxes_per_frame: list[int] = []
    per_detection: dict[str, list[Any]] = {name: [] for name in PER_BOX}
    means: dict[str, dict[int, float]] = {"height_mm": {}, "width_mm": {}}
    for row in rows:
        index = int(row["frame"])
        if row.get(_column(COLOR, "EncodedImage:media_type")) is not None:
            frame_indices.append(index)
            boxes_per_frame.append(len(row.get(_column(DETECTIONS, "Boxes2D:half_sizes")) or []))
        for name in PER_BOX:
            per_detection[name].extend(row.get(_column(DETECTIONS, name)) or [])
        for key, entity in (("height_mm", HEIGHT_SERIES), ("width_mm", WIDTH_SERIES)):
            value = row.get(_column(entity, "Scalars:scalars"))
            if value:
                means[key][index] = float(value[0])
    return {
        "path": str(path),
        "application_id": recordings[0].application_id if recordings else None,
        "recording_id": recordings[0].recording_id if recordings else None,
        "finalized": finalized,
        "frames": len(frame_indices),
        "frame_indices": frame_indices,
        "detections_per_frame": boxes_per_frame,
        "detections": int(sum(boxes_per_frame)),
        "camera": _camera(static),
        "calibration": json.loads(calibration_text[0]) if calibration_text else None,
        "mean_height_mm": means["height_mm"],
        "mean_width_mm": means["width_mm"],
        "per_detection": per_detection,
        "fruits": _fruits(static),
    }


def _fruits(static: dict[str, Any]) -> dict[str, list[Any]] | None:
    if static.get(_column(FUSED_FRUITS, "fruit_id")) is None:
        return {name: [] for name in FRUIT_FIELDS} if static.get(_column(FUSED_FRUITS, "fruit_count")) else None
    return {name: list(static.get(_column(FUSED_FRUITS, name)) or []) for name in FRUIT_FIELDS}


def read_frame(path: str | Path, index: int) -> RecordedFrame:
    """One frame's colour, raw depth and boxes, decoded. Only the chunks holding that frame are kept."""
    path = Path(path)
    try:
        stream = _reader(path).stream().filter(content=[f"/{COLOR}", f"/{DEPTH}", f"/{DETECTIONS}"], is_static=False)
        chunks = [chunk for chunk in stream if _holds_frame(chunk, index)]
        frames = rr.chunk.ChunkStore.from_chunks(chunks).reader(index="frame") if chunks else None
        table = frames.filter(col("frame") == lit(int(index))).to_arrow_table() if frames is not None else None
    except (RuntimeError, ValueError) as exc:
        raise _fail(path, exc) from None
    if table is None or table.num_rows == 0:
        raise SourceError(f"{path}: no frame {index} in the recording")
    payloads = [_column(COLOR, "EncodedImage:blob"), _column(DEPTH, "DepthImage:buffer")]
    row = table.drop_columns([name for name in payloads if name in table.column_names]).to_pylist()[0]
    return RecordedFrame(
        index=int(index),
        color=_decode_color(_payload(table, _column(COLOR, "EncodedImage:blob"))),
        depth=_decode_depth(_payload(table, _column(DEPTH, "DepthImage:buffer")), row.get(_column(DEPTH, "DepthImage:format"))),
        depth_meter=(row.get(_column(DEPTH, "DepthImage:meter")) or [None])[0],
        boxes_xyxy=_boxes_xyxy(row),
        labels=list(row.get(_column(DETECTIONS, "Boxes2D:labels")) or []),
    )


def _holds_frame(chunk: rr.chunk.Chunk, index: int) -> bool:
    batch = chunk.to_record_batch()
    return "frame" in batch.schema.names and bool(pc.any(pc.equal(batch.column("frame"), index)).as_py())


def _payload(table: pa.Table, name: str) -> np.ndarray | None:
    """The bytes of the first row's blob/buffer (a list<list<uint8>> cell) without going through Python lists."""
    if name not in table.column_names:
        return None
    cell = table.column(name).combine_chunks()[0]
    if not cell.is_valid or len(cell) == 0:
        return None
    return cell.values[0].values.to_numpy(zero_copy_only=False)


def _decode_color(data: np.ndarray | None) -> np.ndarray | None:
    if data is None:
        return None
    return cv2.cvtColor(cv2.imdecode(data, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def _decode_depth(data: np.ndarray | None, fmt: list[dict[str, Any]] | None) -> np.ndarray | None:
    if data is None or not fmt:
        return None
    f = fmt[0]
    if f["channel_datatype"] != rr.ChannelDatatype.U16.value:
        raise SourceError(f"depth image has channel datatype {f['channel_datatype']}, expected U16")
    return data.view(np.uint16).reshape(int(f["height"]), int(f["width"])).copy()


def _boxes_xyxy(row: dict[str, Any]) -> np.ndarray:
    centers = np.asarray(row.get(_column(DETECTIONS, "Boxes2D:centers")) or np.zeros((0, 2)), dtype=np.float64)
    half = np.asarray(row.get(_column(DETECTIONS, "Boxes2D:half_sizes")) or np.zeros((0, 2)), dtype=np.float64)
    return np.concatenate([centers - half, centers + half], axis=1).reshape(-1, 4)
