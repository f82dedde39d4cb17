"""The CLI as a user meets it: thin commands, one-line errors, non-zero exits, no tracebacks."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import assert_one_line_error
from fieldsize.cli.app import app
from fieldsize.sources.rs_writer import RealSenseWriter
from fieldsize.types import CameraIntrinsics, Extrinsics

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_version_and_help():
    assert invoke("--version").output.startswith("fieldsize ")
    result = invoke("--help")
    assert result.exit_code == 0
    for command in ("survey", "synth", "record", "plugins", "bench"):
        assert command in result.output


def test_plugins_list_and_show():
    listed = invoke("plugins", "list")
    assert listed.exit_code == 0
    for name in ("color", "center-point", "bbox-median", "kmeans-planar", "bbox-thin-lens", "depth-contour"):
        assert name in listed.output
    shown = invoke("plugins", "show", "kmeans-planar")
    assert shown.exit_code == 0 and "front_glass_offset_mm" in shown.output
    assert_one_line_error(invoke("plugins", "show", "laser-tape"), "unknown plugin 'laser-tape'")


def test_survey_writes_csv_recording_and_manifest(lab_recording, tmp_path):
    out = tmp_path / "run"
    result = invoke("survey", lab_recording, "--out", out, "--quiet")
    assert result.exit_code == 0, result.output
    assert "survey summary" in result.output
    rows = (out / "detections.csv").read_text().splitlines()
    header = rows[0].split(",")
    for column in ("frame", "timestamp_s", "class_name", "confidence", "x1", "y1", "x2", "y2", "x_mm", "y_mm",
                   "z_mm", "height_mm", "width_mm", "depth_valid_fraction", "flags"):
        assert column in header
    frames = {int(r.split(",")[0]) for r in rows[1:]}
    assert frames == set(range(6))
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "complete" and manifest["frames"] == 6
    assert manifest["plugins"]["sampler"]["name"] == "spheroid-cap"
    assert (out / "recording.rrd").stat().st_size > 10_000


@pytest.fixture
def profile_dir(tmp_path, monkeypatch):
    d = tmp_path / "profiles"
    d.mkdir()
    monkeypatch.setenv("FIELDSIZE_PROFILE_PATH", str(d))
    return d


GOOD_PROFILE = "detector: {name: color}\nsampler: {name: kmeans-planar}\nsizer: {name: depth-contour}\n"


def test_malformed_profile(lab_recording, tmp_path, profile_dir):
    (profile_dir / "broken.yaml").write_text("detector: {name: color\nsampler: [")
    assert_one_line_error(invoke("survey", lab_recording, "-p", "broken", "-o", tmp_path / "o"), "malformed YAML")


def test_unknown_plugin(lab_recording, tmp_path, profile_dir):
    (profile_dir / "p.yaml").write_text(GOOD_PROFILE.replace("kmeans-planar", "laser-tape"))
    assert_one_line_error(
        invoke("survey", lab_recording, "-p", "p", "-o", tmp_path / "o"),
        "unknown sampler 'laser-tape'", "kmeans-planar",
    )


def test_bad_option(lab_recording, tmp_path, profile_dir):
    (profile_dir / "p.yaml").write_text(GOOD_PROFILE.replace("kmeans-planar}", "kmeans-planar, options: {k: 0}}"))
    assert_one_line_error(invoke("survey", lab_recording, "-p", "p", "-o", tmp_path / "o"), "sampler.options.k")


def test_unknown_profile(lab_recording, tmp_path):
    assert_one_line_error(invoke("survey", lab_recording, "-p", "nope", "-o", tmp_path / "o"), "unknown profile")


def test_missing_input(tmp_path):
    assert_one_line_error(invoke("survey", tmp_path / "nothing.db3", "-o", tmp_path / "o"), "not found")


def test_file_that_is_no_recording(tmp_path):
    fake = tmp_path / "notes.db3"
    fake.write_bytes(b"these are my field notes, not a recording\n" * 100)
    assert_one_line_error(invoke("survey", fake, "-o", tmp_path / "o"), str(fake))


def test_truncated_recording(lab_recording, tmp_path):
    cut = tmp_path / "cut.db3"
    data = lab_recording.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    result = invoke("survey", cut, "-o", tmp_path / "o", "--quiet")
    assert_one_line_error(result, "trunc")


def test_all_zero_depth(tmp_path):
    intr = CameraIntrinsics(640, 480, 615.0, 615.0, 320.0, 240.0)
    path = tmp_path / "nodepth.db3"
    color = np.zeros((480, 640, 3), np.uint8)
    color[200:280, 280:360] = (200, 30, 20)  # a red blob the colour detector finds
    with RealSenseWriter(path, intr, intr, Extrinsics.identity()) as w:
        for _ in range(4):
            w.write(color, np.zeros((480, 640), np.uint16))
    out = tmp_path / "o"
    assert_one_line_error(invoke("survey", path, "-o", out, "--quiet"), "depth is empty", "4 frames")
    # What was measured is kept: the detections are there, flagged as without depth.
    rows = (out / "detections.csv").read_text().splitlines()[1:]
    assert len(rows) == 4 and all("no_depth" in r for r in rows)
    assert json.loads((out / "manifest.json").read_text())["status"].startswith("failed: depth is empty")


def test_record_without_camera(tmp_path):
    assert_one_line_error(invoke("record", "--out", tmp_path / "r.db3", "--frames", "3"), "no RealSense camera")


def test_live_survey_without_camera(tmp_path):
    assert_one_line_error(invoke("survey", "live", "-o", tmp_path / "o"), "no RealSense camera")


def test_calibration_gate_warns_or_refuses(lab_recording, tmp_path, profile_dir):
    gate = "calibration: {file: no-such-calibration.yaml, max_age_days: 30, on_problem: %s}\n"
    (profile_dir / "warn.yaml").write_text(GOOD_PROFILE + gate % "warn")
    result = invoke("survey", lab_recording, "-p", "warn", "-o", tmp_path / "w", "--quiet", "--max-frames", "1")
    assert result.exit_code == 0, result.output
    assert "warning:" in result.output and "no-such-calibration.yaml" in result.output
    (profile_dir / "refuse.yaml").write_text(GOOD_PROFILE + gate % "refuse")
    assert_one_line_error(
        invoke("survey", lab_recording, "-p", "refuse", "-o", tmp_path / "r", "--quiet"), "no-such-calibration.yaml"
    )
