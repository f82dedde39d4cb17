"""Read a fieldsize recording back through Rerun's own reader, for tests and `review --summary`.

`rr.chunk.RrdReader(path).stream()` -> filter/drop -> `.collect()` (a ChunkStore) -> `.reader(index=...,
contents=...)` (a datafusion DataFrame) -> `.to_arrow_table()`. `index=None` gives the static data.
A run that was interrupted leaves a file without Rerun's footer; it still reads (whole-file scan)
and the summary says `finalized: False`. A run that was killed (kill -9, power loss) may also end in a
message cut short, which Rerun's reader refuses whole: then the complete messages before it are read
(`complete_messages`), and the summary says how many bytes were left out (`cut_bytes`).
"""

from __future__ import annotations

import contextlib
import json
import os
import struct
import tempfile
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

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

T = TypeVar("T")
IMAGE_PAYLOADS = ["EncodedImage:blob", "DepthImage:buffer", "EncodedDepthImage:blob"]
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


# Rerun 0.41's file framing: a 12-byte stream header (b"RRF2", version, options), then messages, each a
# little-endian u64 kind and u64 payload length followed by the payload.
STREAM_HEADER = 12
MESSAGE_HEADER = struct.Struct("<QQ")


def complete_length(path: Path) -> int | None:
    """Bytes of `path` up to the end of its last complete message; None when the file does not start
    as an RRD stream (nothing to salvage by cutting it)."""
    with open(path, "rb") as f:
        if f.read(4) != b"RRF2":
            return None
        size = os.fstat(f.fileno()).st_size
        offset = STREAM_HEADER
        while offset + MESSAGE_HEADER.size <= size:
            f.seek(offset)
            _, length = MESSAGE_HEADER.unpack(f.read(MESSAGE_HEADER.size))
            end = offset + MESSAGE_HEADER.size + length
            if end > size:
                break
            offset = end
        return offset


@contextlib.contextmanager
def complete_messages(path: Path) -> Iterator[tuple[Path, int] | None]:
    """A temporary copy of the complete messages of a recording whose last message was cut short, and the
    bytes left out (the recording itself is never changed); None when there is nothing to salvage."""
    keep = complete_length(path)
    size = path.stat().st_size
    if keep is None or keep >= size or keep <= STREAM_HEADER:
        yield None
        return
    with tempfile.TemporaryDirectory(prefix="fieldsize-rrd-") as tmp:
        copy = Path(tmp) / path.name
        with open(path, "rb") as src, open(copy, "wb") as dst:
            left = keep
            while left > 0 and (chunk := src.read(min(left, 1 << 20))):
                dst.write(chunk)
                left -= len(chunk)
        yield copy, size - keep


def salvaged(read: Callable[[Path], T], path: Path) -> tuple[T, int]:
    """`read(path)` and 0; when Rerun refuses the file because its last message was cut (a killed writer),
    `read` of its complete messages instead, and the bytes left out. The first error stands when that
    does not read either."""
    try:
        return read(path), 0
    except SourceError as first:
        error = first
    try:
        with complete_messages(path) as salvage:
            if salvage is not None:
                return read(salvage[0]), salvage[1]
    except (OSError, SourceError):
        pass
    raise error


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

    frames: distinct `frame` indices with a colour image or boxes; detections_per_frame aligned with
    frame_indices (box counts); camera from the static Pinhole; calibration the static JSON;
    mean_height_mm / mean_width_mm per frame index (frames with a size only); per_detection: every
    box's logged height_mm, width_mm, depth_mm, confidence, flags, track_id in frame order (track_id is
    missing from recordings made before it was logged) and its `frame`; fruits: the static fused fruit
    table as {field: list} (FRUIT_FIELDS), or None when the survey logged none (no tracker, or
    interrupted); cut_bytes: bytes of a last message cut short that were left out (a killed survey).
    """
    path = Path(path)
    if not path.is_file():
        raise SourceError(f"recording not found: {path}")
    summary, cut = salvaged(_read_summary, path)
    return {**summary, "path": str(path), "cut_bytes": cut}


def _read_summary(path: Path) -> dict[str, Any]:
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
    per_detection: dict[str, list[Any]] = {name: [] for name in (*PER_BOX, "frame")}
    means: dict[str, dict[int, float]] = {"height_mm": {}, "width_mm": {}}
    last_color = last_boxes = -1
    for row in rows:
        index = int(row["frame"])
        color = row.get(_column(COLOR, "EncodedImage:media_type")) is not None
        boxes = row.get(_column(DETECTIONS, "Boxes2D:half_sizes"))
        if color or boxes is not None:  # boxes are logged on every frame, images perhaps not
            frame_indices.append(index)
            boxes_per_frame.append(len(boxes or []))
        last_color = index if color else last_color
        last_boxes = index if boxes is not None else last_boxes
        for name in PER_BOX:
            per_detection[name].extend(row.get(_column(DETECTIONS, name)) or [])
        per_detection["frame"].extend([index] * len(row.get(_column(DETECTIONS, "height_mm")) or []))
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
        # the last frame both its image and its boxes reached the file by (a killed survey's last chunks
        # may hold one and not the other)
        "whole_up_to": min(last_color, last_boxes) if frame_indices else -1,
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
    return salvaged(lambda readable: _read_frame(readable, index), path)[0]


def _read_frame(path: Path, index: int) -> RecordedFrame:
    try:
        stream = _reader(path).stream().filter(content=[f"/{COLOR}", f"/{DEPTH}", f"/{DETECTIONS}"], is_static=False)
        chunks = [chunk for chunk in stream if _holds_frame(chunk, index)]
        frames = rr.chunk.ChunkStore.from_chunks(chunks).reader(index="frame") if chunks else None
        table = frames.filter(col("frame") == lit(int(index))).to_arrow_table() if frames is not None else None
    except (RuntimeError, ValueError) as exc:
        raise _fail(path, exc) from None
    if table is None or table.num_rows == 0:
        raise SourceError(f"{path}: no frame {index} in the recording")
    payloads = [_column(COLOR, "EncodedImage:blob"), _column(DEPTH, "DepthImage:buffer"),
                _column(DEPTH, "EncodedDepthImage:blob")]
    row = table.drop_columns([name for name in payloads if name in table.column_names]).to_pylist()[0]
    raw = _decode_depth(_payload(table, _column(DEPTH, "DepthImage:buffer")), row.get(_column(DEPTH, "DepthImage:format")))
    encoded = _payload(table, _column(DEPTH, "EncodedDepthImage:blob"))  # a 16-bit PNG of the raw units
    meter = row.get(_column(DEPTH, "DepthImage:meter")) or row.get(_column(DEPTH, "EncodedDepthImage:meter"))
    return RecordedFrame(
        index=int(index),
        # A compact recording holds colour and depth on some frames only (recording.color_every, depth_every):
        # on the others they are None.
        color=_decode_color(_payload(table, _column(COLOR, "EncodedImage:blob"))),
        depth=raw if raw is not None or encoded is None else cv2.imdecode(encoded, cv2.IMREAD_UNCHANGED),
        depth_meter=(meter or [None])[0],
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
