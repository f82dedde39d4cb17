"""Tiled inference for the ONNX detectors: the tile grid and the merge of the tiles' boxes.

A large frame letterboxed to a small network input shrinks a fruit to a few pixels. Cut into
overlapping tiles, each run at its own letterbox, the network sees the frame at (about) native
resolution. The grid covers the frame exactly: tiles are spread evenly along each side so the first
sits at 0 and the last is flush with the border, with at least the overlap asked for between
neighbours. Boxes from all tiles (and from the optional whole-frame pass) are merged by class-wise
greedy NMS in which a box cut by a tile seam (touching a tile border inside the frame) ranks below
every whole box and is also dropped when it lies mostly inside a better box of its class, so a fruit
split by a seam comes out once, as the tile that holds it whole saw it.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from fieldsize.protocols import PluginConfig
from fieldsize_builtin.detectors._nms import greedy_keep

SEAM_PX = 2.0  # a box within this many frame pixels of an inner tile border is cut by the seam
CONTAINED = 0.7  # a cut box whose area lies this much inside a better box of its class is a piece of it
MAX_CANDIDATES = 4096  # the boxes the merge looks at, whole ones and best scores first
AUTO_OVERLAP = 0.2
AUTO_MIN_RATIO = 1.5  # auto tiles only a frame larger than the input by more than this along a side

Rect = tuple[int, int, int, int]  # x0, y0, x1, y1 in frame pixels


class TileOptions(PluginConfig):
    """Explicit tiling: square tiles of `size` frame pixels overlapping by `overlap`."""

    size: int = Field(
        ge=32, le=8192, description="Tile side in frame pixels (a frame side shorter than it is one tile)."
    )
    overlap: float = Field(
        0.2, ge=0.0, le=0.75, description="Least overlap of neighbouring tiles, a fraction of the tile side."
    )
    global_pass: bool = Field(
        True, description="Also run the whole frame at model scale, so fruit larger than a tile are found."
    )


def tile_starts(length: int, size: int, overlap: float) -> list[int]:
    """Start offsets of tiles of `size` along a side of `length`: first at 0, last flush with the end."""
    if length <= size:
        return [0]
    step = size * (1.0 - overlap)
    n = math.ceil((length - size) / step - 1e-9) + 1
    return [round(i * (length - size) / (n - 1)) for i in range(n)]


def tile_grid(frame_hw: tuple[int, int], tile_hw: tuple[int, int], overlap: float) -> list[Rect]:
    """Tiles (x0, y0, x1, y1) covering a frame of `frame_hw`, row by row; a tile never exceeds the frame."""
    h, w = frame_hw
    th, tw = min(tile_hw[0], h), min(tile_hw[1], w)
    return [(x, y, x + tw, y + th) for y in tile_starts(h, th, overlap) for x in tile_starts(w, tw, overlap)]


def plan(
    tiles: str | TileOptions, frame_hw: tuple[int, int], input_hw: tuple[int, int]
) -> tuple[list[Rect], bool] | None:
    """(tiles, whether to add the whole-frame pass) for the `tiles` option, or None to run the frame whole."""
    h, w = frame_hw
    if tiles == "off":
        return None
    if tiles == "auto":
        if h <= AUTO_MIN_RATIO * input_hw[0] and w <= AUTO_MIN_RATIO * input_hw[1]:
            return None
        return tile_grid(frame_hw, input_hw, AUTO_OVERLAP), True
    assert isinstance(tiles, TileOptions)
    grid = tile_grid(frame_hw, (tiles.size, tiles.size), tiles.overlap)
    if len(grid) == 1:
        return None  # one tile is the whole frame
    return grid, tiles.global_pass


def seam_cut(xyxy: np.ndarray, tile: Rect | None, frame_hw: tuple[int, int]) -> np.ndarray:
    """Which boxes of a tile touch one of its borders that lies inside the frame (False for the whole frame)."""
    cut = np.zeros(len(xyxy), bool)
    if tile is None:
        return cut
    x0, y0, x1, y1 = tile
    h, w = frame_hw
    for side, edge, inner in ((0, x0, x0 > 0), (1, y0, y0 > 0), (2, x1, x1 < w), (3, y1, y1 < h)):
        if inner:
            cut |= np.abs(xyxy[:, side] - edge) <= SEAM_PX
    return cut


def merge(
    xyxy: np.ndarray,
    score: np.ndarray,
    class_id: np.ndarray,
    cut: np.ndarray,
    iou_threshold: float,
    *,
    class_agnostic: bool = False,
    max_detections: int | None = None,
) -> np.ndarray:
    """Indices kept when merging boxes of all passes, whole boxes first, then by score.

    Greedy NMS: a box is dropped when its IoU with a kept box of its class is above `iou_threshold`,
    or when it is cut by a seam and lies mostly (CONTAINED) inside a kept box of its class.
    """
    order = np.lexsort((-score, cut))[:MAX_CANDIDATES]  # whole boxes before cut ones, each best score first
    boxes = xyxy[order]
    lt = np.maximum(boxes[:, None, :2], boxes[None, :, :2])
    rb = np.minimum(boxes[:, None, 2:], boxes[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0.0, None), axis=2)
    area = np.prod(np.clip(boxes[:, 2:] - boxes[:, :2], 0.0, None), axis=1)
    union = area[:, None] + area[None, :] - inter
    iou = np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)
    inside = np.divide(inter, area[None, :], out=np.zeros_like(inter), where=area[None, :] > 0)  # of box j in i
    drops = (iou > iou_threshold) | (cut[order][None, :] & (inside >= CONTAINED))
    if not class_agnostic:
        ids = class_id[order]
        drops &= ids[:, None] == ids[None, :]
    return greedy_keep(order, drops, max_detections)
