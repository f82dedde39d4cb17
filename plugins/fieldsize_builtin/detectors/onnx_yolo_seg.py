"""Ultralytics YOLOv8 / YOLO11 instance-segmentation models exported to ONNX (`yolo export` of a -seg model).

The input is that of `onnx-yolo` (RGB 0-1, centred letterbox with grey padding). The network gives two
outputs: [1, 4 + classes + masks, boxes], each column a box centre, width and height in input pixels,
one score per class and `masks` (32) mask coefficients; and the prototypes [1, masks, h, w] over the
whole network input (a quarter of its size). Boxes are decoded, filtered and suppressed as `onnx-yolo`
does, each kept box carrying its coefficients; its mask is sigmoid(coefficients . prototypes) at
prototype resolution, mapped back through the letterbox (padding and scale undone) to the frame with
bilinear interpolation, cut to the box and thresholded at `mask_threshold`. Detections carry the masks
(N, H, W) for mask-aware samplers (`use_detector_mask`).

Tiled inference is refused: masks per tile would have to be pasted and merged across seams, which this
detector does not do.
"""

from __future__ import annotations

import cv2
import numpy as np
from pydantic import Field, field_validator

from fieldsize.errors import ConfigError
from fieldsize.types import Detections, Frame
from fieldsize_builtin._onnx_runtime import check_finite
from fieldsize_builtin.detectors._onnx import WHERE, Letterbox
from fieldsize_builtin.detectors.onnx_yolo import OnnxYolo


class OnnxYoloSeg(OnnxYolo):
    """Boxes and masks from an Ultralytics YOLOv8 / YOLO11 segmentation ONNX model."""

    class Config(OnnxYolo.Config):
        mask_threshold: float = Field(
            0.5, gt=0.0, lt=1.0, description="A pixel belongs to the mask where the mask's sigmoid exceeds this."
        )

        @field_validator("tiles")
        @classmethod
        def _no_tiles(cls, value: object) -> object:
            if value != "off":
                raise ValueError("onnx-yolo-seg does not support tiled inference; set tiles: off")
            return value

    config: Config
    _n_outputs = 2
    _expects = (
        "an Ultralytics segmentation model with one input and two outputs, [1, 4+classes+masks, boxes] and "
        "the mask prototypes [1, masks, h, w] (a detection-only model goes with onnx-yolo)"
    )

    def _check_layout(self, shape: tuple[int, ...]) -> int:
        name = self.config.model.name
        task = self.model.metadata.get("task", "segment")
        if task != "segment":
            raise ConfigError(f"{WHERE}.model: onnx-yolo-seg needs a segmentation model, {name} is for '{task}'")
        shapes = self.model.output_shapes
        preds = [s for s in shapes if len(s) == 3]
        protos = [s for s in shapes if len(s) == 4]
        ok = len(preds) == len(protos) == 1
        names = None
        if ok:
            (pred,), (proto,) = preds, protos
            nm = proto[1]
            ok = pred[0] == proto[0] == 1 and nm >= 1 and pred[1] >= 5 + nm and pred[2] > pred[1]
            names = self._model_names()  # the rows left for classes must match the names the model carries
            ok = ok and (names is None or len(names) == pred[1] - 4 - nm)
        if not ok:
            hint = ""
            if len(preds) == len(protos) == 1 and names is not None:
                rows = 4 + len(names) + proto[1]
                hint = (
                    f", while its names metadata lists {len(names)} classes "
                    f"(4 + {len(names)} + {proto[1]} = {rows} rows)"
                )
            raise ConfigError(
                f"{WHERE}.model: onnx-yolo-seg expects Ultralytics segmentation outputs [1, 4+classes+masks, "
                f"boxes] and prototypes [1, masks, h, w], e.g. [1, 116, 8400] and [1, 32, 160, 160]; {name} "
                f"gives {[list(s) for s in shapes]}{hint}"
            )
        self._pred_index = shapes.index(pred)
        self._proto_index = shapes.index(proto)
        self.num_masks = nm
        return pred[1] - 4 - nm

    def detect(self, frame: Frame) -> Detections:
        blob, box = self._preprocess(frame.color)
        outputs = self.model.run_all(blob)
        for output, what in zip(outputs, ("first output", "second output")):
            check_finite(output, self.config.model, WHERE, what)
        pred = outputs[self._pred_index][0].astype(np.float32, copy=False)
        protos = outputs[self._proto_index][0].astype(np.float32, copy=False)
        nc = self.num_classes
        xyxy, score, class_id = self._decode(pred[None, : 4 + nc])
        best = self._select(xyxy, score, class_id)
        if not best.size:
            return Detections.empty()
        h, w = frame.shape
        frame_xyxy = np.clip(box.to_original(xyxy[best]), 0.0, [w, h, w, h])
        coef = pred[4 + nc :, best].T  # (kept, masks)
        masks = self._masks(coef, protos, box, frame_xyxy, (h, w))
        return self._detections(frame_xyxy, score[best], class_id[best], (h, w), masks)

    def _masks(
        self, coef: np.ndarray, protos: np.ndarray, box: Letterbox, xyxy: np.ndarray, shape: tuple[int, int]
    ) -> np.ndarray:
        """(N, H, W) bool: each box's mask in frame pixels, nothing outside its box."""
        nm, ph, pw = protos.shape
        ih, iw = self.model.input_hw
        logits = (coef @ protos.reshape(nm, -1)).reshape(-1, ph, pw)
        prob = 1.0 / (1.0 + np.exp(-np.clip(logits, -50.0, 50.0)))
        # A frame pixel centre u + 0.5 sits at input x = (u + 0.5) * scale + pad, i.e. at prototype pixel
        # x * pw / iw - 0.5 (pixel centres at integers): an affine map from frame to prototype pixels.
        kx, ky = pw / iw, ph / ih
        sx, sy = box.scale * kx, box.scale * ky
        tx, ty = (0.5 * box.scale + box.pad_x) * kx - 0.5, (0.5 * box.scale + box.pad_y) * ky - 0.5
        h, w = shape
        out = np.zeros((len(coef), h, w), bool)
        threshold = self.config.mask_threshold
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        for i, (x1, y1, x2, y2) in enumerate(xyxy):
            c0, r0 = min(max(int(np.floor(x1)), 0), w - 1), min(max(int(np.floor(y1)), 0), h - 1)
            c1, r1 = min(max(int(np.ceil(x2)), c0 + 1), w), min(max(int(np.ceil(y2)), r0 + 1), h)
            m = np.array([[sx, 0.0, tx + c0 * sx], [0.0, sy, ty + r0 * sy]])
            crop = cv2.warpAffine(prob[i], m, (c1 - c0, r1 - r0), flags=flags, borderMode=cv2.BORDER_REPLICATE)
            out[i, r0:r1, c0:c1] = crop > threshold
        return out
