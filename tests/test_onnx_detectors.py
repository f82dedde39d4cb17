"""The ONNX detectors: letterbox and NMS maths, decoding on tiny constant models built here, model errors,
and the shared YOLOX-Nano and YOLOv8n (int8) on COCO fruit photos and in a survey."""

from __future__ import annotations

import functools
import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import onnx
import pytest
from conftest import make_frame, make_intrinsics
from onnx import TensorProto, helper, numpy_helper

from fieldsize import registry
from fieldsize.errors import ConfigError
from fieldsize.types import Flag, Frame
from fieldsize_builtin import _onnx_runtime
from fieldsize_builtin.detectors import _onnx, _tiles
from fieldsize_builtin.detectors._onnx import Letterbox, letterbox, nms
from fieldsize_builtin.detectors._tiles import TileOptions

W, H = 640, 480
NAMES = [f"n{i}" for i in range(80)]
NAMES[46], NAMES[47], NAMES[49] = "banana", "apple", "orange"
YOLOX_ROWS = 52 * 52 + 26 * 26 + 13 * 13  # grid cells of a 416x416 input at strides 8, 16, 32
COCO = {"2149": "green apples", "2587": "banana", "3661": "bananas", "5600": "oranges", "6614": "apples"}


def constant_model(path: Path, input_hw: tuple[int, int], outputs: dict[str, np.ndarray], **metadata: str) -> Path:
    """An ONNX model with an image input [1, 3, h, w] whose outputs are the given constants."""
    nodes = [helper.make_node("Constant", [], [name], value=numpy_helper.from_array(v)) for name, v in outputs.items()]
    graph = helper.make_graph(
        nodes,
        "constant",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, *input_hw])],
        [helper.make_tensor_value_info(name, TensorProto.FLOAT, list(v.shape)) for name, v in outputs.items()],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    if metadata:
        helper.set_model_props(model, metadata)
    onnx.save(model, str(path))
    return path


def blank_frame(w: int = W, h: int = H, rgb: tuple[int, int, int] = (0, 0, 0)) -> Frame:
    color = np.empty((h, w, 3), np.uint8)
    color[:] = rgb
    return make_frame(color, intrinsics=make_intrinsics(w, h, 500.0, cx=w / 2, cy=h / 2))  # no depth


def photo_frame(path: Path) -> Frame:
    rgb = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    h, w = rgb.shape[:2]
    return make_frame(rgb, intrinsics=make_intrinsics(w, h, 500.0, cx=w / 2, cy=h / 2))  # no depth


