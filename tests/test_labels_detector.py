"""The `labels` detector: YOLO, COCO, Pascal VOC and CSV annotations as detections, matched to frames by stem."""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from conftest import make_frame, make_intrinsics

from fieldsize import registry
from fieldsize.errors import ConfigError, SourceError
from fieldsize.sinks import read_detections_csv
from fieldsize.survey import survey
from fieldsize.types import Flag, Frame
from fieldsize_builtin.detectors._labels.raster import polygon_mask
from fieldsize_builtin.detectors.labels import LabelsDetector

W, H = 64, 48
INTR = make_intrinsics(W, H)


def frame(name: str | None = "img", index: int = 0, intrinsics=INTR) -> Frame:
    return dataclasses.replace(make_frame(intrinsics=intrinsics, index=index), name=name)


def detector(path: Path, **options) -> LabelsDetector:
    return registry.load("detectors", "labels", {"path": str(path), **options})


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def centres_inside(vertices: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Brute force: pixels whose centre lies strictly inside a convex counter-clockwise polygon."""
    v, u = np.mgrid[0 : shape[0], 0 : shape[1]] + 0.5
    inside = np.ones(shape, bool)
    for (x0, y0), (x1, y1) in zip(vertices, np.roll(vertices, -1, axis=0)):
        inside &= (x1 - x0) * (v - y0) - (y1 - y0) * (u - x0) > 0
    return inside


# ---------------------------------------------------------------- formats, pixel-exact


def test_yolo_boxes_are_the_normalised_boxes_in_pixels(tmp_path):
    write(tmp_path / "labels" / "img.txt", "0 0.5 0.5 0.25 0.5\n\n1 0.125 0.25 0.125 0.25 0.8\n")
    det = detector(tmp_path / "labels", class_names=["apple", "pear"]).detect(frame())
    np.testing.assert_array_equal(det.xyxy, [[24, 12, 40, 36], [4, 6, 12, 18]])
    assert det.class_id.tolist() == [0, 1] and det.class_name.tolist() == ["apple", "pear"]
    assert det.confidence.tolist() == [1.0, 0.8]  # a trailing confidence (Ultralytics save_conf) is read
    assert det.mask is None and det.flags.tolist() == [0, 0]


def test_yolo_polygons_are_masks_and_boxes_without_one_are_filled(tmp_path):
    # A rectangle from x 16 to 32, y 12 to 24 (pixel edges), a triangle, and a plain box in one frame.
    rectangle = "0 0.25 0.25 0.5 0.25 0.5 0.5 0.25 0.5"
    triangle = np.array([[40.3, 30.2], [60.7, 33.9], [47.1, 46.6]])
    tri = " ".join(f"{x / W} {y / H}" for x, y in triangle)
    write(tmp_path / "img.txt", f"{rectangle}\n0 {tri}\n0 0.0625 0.125 0.0625 0.125\n")
    det = detector(tmp_path / "img.txt").detect(frame())
    assert det.mask is not None and det.mask.shape == (3, H, W)
    expected = np.zeros((H, W), bool)
    expected[12:24, 16:32] = True
    np.testing.assert_array_equal(det.mask[0], expected)
    np.testing.assert_array_equal(det.xyxy[0], [16, 12, 32, 24])
    np.testing.assert_array_equal(det.mask[1], centres_inside(triangle, (H, W)))
    np.testing.assert_allclose(det.xyxy[1], [40.3, 30.2, 60.7, 46.6])
    box = np.zeros((H, W), bool)
    box[3:9, 2:6] = True  # the box [2, 3, 6, 9]: the pixels whose centres it holds
    np.testing.assert_array_equal(det.mask[2], box)
    assert det.class_name.tolist() == ["class0"] * 3  # no names anywhere


def test_polygon_masks_of_neighbours_share_no_pixel():
    left = polygon_mask(np.array([[10.0, 10], [20, 10], [20, 20], [10, 20]]), (30, 30))
    right = polygon_mask(np.array([[20.0, 10], [30, 10], [30, 20], [20, 20]]), (30, 30))
    assert left.sum() == right.sum() == 100 and not (left & right).any()
    clipped = polygon_mask(np.array([[-5.0, -5], [5, -5], [5, 5], [-5, 5]]), (30, 30))
    assert clipped.sum() == 25 and clipped[:5, :5].all()


def test_coco_boxes_polygons_categories_and_scores(tmp_path):
    coco = {
        "images": [
            {"id": 1, "file_name": "train/img.jpg", "width": W, "height": H},
            {"id": 2, "file_name": "empty.png", "width": W, "height": H},
        ],
        "categories": [{"id": 53, "name": "apple"}, {"id": 7, "name": "pear"}],
        "annotations": [
            {"id": 10, "image_id": 1, "category_id": 53, "bbox": [10, 5, 20, 10]},
            {"id": 11, "image_id": 1, "category_id": 7, "bbox": [40, 20, 10, 10], "score": 0.5,
             "segmentation": [[40, 20, 50, 20, 50, 30, 40, 30]]},
            {"id": 12, "image_id": 1, "category_id": 7, "bbox": [0, 0, 64, 48], "iscrowd": 1,
             "segmentation": {"counts": [0, 3072], "size": [H, W]}},
        ],
    }
    path = write(tmp_path / "instances.json", json.dumps(coco))
    labels = detector(path, missing="error")
    det = labels.detect(frame("img"))
    np.testing.assert_array_equal(det.xyxy, [[10, 5, 30, 15], [40, 20, 50, 30]])
    assert det.class_id.tolist() == [53, 7] and det.class_name.tolist() == ["apple", "pear"]
    assert det.confidence.tolist() == [1.0, 0.5]
    assert det.mask is not None
    np.testing.assert_array_equal(np.argwhere(det.mask[1]).min(0), [20, 40])
    np.testing.assert_array_equal(np.argwhere(det.mask[1]).max(0), [29, 49])
    assert det.mask[0].sum() == 200 and det.mask[0][5:15, 10:30].all()  # no polygon: the box filled
    assert len(labels.detect(frame("empty"))) == 0  # listed without annotations: labelled, nothing on it


def test_voc_boxes_are_one_based_inclusive(tmp_path):
    xml = """<annotation><filename>img.jpg</filename><size><width>64</width><height>48</height></size>
      <object><name>pear</name><bndbox><xmin>11</xmin><ymin>6</ymin><xmax>30</xmax><ymax>15</ymax></bndbox></object>
      <object><name>apple</name><bndbox><xmin>1</xmin><ymin>1</ymin><xmax>64</xmax><ymax>48</ymax></bndbox></object>
    </annotation>"""
    write(tmp_path / "voc" / "img.xml", xml)
    det = detector(tmp_path / "voc").detect(frame())
    np.testing.assert_array_equal(det.xyxy, [[10, 5, 30, 15], [0, 0, 64, 48]])
    assert det.class_name.tolist() == ["pear", "apple"]
    assert det.class_id.tolist() == [1, 0]  # names without ids: numbered alphabetically
    assert det.flags.tolist() == [0, int(Flag.EDGE_CUT)]
    det = detector(tmp_path / "voc", class_names=["pear"]).detect(frame())
    assert det.class_id.tolist() == [0, 1]  # class_names first, the others after them


def test_csv_boxes_classes_confidence_and_images_without_fruit(tmp_path):
    path = write(tmp_path / "boxes.csv", "image,x,y,w,h,class_name,confidence,note\n"
                 "img.png,10,5,20,10,apple,0.9,big\n"
                 "img.png,40.5,20,10,10,,,\n"
                 "nothing.png,,,,,,,\n")
    labels = detector(path, missing="error", class_names=["apple"])
    det = labels.detect(frame())
    np.testing.assert_array_equal(det.xyxy, [[10, 5, 30, 15], [40.5, 20, 50.5, 30]])
    assert det.class_name.tolist() == ["apple", "apple"] and det.confidence.tolist() == [0.9, 1.0]
    assert len(labels.detect(frame("nothing"))) == 0


# ---------------------------------------------------------------- format detection, classes, matching


def test_auto_format_from_the_files(tmp_path):
    write(tmp_path / "yolo" / "img.txt", "0 0.5 0.5 0.25 0.25\n")
    write(tmp_path / "yolo" / "classes.txt", "apple\n")
    write(tmp_path / "voc" / "img.xml", "<annotation></annotation>")
    write(tmp_path / "coco" / "all.json", json.dumps({"images": [], "annotations": []}))
    write(tmp_path / "table" / "all.csv", "image,x,y,w,h\n")
    assert [detector(tmp_path / f).format for f in ("yolo", "voc", "coco", "table")] == ["yolo", "voc", "coco", "csv"]
    assert detector(tmp_path / "table" / "all.csv").format == "csv"
    write(tmp_path / "yolo" / "other.xml", "<annotation></annotation>")
    with pytest.raises(ConfigError, match="both YOLO .txt and VOC .xml files: set format"):
        detector(tmp_path / "yolo")
    assert detector(tmp_path / "yolo", format="voc").format == "voc"
    (tmp_path / "nothing").mkdir()
    with pytest.raises(ConfigError, match="no label files in"):
        detector(tmp_path / "nothing")


def test_yolo_class_names_from_classes_txt_or_data_yaml_above_the_labels(tmp_path):
    write(tmp_path / "set" / "data.yaml", yaml.safe_dump({"names": {0: "apple", 1: "pear"}}))
    write(tmp_path / "set" / "train" / "labels" / "img.txt", "1 0.5 0.5 0.25 0.25\n")
    assert detector(tmp_path / "set" / "train" / "labels").detect(frame()).class_name.tolist() == ["pear"]
    write(tmp_path / "set" / "train" / "labels" / "classes.txt", "0 apple\n")  # the nearer file wins
    with pytest.raises(ConfigError, match=r"img.txt line 1: class id 1 has no name \(1 class names in .*classes.txt\)"):
        detector(tmp_path / "set" / "train" / "labels")


def test_classes_keeps_only_those_names(tmp_path):
    write(tmp_path / "img.txt", "0 0.5 0.5 0.25 0.25\n1 0.2 0.2 0.1 0.1\n0 0.8 0.8 0.1 0.1\n")
    det = detector(tmp_path, class_names=["apple", "leaf"], classes=["apple"]).detect(frame())
    assert det.class_name.tolist() == ["apple", "apple"] and det.class_id.tolist() == [0, 0]
    with pytest.raises(ConfigError, match=r"^detector.options.classes: no label has class 'aple' \(did you mean 'apple'"):
        detector(tmp_path, class_names=["apple", "leaf"], classes=["aple"])


def test_missing_labels_give_no_detections_or_an_error(tmp_path, caplog):
    write(tmp_path / "img.txt", "0 0.5 0.5 0.25 0.25\n")
    labels = detector(tmp_path)
    with caplog.at_level(logging.WARNING, logger="fieldsize"):
        assert len(labels.detect(frame("other"))) == 0
        assert len(labels.detect(frame("another"))) == 0
    assert [r.getMessage() for r in caplog.records if "no labels for frame" in r.getMessage()] == [
        f"warning: labels: no labels for frame 'other' in {tmp_path}; frames without labels get no detections"
    ]  # once, not per frame
    with pytest.raises(SourceError, match=r"no labels for frame 'other' in .* \(missing: error\)"):
        detector(tmp_path, missing="error").detect(frame("other"))


def test_frames_without_a_name_match_labels_named_by_their_index(tmp_path):
    write(tmp_path / "000012.txt", "0 0.5 0.5 0.25 0.25\n")
    write(tmp_path / "3.txt", "0 0.25 0.25 0.25 0.25\n")
    labels = detector(tmp_path)
    assert len(labels.detect(frame(None, index=12))) == 1
    np.testing.assert_array_equal(labels.detect(frame(None, index=3)).xyxy, [[8, 6, 24, 18]])
    assert len(labels.detect(frame(None, index=4))) == 0
    assert len(labels.detect(frame("12"))) == 0  # a named frame matches its name only
    write(tmp_path / "12.txt", "")
    with pytest.raises(ConfigError, match="'000012' and '12' both label frame 12"):
        detector(tmp_path)


# ---------------------------------------------------------------- bad boxes and bad files


def test_boxes_are_clipped_and_bad_ones_skipped_with_a_warning(tmp_path, caplog):
    write(tmp_path / "img.txt", "0 0.0 0.5 0.25 0.5\n0 1.5 0.5 0.25 0.25\n0 0.5 0.5 0.0 0.25\n")
    with caplog.at_level(logging.WARNING, logger="fieldsize"):
        det = detector(tmp_path).detect(frame())
    np.testing.assert_array_equal(det.xyxy, [[0, 12, 8, 36]])
    assert det.flags.tolist() == [int(Flag.EDGE_CUT)]
    messages = [r.getMessage() for r in caplog.records]
    assert any("img.txt line 2: box [88.0, 18.0, 104.0, 30.0] lies outside the 64x48 image; skipped" in m
               for m in messages)
    assert any("img.txt line 3: box [32.0, 18.0, 32.0, 30.0] is degenerate; skipped" in m for m in messages)


@pytest.mark.parametrize(
    "name,text,where,problem",
    [
        ("img.txt", "0 0.5 0.5 0.2 0.2\n0 0.5 0.5\n", "img.txt line 2", "expected 'class cx cy w h'"),
        ("img.txt", "0 0.5 0.5 0.2 zero\n", "img.txt line 1", "value 5 must be a number, got 'zero'"),
        ("img.txt", "-1 0.5 0.5 0.2 0.2\n", "img.txt line 1", "the class id must be a whole number"),
        ("b.csv", "image,x,y,w,h\na.png,1,2,3,4\na.png,1,2,x,4\n", "b.csv line 3", "w must be a number, got 'x'"),
        ("b.csv", "image,x,y,width,h\n", "b.csv line 1", "no column w"),
        ("c.json", '{"images": [],\n "annotations": [}', "c.json line 2", "not valid JSON"),
        ("c.json", json.dumps({"images": [{"id": 1, "file_name": "a.jpg"}],
                               "annotations": [{"image_id": 1, "category_id": 1, "bbox": [1, 2]}]}),
         "c.json, annotations[0]", "bbox must be [x, y, w, h]"),
        ("d.xml", "<annotation>\n<object><name>a</name></object>\n</annotation>", "d.xml, object 1", "no <bndbox>"),
        ("d.xml", "<annotation>\n<object>\n</annotation>", "d.xml line 3", "not valid XML"),
    ],
)
def test_a_malformed_file_is_one_line_naming_the_file_and_line(tmp_path, name, text, where, problem):
    path = write(tmp_path / name, text)
    with pytest.raises(ConfigError) as err:
        detector(path)
    message = str(err.value)
    assert message.startswith(f"detector.options.path: {tmp_path / where}: "), message
    assert problem in message and "\n" not in message


def test_a_missing_path_is_a_profile_error(tmp_path):
    with pytest.raises(ConfigError, match=r"^detector.options.path: labels not found: .*nowhere"):
        detector(tmp_path / "nowhere")


def test_labels_made_for_another_image_size_stop_the_frame(tmp_path):
    write(tmp_path / "img.xml", "<annotation><size><width>640</width><height>480</height></size></annotation>")
    with pytest.raises(SourceError, match="are for a 640x480 image; the frame is 64x48"):
        detector(tmp_path).detect(frame())


def test_options_are_described():
    for name, info in LabelsDetector.Config.model_fields.items():
        assert info.description, name


# ---------------------------------------------------------------- real labelled photos


def test_every_real_yolo_label_file_gives_boxes_inside_its_image(shared_data):
    folder = shared_data / "images" / "apples_labelled"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found (see shared/data/PROVENANCE.md)")
    labels = detector(folder, missing="error")
    assert labels.format == "yolo"
    label_files = sorted(p for p in folder.glob("*.txt") if p.name != "classes.txt")
    assert label_files
    for label_file in label_files:
        (image_path,) = folder.glob(f"{label_file.stem}.jp*g")
        h, w = cv2.imread(str(image_path)).shape[:2]
        det = labels.detect(frame(label_file.stem, intrinsics=make_intrinsics(w, h)))
        lines = [line for line in label_file.read_text().splitlines() if line.strip()]
        assert len(det) == len(lines) > 0, label_file.name
        assert set(det.class_name) == {"apple"}  # classes.txt: "0 apple"
        assert (det.xyxy >= 0).all() and (det.xyxy[:, [0, 2]] <= w).all() and (det.xyxy[:, [1, 3]] <= h).all()
        assert (det.wh > 1).all()


# ---------------------------------------------------------------- a survey of a folder input


def test_survey_of_a_folder_with_yolo_labels_reports_the_labelled_boxes(tmp_path):
    intr = make_intrinsics(160, 120, fx=150.0)
    folder = tmp_path / "row"
    for sub in ("color", "depth"):
        (folder / sub).mkdir(parents=True)
    for stem in ("000000", "000001"):
        cv2.imwrite(str(folder / "color" / f"{stem}.png"), np.full((120, 160, 3), 90, np.uint8))
        cv2.imwrite(str(folder / "depth" / f"{stem}.png"), np.full((120, 160), 600, np.uint16))
    (folder / "camera.yaml").write_text(yaml.safe_dump(
        {"color": intr.to_dict(), "depth_scale": 0.001, "depth_registered": True}))
    labels = tmp_path / "labels"
    write(labels / "000000.txt", "0 0.25 0.5 0.125 0.25\n0 0.75 0.5 0.25 0.5\n")  # [30 45 50 75], [100 30 140 90]
    write(labels / "000001.txt", "0 0.5 0.25 0.25 0.25\n")  # [60 15 100 45]
    profile = write(tmp_path / "labelled.yaml", yaml.safe_dump({
        "name": "labelled",
        "detector": {"name": "labels", "options": {"path": str(labels), "class_names": ["apple"]}},
        "sampler": {"name": "bbox-median"},
        "sizer": {"name": "bbox-thin-lens"},
        "recording": {"rerun": False},
    }))
    stats, outputs = survey(str(folder), str(profile), tmp_path / "run", rerun=False)
    assert stats.frames == 2
    rows = read_detections_csv(outputs.detections_csv)
    boxes = [(r["frame"], r["class_name"], [r["x1"], r["y1"], r["x2"], r["y2"]]) for r in rows]
    assert boxes == [
        (0, "apple", [30, 45, 50, 75]),
        (0, "apple", [100, 30, 140, 90]),
        (1, "apple", [60, 15, 100, 45]),
    ]
    # bbox-thin-lens at 600 mm with fx 150: 20 px wide is 80 mm
    assert rows[0]["width_mm"] == pytest.approx(80.0, abs=0.5) and rows[0]["height_mm"] == pytest.approx(120.0, abs=0.5)
