"""YOLOX detection models in ONNX (Megvii's tools/export_onnx.py, without decoding in the graph).

The network gives one output [1, boxes, 5 + classes]: one row per grid cell of the strides 8, 16 and
32 (for a 416x416 input 52x52 + 26x26 + 13x13 = 3549 rows), each raw x, y, w, h, then objectness and
class scores that are already sigmoided. Decoding: centre = (xy + cell) * stride, size = exp(wh) *
stride, score = objectness * best class score. YOLOX's own preprocessing is the default: BGR, values
0-255 (not scaled to 0-1), letterboxed at the top-left corner with grey (114) padding; each is an
option for exports made differently. YOLOX files carry no class names: give them as a names file or
a list (or get class0, class1, ...).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from fieldsize.errors import ConfigError
from fieldsize_builtin._onnx_runtime import check_finite
from fieldsize_builtin.detectors._onnx import (
    WHERE,
    Letterbox,
    OnnxDetector,
    OnnxDetectorConfig,
    letterbox,
    to_blob,
)

STRIDES = (8, 16, 32)


def grid_cells(input_hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) cell x, y and (N, 1) stride of every output row, in YOLOX's order (stride, then row, then column)."""
    h, w = input_hw
    cells, strides = [], []
    for s in STRIDES:
        ys, xs = np.mgrid[0 : h // s, 0 : w // s]
        cells.append(np.stack([xs.ravel(), ys.ravel()], axis=1))
        strides.append(np.full((xs.size, 1), s))
    return np.concatenate(cells).astype(np.float32), np.concatenate(strides).astype(np.float32)


class OnnxYolox(OnnxDetector):
    """Boxes from a YOLOX ONNX model (output [1, boxes, 5 + classes], decoded on the strides 8, 16, 32)."""

    class Config(OnnxDetectorConfig):
        color_order: Literal["bgr", "rgb"] = Field("bgr", description="Channel order the model takes (YOLOX: bgr).")
        pixel_range: Literal["0-255", "0-1"] = Field(
            "0-255", description="Input value range: 0-255 as YOLOX takes it, or 0-1 for exports that divide by 255."
        )
        pad_position: Literal["top-left", "center"] = Field(
            "top-left", description="Where the letterboxed image sits in the input (YOLOX: top-left)."
        )
        pad_value: int = Field(114, ge=0, le=255, description="Grey level of the letterbox padding.")

    config: Config

    def _check_layout(self, shape: tuple[int, ...]) -> int:
        self._cells, self._strides = grid_cells(self.model.input_hw)
        rows = len(self._cells)
        if len(shape) != 3 or shape[0] != 1 or shape[1] != rows or shape[2] < 6:
            h, w = self.model.input_hw
            hint = " (that looks like Ultralytics: use onnx-yolo)" if len(shape) == 3 and shape[1] < shape[2] else ""
            raise ConfigError(
                f"{WHERE}.model: onnx-yolox expects a YOLOX output [1, {rows}, 5+classes] for a {w}x{h} input "
                f"(strides 8, 16, 32); {self.config.model.name} gives {list(shape)}{hint}"
            )
        return shape[2] - 5

    def _preprocess(self, rgb: np.ndarray) -> tuple[np.ndarray, Letterbox]:
        c = self.config
        image, box = letterbox(rgb, self.model.input_hw, center=c.pad_position == "center", pad_value=c.pad_value)
        bgr, unit_range = c.color_order == "bgr", c.pixel_range == "0-1"
        return to_blob(image, bgr=bgr, unit_range=unit_range, dtype=self.model.input_dtype), box

    def _decode(self, output: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        check_finite(output, self.config.model, WHERE)
        pred = output[0].astype(np.float32, copy=False)
        centre = (pred[:, :2] + self._cells) * self._strides
        half = np.exp(pred[:, 2:4]) * self._strides / 2
        scores = pred[:, 5:]
        class_id = scores.argmax(axis=1)
        score = pred[:, 4] * np.take_along_axis(scores, class_id[:, None], axis=1)[:, 0]
        return np.concatenate([centre - half, centre + half], axis=1), score, class_id
