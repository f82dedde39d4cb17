"""synth -> real .db3 -> survey -> CSV and .rrd read back -> compared with the ground truth."""

import json

import numpy as np
import pytest

from fieldsize.evaluate import Score, read_truth, score_frame
from fieldsize.sinks import read_detections_csv, read_rrd_summary
from fieldsize.survey import survey

LAB_FRAMES = 6
LAB_FRUIT = 7


@pytest.fixture(scope="module")
def lab_run(lab_recording, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(out))
        stats, outputs = survey(str(lab_recording), "tomato-d435", out / "lab")
    return stats, outputs, lab_recording


def _score(rows, truth):
    score = Score()
    for frame, t in truth.items():
        mine = [r for r in rows if r["frame"] == frame]
        xyxy = np.array([[r["x1"], r["y1"], r["x2"], r["y2"]] for r in mine], float).reshape(-1, 4)
        values = {q: np.array([r[q] for r in mine], float) for q in ("x_mm", "y_mm", "z_mm", "height_mm", "width_mm")}
        score_frame(score, xyxy, values, t["xyxy"], t)
    return score


def test_every_frame_and_fruit_is_measured(lab_run):
    stats, outputs, recording = lab_run
    assert stats.frames == LAB_FRAMES
    rows = read_detections_csv(outputs.detections_csv)
    truth = read_truth(recording.with_suffix(".truth.csv"))
    assert sorted(truth) == list(range(LAB_FRAMES))
    score = _score(rows, truth)
    assert score.truths == LAB_FRAMES * LAB_FRUIT
    assert score.location_rate == 1.0 and score.false_positives == 0


def test_lab_accuracy_of_the_default_profile(lab_run):
    _, outputs, recording = lab_run
    score = _score(read_detections_csv(outputs.detections_csv), read_truth(recording.with_suffix(".truth.csv")))
    # Seed 000's method reports the fruit's front surface as its Z, so Z is short by about a radius
    # (25-40 mm for these fruit); X and Y shrink with it. Sizes come from that nearer depth too.
    assert -45 < score.bias("z_mm") < -15
    assert score.rmse("height_mm") < 5.0 and score.rmse("width_mm") < 6.0
    assert score.rmse("x_mm") < 10.0 and score.rmse("y_mm") < 10.0


def test_recording_reads_back_with_the_same_numbers(lab_run):
    stats, outputs, _ = lab_run
    summary = read_rrd_summary(outputs.recording)
    rows = read_detections_csv(outputs.detections_csv)
    assert summary["frames"] == LAB_FRAMES
    per_frame = [sum(1 for r in rows if r["frame"] == f) for f in range(LAB_FRAMES)]
    assert summary["detections_per_frame"] == per_frame
    assert summary["camera"]["width"] == 640 and summary["camera"]["height"] == 480
    logged = np.array(summary["per_detection"]["width_mm"], float)
    np.testing.assert_allclose(np.sort(logged), np.sort([r["width_mm"] for r in rows]), atol=0.01)


def test_manifest_describes_the_run(lab_run):
    stats, outputs, recording = lab_run
    manifest = json.loads(outputs.manifest.read_text())
    assert manifest["status"] == "complete"
    assert manifest["frames"] == LAB_FRAMES and manifest["detections"] == stats.detections
    assert manifest["input"]["sha256"] and manifest["input"]["size_bytes"] == recording.stat().st_size
    assert manifest["profile"]["name"] == "tomato-d435"
    assert manifest["plugins"]["sizer"]["name"] == "depth-contour"
    assert manifest["software"]["pyrealsense2"] and manifest["software"]["rerun"]
    assert manifest["end_time"] >= manifest["start_time"]


def test_interrupt_keeps_everything_measured(lab_recording, tmp_path):
    def stop_after_three(result, stats):
        if stats.frames == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        survey(str(lab_recording), "tomato-d435", tmp_path / "run", on_frame=stop_after_three)
    rows = read_detections_csv(tmp_path / "run" / "detections.csv")
    assert {r["frame"] for r in rows} == {0, 1, 2}
    assert read_rrd_summary(tmp_path / "run" / "recording.rrd")["frames"] == 3
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["status"] == "interrupted" and manifest["frames"] == 3