def yolox_row(stride: int, gx: int, gy: int) -> int:
    """Output row of grid cell (gx, gy) at `stride` for a 416x416 input."""
    offset = sum((416 // s) ** 2 for s in (8, 16, 32) if s < stride)
    return offset + gy * (416 // stride) + gx


# ---------------------------------------------------------------- tiny models


@pytest.fixture(scope="module")
def yolox_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A YOLOX-shaped output with six known cells (416x416 input; a 640x480 frame is scaled by 0.65)."""
    out = np.zeros((1, YOLOX_ROWS, 85), np.float32)

    def cell(stride: int, gx: int, gy: int, xy: tuple[float, float], size_px: float, obj: float, cls: int, p: float):
        out[0, yolox_row(stride, gx, gy), :5] = [*xy, math.log(size_px / stride), math.log(size_px / stride), obj]
        out[0, yolox_row(stride, gx, gy), 5 + cls] = p

    cell(8, 10, 5, (0.5, 0.5), 40, 0.9, 47, 0.8)  # apple 0.72: centre (84, 44), input box (64, 24, 104, 64)
    cell(8, 11, 5, (-0.4, 0.5), 40, 0.9, 47, 0.6)  # the same apple again, 0.54: NMS drops it
    cell(16, 20, 10, (0.0, 0.0), 32, 0.8, 49, 0.85)  # orange 0.68: input box (304, 144, 336, 176)
    cell(32, 4, 3, (0.5, 0.5), 32, 0.9, 46, 0.9)  # banana 0.81: input box (128, 96, 160, 128)
    cell(32, 0, 0, (0.5, 0.5), 64, 0.95, 47, 0.9)  # apple 0.855 over the top-left corner: clipped, edge cut
    cell(32, 5, 11, (0.5, 0.5), 32, 0.9, 47, 0.9)  # apple in the letterbox padding (input y 352-384): dropped
    cell(16, 2, 2, (0.5, 0.5), 32, 0.3, 47, 0.5)  # apple 0.15: below the threshold
    return constant_model(tmp_path_factory.mktemp("yolox") / "yolox.onnx", (416, 416), {"output": out})


@pytest.fixture(scope="module")
def yolo_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An Ultralytics-shaped output with four known boxes and class names in the metadata (640x640 input)."""
    out = np.zeros((1, 84, 8400), np.float32)
    for column, (box, cls, p) in enumerate(
        [
            ((150, 230, 100, 100), 47, 0.9),  # apple: input (100, 180, 200, 280), frame (100, 100, 200, 200)
            ((152, 230, 100, 100), 47, 0.8),  # the same apple again: NMS drops it
            ((400, 300, 60, 40), 49, 0.7),  # orange: input (370, 280, 430, 320), frame (370, 200, 430, 240)
            ((500, 300, 40, 40), 46, 0.2),  # banana below the threshold
        ]
    ):
        out[0, :4, column] = box
        out[0, 4 + cls, column] = p
    names = str(dict(enumerate(NAMES)))
    return constant_model(tmp_path_factory.mktemp("yolo") / "yolo.onnx", (640, 640), {"output0": out}, names=names)


def yolox(model: Path, **options):
    return registry.load("detectors", "onnx-yolox", {"model": str(model), "class_names": NAMES, **options})


def yolo(model: Path, **options):
    return registry.load("detectors", "onnx-yolo", {"model": str(model), **options})


# ---------------------------------------------------------------- letterbox and NMS


def test_centred_letterbox_splits_the_padding_like_ultralytics():
    image = np.random.default_rng(0).integers(0, 255, (427, 640, 3), np.uint8)
    canvas, box = letterbox(image, (640, 640), center=True)
    assert box == Letterbox(1.0, 0, 106)  # 213 rows of padding: 106 above, 107 below
    np.testing.assert_array_equal(canvas[106:533], image)
    assert (canvas[:106] == 114).all() and (canvas[533:] == 114).all()


def test_top_left_letterbox_scales_and_pads_right_and_bottom():
    image = np.full((480, 640, 3), 7, np.uint8)
    canvas, box = letterbox(image, (416, 416), center=False)
    assert box == Letterbox(0.65, 0, 0)
    assert (canvas[:312] == 7).all() and (canvas[312:] == 114).all()


@pytest.mark.parametrize("center", [True, False])
def test_a_box_maps_into_the_letterbox_and_back_exactly(center):
    _, box = letterbox(np.zeros((480, 640, 3), np.uint8), (416, 416), center=center)
    frame_box = np.array([[100.0, 37.5, 201.25, 480.0]])
    expected = frame_box * 0.65 + ([0, 52, 0, 52] if center else 0)
    np.testing.assert_allclose(box.to_input(frame_box), expected, atol=1e-12)
    np.testing.assert_allclose(box.to_original(box.to_input(frame_box)), frame_box, rtol=0, atol=1e-12)


def test_nms_drops_duplicates_within_a_class_only():
    xyxy = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [20, 20, 30, 30], [0, 0, 10, 10]], float)
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    classes = np.array([0, 0, 0, 1])
    assert nms(xyxy, scores, classes, 0.5).tolist() == [0, 2, 3]  # box 1 overlaps box 0 by IoU 0.82
    assert nms(xyxy, scores, classes, 0.5, class_agnostic=True).tolist() == [0, 2]
    assert nms(xyxy, scores, classes, 0.9).tolist() == [0, 1, 2, 3]
    assert nms(xyxy, scores, classes, 0.5, max_detections=2).tolist() == [0, 2]


def test_nms_keeps_what_opencv_keeps():
    rng = np.random.default_rng(1)
    xy, wh = rng.uniform(0, 100, (300, 2)), rng.uniform(5, 40, (300, 2))
    scores = rng.uniform(0, 1, 300)
    mine = nms(np.hstack([xy, xy + wh]), scores, np.zeros(300, np.int64), 0.5, class_agnostic=True)
    theirs = cv2.dnn.NMSBoxes(np.hstack([xy, wh]).tolist(), scores.tolist(), 0.0, 0.5)
    assert 40 < len(mine) < 300
    assert sorted(mine.tolist()) == sorted(np.asarray(theirs).ravel().tolist())


# ---------------------------------------------------------------- decoding on known values


def test_yolox_decodes_grid_cells_into_frame_boxes(yolox_model):
    det = yolox(yolox_model).detect(blank_frame())
    s = 0.65
    assert det.class_name.tolist() == ["apple", "banana", "apple", "orange"]
    np.testing.assert_allclose(det.confidence, [0.855, 0.81, 0.72, 0.68], atol=1e-6)
    np.testing.assert_allclose(
        det.xyxy,
        [
            [0, 0, 48 / s, 48 / s],
            [128 / s, 96 / s, 160 / s, 128 / s],
            [64 / s, 24 / s, 104 / s, 64 / s],
            [304 / s, 144 / s, 336 / s, 176 / s],
        ],
        atol=1e-4,
    )
    assert det.flags.tolist() == [int(Flag.EDGE_CUT), 0, 0, 0]
    assert det.mask is None


def test_yolox_class_filter_by_name_or_id(yolox_model):
    by_name = yolox(yolox_model, classes=["apple", "orange"]).detect(blank_frame())
    by_id = yolox(yolox_model, classes=[47, 49]).detect(blank_frame())
    assert by_name.class_name.tolist() == by_id.class_name.tolist() == ["apple", "apple", "orange"]
    np.testing.assert_array_equal(by_name.xyxy, by_id.xyxy)
    assert yolox(yolox_model, classes=["orange"]).detect(blank_frame()).class_id.tolist() == [49]


def test_yolox_thresholds_and_limits(yolox_model):
    assert len(yolox(yolox_model, confidence_threshold=0.8).detect(blank_frame())) == 2
    assert len(yolox(yolox_model, confidence_threshold=0.1).detect(blank_frame())) == 5  # the 0.15 apple too
    assert len(yolox(yolox_model, iou_threshold=0.97).detect(blank_frame())) == 5  # the duplicate (IoU 0.96) stays
    assert len(yolox(yolox_model, max_detections=1).detect(blank_frame())) == 1


def test_yolox_input_is_bgr_0_255_top_left_by_default(yolox_model):
    blob, box = yolox(yolox_model)._preprocess(blank_frame(rgb=(200, 100, 50)).color)
    assert blob.shape == (1, 3, 416, 416) and blob.dtype == np.float32 and box == Letterbox(0.65, 0, 0)
    assert blob[0, :, 0, 0].tolist() == [50, 100, 200] and blob[0, :, 400, 0].tolist() == [114] * 3
    blob, box = yolox(yolox_model, color_order="rgb", pixel_range="0-1", pad_position="center")._preprocess(
        blank_frame(rgb=(200, 100, 50)).color
    )
    assert box == Letterbox(0.65, 0, 52)
    np.testing.assert_allclose(blob[0, :, 60, 0], np.array([200, 100, 50]) / 255, rtol=1e-6)


def test_yolo_decodes_boxes_with_metadata_names(yolo_model):
    detector = yolo(yolo_model)
    assert detector.class_names[47] == "apple" and len(detector.class_names) == 80
    det = detector.detect(blank_frame())
    assert det.class_name.tolist() == ["apple", "orange"]
    np.testing.assert_allclose(det.confidence, [0.9, 0.7], atol=1e-6)
    np.testing.assert_allclose(det.xyxy, [[100, 100, 200, 200], [370, 200, 430, 240]], atol=1e-4)
    assert det.flags.tolist() == [0, 0]


def test_yolo_input_is_rgb_unit_range_centred(yolo_model):
    blob, box = yolo(yolo_model)._preprocess(blank_frame(rgb=(200, 100, 50)).color)
    assert box == Letterbox(1.0, 0, 80)
    np.testing.assert_allclose(blob[0, :, 80, 0], np.array([200, 100, 50]) / 255, rtol=1e-6)
    np.testing.assert_allclose(blob[0, :, 79, 0], [114 / 255] * 3, rtol=1e-6)


def test_profile_class_names_win_over_the_metadata(yolo_model, tmp_path):
    names_file = tmp_path / "names.txt"
    names_file.write_text("\n".join(f"fruit{i}" for i in range(80)) + "\n\n")
    assert yolo(yolo_model, class_names_file=str(names_file)).detect(blank_frame()).class_name.tolist() == [
        "fruit47",
        "fruit49",
    ]
    listed = yolo(yolo_model, class_names=[f"c{i}" for i in range(80)], classes=["c49"])
    assert listed.detect(blank_frame()).class_name.tolist() == ["c49"]


def test_ultralytics_names_metadata_is_parsed_as_a_dict_literal():
    assert _onnx.parse_ultralytics_names("{0: 'person', 1: 'bicycle', 2: \"it's\"}") == ["person", "bicycle", "it's"]
    with pytest.raises(ConfigError, match="give class_names"):
        _onnx.parse_ultralytics_names("{0: 'a', 2: 'c'}")


# ---------------------------------------------------------------- errors


def test_missing_model_is_a_config_error_naming_the_option():
    with pytest.raises(ConfigError) as exc:
        registry.load("detectors", "onnx-yolox", {"model": "nope.onnx"}, "detector.options")
    message = str(exc.value)
    assert message.startswith("detector.options.model: model file not found: ")
    assert message.endswith(str(Path.cwd() / "nope.onnx")) and "\n" not in message


def test_a_file_that_is_not_onnx_is_a_config_error(tmp_path):
    bad = tmp_path / "weights.onnx"
    bad.write_text("not a model")
    with pytest.raises(ConfigError, match=r"^detector.options.model: .*weights.onnx is not a usable ONNX model"):
        yolo(bad)


def test_each_detector_rejects_the_others_layout(yolo_model, yolox_model):
    with pytest.raises(ConfigError, match=r"\[1, 4\+classes, boxes\].*gives \[1, 3549, 85\].*use onnx-yolox"):
        yolo(yolox_model)
    expected = r"\[1, 8400, 5\+classes\] for a 640x640 input.*gives \[1, 84, 8400\].*use onnx-yolo\)"
    with pytest.raises(ConfigError, match=expected):
        registry.load("detectors", "onnx-yolox", {"model": str(yolo_model)})


def test_a_model_with_two_outputs_is_rejected(tmp_path):
    two = constant_model(
        tmp_path / "seg.onnx",
        (640, 640),
        {"output0": np.zeros((1, 116, 8400), np.float32), "output1": np.zeros((1, 32, 160, 160), np.float32)},
    )
    with pytest.raises(ConfigError, match=r"one input and one output.*outputs \['output0', 'output1'\]"):
        yolo(two)


def test_a_dynamic_input_size_comes_from_the_options(tmp_path, yolox_model):
    out = np.zeros((1, YOLOX_ROWS, 85), np.float32)
    dynamic = constant_model(tmp_path / "dynamic.onnx", ("height", "width"), {"output": out})
    with pytest.raises(ConfigError, match=r"^detector.options.input_size: .* is dynamic"):
        yolox(dynamic)
    assert yolox(dynamic, input_size=[416, 416]).model.input_hw == (416, 416)
    with pytest.raises(ConfigError, match=r"^detector.options.input_size: the model's input is fixed at \[416, 416\]"):
        yolox(yolox_model, input_size=[640, 640])
    with pytest.raises(ConfigError, match=r"^detector.options.input_size: .*must be multiples of 32"):
        yolox(dynamic, input_size=[400, 416])


def test_class_name_and_filter_mistakes_are_config_errors(yolo_model, yolox_model):
    with pytest.raises(ConfigError, match=r"^detector.options.classes: unknown class 'aple' \(did you mean 'apple'"):
        yolo(yolo_model, classes=["aple"])
    with pytest.raises(ConfigError, match=r"^detector.options.classes: class id 80 is out of range"):
        yolo(yolo_model, classes=[80])
    with pytest.raises(ConfigError, match=r"^detector.options.class_names: 3 class names for a model with 80 classes"):
        yolox(yolox_model, class_names=["a", "b", "c"])
    with pytest.raises(ConfigError, match="class_names or class_names_file, not both"):
        yolox(yolox_model, class_names_file=str(yolox_model))


def test_without_names_yolox_numbers_its_classes(yolox_model):
    detector = registry.load("detectors", "onnx-yolox", {"model": str(yolox_model), "classes": ["class49"]})
    assert detector.detect(blank_frame()).class_name.tolist() == ["class49"]


def test_model_paths_expand_home_and_resolve_from_the_current_directory(yolo_model, monkeypatch, _isolated_home):
    shutil.copy(yolo_model, _isolated_home / "home.onnx")
    assert yolo(Path("~/home.onnx")).config.model == _isolated_home / "home.onnx"
    monkeypatch.chdir(yolo_model.parent)
    assert yolo(Path(yolo_model.name)).config.model == yolo_model


def test_threads_reach_onnxruntime(yolo_model):
    assert yolo(yolo_model, threads=2).model.session.get_session_options().intra_op_num_threads == 2


def test_execution_providers(monkeypatch):
    monkeypatch.setattr(_onnx_runtime, "available_providers", lambda: ["CPUExecutionProvider"])
    assert _onnx.execution_providers("auto", _onnx.WHERE) == ["CPUExecutionProvider"]
    with pytest.raises(ConfigError, match="^detector.options.providers: CUDA was asked for"):
        _onnx.execution_providers("cuda", _onnx.WHERE)
    monkeypatch.setattr(_onnx_runtime, "available_providers", lambda: ["CUDAExecutionProvider", "CPUExecutionProvider"])
    assert _onnx.execution_providers("auto", _onnx.WHERE) == ["CUDAExecutionProvider", "CPUExecutionProvider"]
    assert _onnx.execution_providers("cpu", _onnx.WHERE) == ["CPUExecutionProvider"]


# ---------------------------------------------------------------- the shared COCO models


@functools.cache
def coco_detector(model: str, models: Path):
    """The shared COCO models with the fruit class filter, built once per session."""
    fruit = {"classes": ["apple", "orange"]}
    if model == "yolox-nano":
        folder = models / "yolox_nano"
        options = {"model": str(folder / "yolox_nano.onnx"), "class_names_file": str(folder / "coco_classes.txt")}
        return registry.load("detectors", "onnx-yolox", {**options, **fruit})
    return yolo(models / "yolov8n_int8/yolov8n_int8.onnx", **fruit)


@pytest.mark.parametrize("model", ["yolox-nano", "yolov8n-int8"])
@pytest.mark.parametrize(
    ("photo", "apples", "oranges"),
    [("2149", (1, 4), (0, 0)), ("5600", (0, 0), (2, 5)), ("6614", (2, 4), (0, 0)), ("2587", (0, 0), (0, 0))],
)
def test_coco_fruit_photos(shared_data, model, photo, apples, oranges):
    detector = coco_detector(model, shared_data / "models")
    assert detector.class_names[47] == "apple" and detector.class_names[49] == "orange"
    frame = photo_frame(shared_data / f"images/coco_val_fruit/00000000{photo}.jpg")
    det = detector.detect(frame)
    names = det.class_name.tolist()
    assert apples[0] <= names.count("apple") <= apples[1], (COCO[photo], names)
    assert oranges[0] <= names.count("orange") <= oranges[1], (COCO[photo], names)
    assert set(names) <= {"apple", "orange"}
    h, w = frame.shape
    assert (det.xyxy >= 0).all() and (det.xyxy[:, [0, 2]] <= w).all() and (det.xyxy[:, [1, 3]] <= h).all()
    assert (det.wh >= 20).all() and (det.confidence >= 0.25).all()


def test_yolov8n_reads_coco_names_from_its_metadata(shared_data):
    detector = yolo(shared_data / "models/yolov8n_int8/yolov8n_int8.onnx")
    assert len(detector.class_names) == 80 and detector.class_names[47] == "apple"
    names = detector.detect(photo_frame(shared_data / "images/coco_val_fruit/000000003661.jpg")).class_name.tolist()
    assert "banana" in names


def test_survey_with_the_yolox_profile(shared_data, lab_recording, tmp_path, monkeypatch):
    from fieldsize.survey import survey

    monkeypatch.chdir(Path(__file__).resolve().parents[1])  # the profile's model path is relative to the repository
    stats, outputs = survey(str(lab_recording), "apple-d435-yolox", tmp_path / "run")
    assert stats.frames == 6
    assert set(stats.classes) <= {"apple", "orange"} and stats.detections >= 5 * stats.frames  # the lab holds 7 fruit
    assert stats.sized >= stats.detections - stats.frames
    plugins = json.loads(outputs.manifest.read_text())["plugins"]
    assert plugins["detector"]["name"] == "onnx-yolox"
    assert plugins["detector"]["options"]["model"] == str(shared_data.resolve() / "models/yolox_nano/yolox_nano.onnx")


# ---------------------------------------------------------------- tiled inference


@pytest.mark.parametrize(
    ("frame_hw", "tile", "overlap"),
    [((1080, 1920), 416, 0.2), ((3000, 4000), 416, 0.2), ((820, 1280), 640, 0.5), ((500, 416), 416, 0.0)],
)
def test_the_tile_grid_covers_the_frame_with_the_overlap_asked_for(frame_hw, tile, overlap):
    grid = _tiles.tile_grid(frame_hw, (tile, tile), overlap)
    h, w = frame_hw
    covered = np.zeros(frame_hw, np.int32)
    for x0, y0, x1, y1 in grid:
        assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h and (x1 - x0, y1 - y0) == (min(tile, w), min(tile, h))
        covered[y0:y1, x0:x1] += 1
    assert (covered >= 1).all()
    for length in (h, w):
        starts = _tiles.tile_starts(length, min(tile, length), overlap)
        assert starts[0] == 0 and starts[-1] + min(tile, length) == length  # the last tile is flush with the border
        assert all(min(tile, length) - (b - a) >= overlap * tile - 1 for a, b in zip(starts, starts[1:]))
    if overlap == 0.2 and frame_hw == (1080, 1920):
        assert len(grid) == 3 * 6  # 416 px tiles, at most 333 px apart


def test_tile_options_are_checked(yolox_model):
    assert yolox(yolox_model).config.tiles == "off"
    assert yolox(yolox_model, tiles={"size": 320}).config.tiles == TileOptions(size=320, overlap=0.2, global_pass=True)
    for bad in ["on", {"size": 320, "overlap": 0.2, "stride": 100}, {"size": 16}, {"size": 320, "overlap": 0.9}]:
        with pytest.raises(ConfigError, match=r"detector.options.tiles"):
            registry.load("detectors", "onnx-yolox", {"model": str(yolox_model), "tiles": bad}, "detector.options")


def test_a_box_cut_by_a_seam_gives_way_to_the_tile_holding_it_whole():
    frame_hw = (480, 800)
    left, right = (0, 0, 416, 480), (384, 0, 800, 480)  # overlapping 32 px
    whole = np.array([[380.0, 100.0, 412.0, 140.0]])  # the fruit, wholly inside the left tile
    piece = np.array([[384.0, 101.0, 411.0, 139.0]])  # the right tile sees it cut by its left border
    elsewhere = np.array([[600.0, 100.0, 640.0, 140.0]])
    assert _tiles.seam_cut(piece, right, frame_hw).tolist() == [True]
    assert _tiles.seam_cut(whole, left, frame_hw).tolist() == [False]
    assert _tiles.seam_cut(np.array([[0.0, 0.0, 20.0, 20.0]]), left, frame_hw).tolist() == [False]  # frame border
    xyxy = np.concatenate([piece, whole, elsewhere])
    score = np.array([0.9, 0.6, 0.5])  # the cut piece scores best: it still gives way
    sources = [(piece, right), (whole, left), (elsewhere, right)]
    cut = np.concatenate([_tiles.seam_cut(b, t, frame_hw) for b, t in sources])
    assert _tiles.merge(xyxy, score, np.zeros(3, np.int64), cut, 0.45).tolist() == [1, 2]
    # another class is not suppressed, and a third of a fruit (IoU below the NMS threshold) is still a piece
    assert _tiles.merge(xyxy, score, np.array([0, 1, 0]), cut, 0.45).tolist() == [1, 2, 0]  # whole boxes first
    third = np.array([[384.0, 101.0, 395.0, 139.0]])
    kept = _tiles.merge(
        np.concatenate([third, whole]), np.array([0.9, 0.6]), np.zeros(2, np.int64), np.array([True, False]), 0.45
    )
    assert kept.tolist() == [1]


def yolox_apples(models: Path, tiles) -> object:
    folder = models / "yolox_nano"
    options = {"model": str(folder / "yolox_nano.onnx"), "class_names_file": str(folder / "coco_classes.txt")}
    return registry.load("detectors", "onnx-yolox", {**options, "classes": ["apple"], "tiles": tiles})


def labelled_apples(images: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """(RGB image, xyxy of the labelled apples) of every photo of a YOLO-labelled folder."""
    photos = []
    for jpg in sorted(images.glob("*.jpg")):
        rgb = cv2.cvtColor(cv2.imread(str(jpg)), cv2.COLOR_BGR2RGB)
        h, w = rgb.shape[:2]
        labels = np.loadtxt(jpg.with_suffix(".txt"), ndmin=2)
        cx, cy, bw, bh = labels[:, 1] * w, labels[:, 2] * h, labels[:, 3] * w, labels[:, 4] * h
        photos.append((rgb, np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], axis=1)))
    return photos


