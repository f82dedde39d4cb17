"""synth -> real .db3 -> survey -> CSV and .rrd read back -> compared with the ground truth."""

import json
import shutil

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
    # fieldsize's own methods: centre and size within about 2 mm of the truth at 300-800 mm.
    for q in ("x_mm", "y_mm", "z_mm", "height_mm", "width_mm"):
        assert score.rmse(q) < 2.5, (q, score.rmse(q))
    assert abs(score.bias("z_mm")) < 1.5


def test_seed_000_profile_reproduces_the_papers_front_surface_z(lab_recording, tmp_path):
    _, outputs = survey(str(lab_recording), "tomato-d435-seed000", tmp_path / "seed000")
    score = _score(read_detections_csv(outputs.detections_csv), read_truth(lab_recording.with_suffix(".truth.csv")))
    # Seed 000 reports the fruit's front surface as its Z, so Z is short by about a radius
    # (25-40 mm for these fruit); sizes come from that nearer depth too.
    assert -45 < score.bias("z_mm") < -15
    assert score.rmse("height_mm") < 5.0 and score.rmse("width_mm") < 6.0


def test_mass_column_follows_the_profile_model(lab_run):
    _, outputs, _ = lab_run
    rows = read_detections_csv(outputs.detections_csv)
    for r in rows:  # tomato-d435: M = 0.52 * L * W^2 (g, cm), L the height
        assert r["mass_g"] == pytest.approx(0.52 * (r["height_mm"] / 10) * (r["width_mm"] / 10) ** 2, abs=0.1)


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
    assert manifest["plugins"]["sizer"]["name"] == "surface-corrected"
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


def _write_folder(folder, frames, intr, depth_scale):
    import cv2
    import yaml

    (folder / "color").mkdir(parents=True)
    (folder / "depth").mkdir()
    for f in frames:
        cv2.imwrite(str(folder / "color" / f"{f.index:06d}.png"), cv2.cvtColor(f.color, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(folder / "depth" / f"{f.index:06d}.png"), f.depth)
    camera = {"color": intr.to_dict(), "depth_scale": depth_scale, "depth_registered": True}
    (folder / "camera.yaml").write_text(yaml.safe_dump(camera))


def test_folder_input_measures_like_the_recording(lab_run, tmp_path):
    from fieldsize.sources import open_source

    _, outputs, recording = lab_run
    with open_source(str(recording)) as source:
        frames = list(source)
    _write_folder(tmp_path / "frames", frames, frames[0].intrinsics, frames[0].depth_scale)
    _, folder_outputs = survey(str(tmp_path / "frames"), "tomato-d435", tmp_path / "run")
    mine = read_detections_csv(folder_outputs.detections_csv)
    theirs = read_detections_csv(outputs.detections_csv)
    assert len(mine) == len(theirs) == LAB_FRAMES * LAB_FRUIT
    key = lambda r: (r["frame"], r["x1"], r["y1"])  # noqa: E731
    for a, b in zip(sorted(mine, key=key), sorted(theirs, key=key)):
        for q in ("x_mm", "y_mm", "z_mm", "height_mm", "width_mm"):
            assert a[q] == pytest.approx(b[q], abs=0.01)


def test_mango_kinect_profile_on_a_real_kinect_frame(shared_data, tmp_path):
    import yaml

    tum = shared_data / "rgbd" / "tum_kinect1"
    folder = tmp_path / "tum"
    (folder / "color").mkdir(parents=True)
    (folder / "depth").mkdir()
    shutil.copy(tum / "TUM_color.png", folder / "color" / "000000.png")
    shutil.copy(tum / "TUM_depth.png", folder / "depth" / "000000.png")
    k = json.loads((tum / "camera_primesense.json").read_text())["intrinsic_matrix"]
    camera = {"color": {"width": 640, "height": 480, "fx": k[0], "fy": k[4], "cx": k[6], "cy": k[7]},
              "depth_scale": 0.0002, "depth_registered": True}
    (folder / "camera.yaml").write_text(yaml.safe_dump(camera))
    stats, outputs = survey(str(folder), "mango-kinect2", tmp_path / "run")
    manifest = json.loads(outputs.manifest.read_text())
    assert stats.frames == 1 and manifest["status"] == "complete"
    assert manifest["source"]["kind"] == "folder" and manifest["input"]["kind"] == "folder"
    # Whatever the colour detector takes for fruit in this office scene is located in 3D within the
    # Kinect's range, never at the 0 of a depth hole.
    for row in read_detections_csv(outputs.detections_csv):
        if np.isfinite(row["z_mm"]):
            assert 400 < row["z_mm"] < 6000
