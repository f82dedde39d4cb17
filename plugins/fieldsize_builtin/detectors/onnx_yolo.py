"""Ultralytics YOLOv8 / YOLO11 detection models exported to ONNX (`yolo export format=onnx`).

The exported network takes [1, 3, H, W] RGB scaled to 0-1, letterboxed with grey (114) padding split
evenly on both sides, and gives one output [1, 4 + classes, boxes]: each column a box centre, width
and height in input pixels followed by one score per class (no objectness, no NMS in the graph). Each
box takes its best class; boxes below the confidence threshold or outside the class filter are
dropped before NMS, as Ultralytics' own predictor does. Class names come from the `names` metadata
Ultralytics writes into the file unless the profile gives its own.
"""

from __future__ import annotations

import numpy as np

from fieldsize.errors import ConfigError
from fieldsize_builtin._onnx_runtime import check_finite
from fieldsize_builtin.detectors._onnx import (
    WHERE,
    Letterbox,
    OnnxDetector,
    OnnxDetectorConfig,
    letterbox,
    parse_ultralytics_names,
    to_blob,
)


class OnnxYolo(OnnxDetector):
    """Boxes from an Ultralytics YOLOv8 / YOLO11 detection ONNX model (output [1, 4 + classes, boxes])."""

    class Config(OnnxDetectorConfig):
        pass

    def _check_layout(self, shape: tuple[int, ...]) -> int:
        task = self.model.metadata.get("task", "detect")
        if task != "detect":
            raise ConfigError(f"{WHERE}.model: onnx-yolo needs a detection model, this one is for '{task}'")
        if len(shape) != 3 or shape[0] != 1 or shape[1] < 5 or shape[2] <= shape[1]:
            hint = " (that looks like YOLOX: use onnx-yolox)" if len(shape) == 3 and shape[1] > shape[2] else ""
            raise ConfigError(
                f"{WHERE}.model: onnx-yolo expects an Ultralytics output [1, 4+classes, boxes] with more boxes "
                f"than rows, e.g. [1, 84, 8400]; {self.config.model.name} gives {list(shape)}{hint}"
            )
        return shape[1] - 4

    def _model_names(self) -> list[str] | None:
        text = self.model.metadata.get("names")
        return None if text is None else parse_ultralytics_names(text)

    def _preprocess(self, rgb: np.ndarray) -> tuple[np.ndarray, Letterbox]:
        image, box = letterbox(rgb, self.model.input_hw, center=True)
        return to_blob(image, bgr=False, unit_range=True, dtype=self.model.input_dtype), box

    def _decode(self, output: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        check_finite(output, self.config.model, WHERE)
        pred = output[0].astype(np.float32, copy=False)
        scores = pred[4:]
        class_id = scores.argmax(axis=0)
        score = np.take_along_axis(scores, class_id[None], axis=0)[0]
        cx, cy, w, h = pred[:4]
        xyxy = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)
        return xyxy, score, class_id