def mosaic(photos: list[tuple[np.ndarray, np.ndarray]], w: int = 1920, h: int = 1080):
    """The small photos side by side at native resolution in a grey 1920x1080 frame: small fruit in a large frame."""
    canvas, boxes, x, y, row = np.full((h, w, 3), 114, np.uint8), [], 0, 0, 0
    for rgb, gt in photos:
        ph, pw = rgb.shape[:2]
        if max(ph, pw) > 416:
            continue
        if x + pw > w:
            x, y, row = 0, y + row, 0
        if y + ph > h:
            break
        canvas[y : y + ph, x : x + pw] = rgb
        boxes.append(gt + [x, y, x, y])
        x, row = x + pw, max(row, ph)
    return canvas, np.concatenate(boxes)


def recall_and_time(detector, photos) -> tuple[float, float]:
    """Recall at IoU 0.5 over all labelled apples, and the mean detect time per image in seconds."""
    import time

    from fieldsize.geometry import box_iou

    found = total = 0
    seconds = 0.0
    for rgb, gt in photos:
        frame = make_frame(rgb, intrinsics=make_intrinsics(rgb.shape[1], rgb.shape[0], 500.0))
        start = time.perf_counter()
        det = detector.detect(frame)
        seconds += time.perf_counter() - start
        if len(det):
            found += int((box_iou(gt, det.xyxy).max(axis=1) >= 0.5).sum())
        total += len(gt)
    return found / total, seconds / len(photos)


