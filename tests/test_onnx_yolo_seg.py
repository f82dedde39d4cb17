"""The `onnx-yolo-seg` detector: the shared YOLOv8n-seg (int8) on real tomato photos, its masks feeding a
mask-aware sampler, and the model and option errors."""

from __future__ import annotations

import functools
from pathlib import Path

import cv2
import numpy as np
import onnx
import pytest
from conftest import make_frame, make_intrinsics
from onnx import TensorProto, helper, numpy_helper

from fieldsize import registry
from fieldsize.errors import ConfigError
from fieldsize.types import Frame

SEG = "models/yolov8n_seg_int8/yolov8n-seg_int8.onnx"


def photo_frame(path: Path, depth_mm: float | None = None) -> Frame:
    rgb = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    h, w = rgb.shape[:2]
    return make_frame(rgb, depth_mm=depth_mm, intrinsics=make_intrinsics(w, h, 1000.0, cx=w / 2, cy=h / 2))


@functools.lru_cache(maxsize=1)
def tomato_detector(model: Path):
    # 0.35 keeps the tomatoes (0.40-0.78 as apple/orange) and drops test1's green pepper (apple 0.27)
    options = {"model": str(model), "classes": ["apple", "orange"], "confidence_threshold": 0.35}
    return registry.load("detectors", "onnx-yolo-seg", options)


@pytest.fixture
def seg(shared_data):
    return tomato_detector(shared_data / SEG)


@pytest.mark.parametrize("photo, tomatoes", [("qr-test", 2), ("test4", 2)])
def test_tomatoes_come_with_round_masks_inside_their_boxes(shared_data, seg, photo, tomatoes):
    frame = photo_frame(shared_data / f"images/tomatoes_with_scale/{photo}.jpg")
    det = seg.detect(frame)
    assert len(det) == tomatoes
    assert set(det.class_name) <= {"apple", "orange"}
    assert det.mask is not None and det.mask.shape == (len(det), *frame.shape) and det.mask.dtype == bool
    for i in range(len(det)):
        mask = det.mask[i]
        rows, cols = det.box_slices(i, frame.shape)
        outside = mask.copy()
        outside[rows, cols] = False
        assert not outside.any(), "mask pixels outside the box"
        x1, y1, x2, y2 = det.xyxy[i]
        share = mask.sum() / ((x2 - x1) * (y2 - y1))
        assert 0.4 < share < 0.95, share
        (_, _), radius = cv2.minEnclosingCircle(cv2.findNonZero(mask.astype(np.uint8)))
        roundness = mask.sum() / (np.pi * radius**2)
        assert roundness > 0.7, roundness  # a disc gives 1, a square 0.64
        assert cv2.connectedComponents(mask.astype(np.uint8))[0] - 1 <= 3  # one blob, perhaps a stray speck


def test_the_masks_feed_a_mask_aware_sampler(shared_data, seg):
    frame = photo_frame(shared_data / "images/tomatoes_with_scale/qr-test.jpg", depth_mm=400.0)
    det = seg.detect(frame)
    assert len(det)
    sampler = registry.load("samplers", "color-median", {"use_detector_mask": True})
    samples = sampler.sample(frame, det)
    np.testing.assert_allclose(samples.depth_mm, 400.0)
    np.testing.assert_array_equal(samples.region, det.mask)  # the pixels used are exactly the masks


def test_a_higher_mask_threshold_gives_smaller_masks(shared_data):
    frame = photo_frame(shared_data / "images/tomatoes_with_scale/qr-test.jpg")
    model = str(shared_data / SEG)
    areas = []
    for t in (0.3, 0.5, 0.8):
        det = registry.load("detectors", "onnx-yolo-seg", {"model": model, "classes": [49], "mask_threshold": t})
        areas.append(det.detect(frame).mask.sum())
    assert areas[0] > areas[1] > areas[2] > 0


def test_a_detection_model_is_a_clear_error(shared_data):
    with pytest.raises(ConfigError, match="segmentation model .*onnx-yolo") as info:
        model = shared_data / "models/yolov8n_int8/yolov8n_int8.onnx"
        registry.load("detectors", "onnx-yolo-seg", {"model": str(model)})
    assert "\n" not in str(info.value)
    assert "output0" in str(info.value)


def test_inconsistent_outputs_are_a_clear_error(tmp_path):
    # 4 + 80 + 32 rows but 16 prototype channels: the coefficients do not fit the prototypes' count
    outputs = {"output0": np.zeros((1, 116, 2100), np.float32), "output1": np.zeros((1, 16, 80, 80), np.float32)}
    nodes = [helper.make_node("Constant", [], [k], value=numpy_helper.from_array(v)) for k, v in outputs.items()]
    graph = helper.make_graph(
        nodes,
        "constant",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 320, 320])],
        [helper.make_tensor_value_info(k, TensorProto.FLOAT, list(v.shape)) for k, v in outputs.items()],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, {"task": "segment", "names": str({i: f"n{i}" for i in range(80)})})
    onnx.save(model, str(tmp_path / "bad.onnx"))
    with pytest.raises(ConfigError, match=r"\[1, 116, 2100\], \[1, 16, 80, 80\]") as info:
        registry.load("detectors", "onnx-yolo-seg", {"model": str(tmp_path / "bad.onnx")})
    assert "\n" not in str(info.value)
    assert "84 class names" not in str(info.value)


def test_tiles_are_refused(shared_data):
    with pytest.raises(ConfigError, match="tiled inference"):
        registry.load("detectors", "onnx-yolo-seg", {"model": str(shared_data / SEG), "tiles": "auto"})


def test_onnx_yolo_refuses_the_segmentation_model(shared_data):
    with pytest.raises(ConfigError, match="one output"):
        registry.load("detectors", "onnx-yolo", {"model": str(shared_data / SEG)})
