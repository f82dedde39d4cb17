"""`fieldsize bench onnx`: each ONNX model timed whole and in tiles, on a small and a large frame. The
test checks what is timed and reported (plugins, passes, rows), never how long it took."""

from __future__ import annotations

from pathlib import Path

import pytest

from fieldsize.bench.onnx_speed import markdown, model_plugin, run_onnx_speed, bench_frame


def _model(shared_data: Path, folder: str, name: str) -> Path:
    path = shared_data / "models" / folder / name
    if not path.is_file():
        pytest.skip(f"{path} not found (see shared/data/PROVENANCE.md)")
    return path


def test_each_model_is_built_by_the_plugin_that_reads_its_layout(shared_data):
    assert model_plugin(_model(shared_data, "yolox_nano", "yolox_nano.onnx")) == "onnx-yolox"
    assert model_plugin(_model(shared_data, "yolov8n_seg_int8", "yolov8n-seg_int8.onnx")) == "onnx-yolo-seg"


def test_a_large_frame_is_timed_in_tiles_and_whole(shared_data):
    model = _model(shared_data, "yolox_nano", "yolox_nano.onnx")
    photos = sorted((shared_data / "images" / "coco_val_fruit").glob("*.jpg"))[:2]
    timings, notes = run_onnx_speed([model], photos, repeats=1)
    assert not notes
    by = {(t.frame_wh, t.tiles): t for t in timings}
    assert set(by) == {((640, 480), "off"), ((640, 480), "auto"), ((1920, 1080), "off"), ((1920, 1080), "auto")}
    assert all(t.input_hw == (416, 416) and t.ms > 0 for t in timings)
    assert by[((1920, 1080), "off")].passes == 1
    assert by[((1920, 1080), "auto")].passes > by[((640, 480), "auto")].passes > 1
    report = markdown(timings, notes, photos, 1, "fieldsize bench onnx MODELS")
    assert report.count("| yolox_nano.onnx | onnx-yolox | 416 x 416 |") == 4


def test_a_model_without_tiles_is_noted_not_timed_in_tiles(shared_data):
    model = _model(shared_data, "yolov8n_seg_int8", "yolov8n-seg_int8.onnx")
    timings, notes = run_onnx_speed([model], [], repeats=1)
    assert {t.tiles for t in timings} == {"off"}
    assert len(notes) == 1 and "tiles auto" in notes[0]


def test_the_bench_frame_holds_the_photos_or_a_texture(shared_data):
    photos = sorted((shared_data / "images" / "coco_val_fruit").glob("*.jpg"))[:1]
    with_photo, texture = bench_frame(640, 480, photos), bench_frame(640, 480, [])
    assert with_photo.color.shape == texture.color.shape == (480, 640, 3)
    assert (with_photo.color != texture.color).any()


def test_the_command_reports_each_model_and_names_a_missing_one(shared_data, tmp_path):
    from typer.testing import CliRunner

    from conftest import assert_one_line_error
    from fieldsize.cli.app import app

    runner = CliRunner()
    missing = runner.invoke(app, ["bench", "onnx", str(tmp_path / "nosuch.onnx")])
    assert_one_line_error(missing, "model not found", "nosuch.onnx")
    folder = _model(shared_data, "yolox_nano", "yolox_nano.onnx").parent
    report = tmp_path / "onnx.md"
    result = runner.invoke(app, ["bench", "onnx", str(folder), "-r", "1", "--write", str(report)])
    assert result.exit_code == 0, result.output
    assert report.read_text().count("| yolox_nano.onnx |") == 4