def test_tiles_off_changes_nothing(shared_data):
    detector = yolox_apples(shared_data / "models", "off")
    for name in ["coco_val_fruit/000000006614.jpg", "apples_labelled/pexels-photo-206959*.jpg"]:
        paths = sorted((shared_data / "images").glob(name))
        frame = photo_frame(paths[0])
        # the pipeline as it was before tiles: one letterbox, decode, filters, NMS, back to the frame
        blob, box = detector._preprocess(frame.color)
        xyxy, score, class_id = detector._decode(detector.model.run(blob))
        keep = (score >= 0.25) & (class_id == 47)
        best = _onnx.nms(xyxy[keep], score[keep], class_id[keep], 0.45, max_detections=300)
        xyxy, score, class_id = xyxy[keep][best], score[keep][best], class_id[keep][best]
        before = detector._detections(box.to_original(xyxy), score, class_id, frame.shape)
        for tiles in ["off", "auto"] if max(frame.shape) <= 1.5 * 416 else ["off"]:  # auto leaves small frames whole
            now = yolox_apples(shared_data / "models", tiles).detect(frame)
            np.testing.assert_array_equal(now.xyxy, before.xyxy)
            np.testing.assert_array_equal(now.confidence, before.confidence)
            np.testing.assert_array_equal(now.flags, before.flags)


def test_a_fruit_larger_than_a_tile_comes_out_once(shared_data):
    rgb, gt = labelled_apples(shared_data / "images/apples_labelled")[0]  # 1280x820, one apple of about 550x490 px
    assert rgb.shape[:2] == (820, 1280) and len(gt) == 1
    frame = make_frame(rgb, intrinsics=make_intrinsics(1280, 820, 500.0))
    det = yolox_apples(shared_data / "models", "auto").detect(frame)
    assert len(det) == 1
    from fieldsize.geometry import box_iou

    assert box_iou(gt, det.xyxy)[0, 0] >= 0.5


def test_tiles_do_not_lose_recall_on_labelled_apples(shared_data):
    """YOLOX-Nano recall at IoU 0.5 with tiles off and auto: on the labelled photos as they are (mostly
    smaller than the 416 px input, so auto tiles only the two large ones) and on a 1920x1080 mosaic of
    the small ones at native resolution, where an apple is 10-30 px at model scale untiled."""
    photos = labelled_apples(shared_data / "images/apples_labelled")
    sets = {"photos": photos, "mosaic 1920x1080": [mosaic(photos)]}
    for what, images in sets.items():
        off, off_s = recall_and_time(yolox_apples(shared_data / "models", "off"), images)
        auto, auto_s = recall_and_time(yolox_apples(shared_data / "models", "auto"), images)
        n = sum(len(gt) for _, gt in images)
        print(f"\n{what}: {len(images)} images, {n} apples; recall off {off:.3f} ({off_s * 1000:.0f} ms/image), "
              f"auto {auto:.3f} ({auto_s * 1000:.0f} ms/image)")
        assert auto >= off, what
        if what.startswith("mosaic"):
            assert auto > off  # the point of tiles: small fruit in a large frame
