"""depth-quality, distance and mount on synth walls and grounds; the calibration file and the survey's gate."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from fieldsize import synth
from fieldsize.calibrate.calibration_file import (
    Calibration,
    DepthCorrection,
    load_calibration,
    save_calibration,
    update_calibration,
)
from fieldsize.calibrate.depth_quality import check_depth_quality, frame_metrics
from fieldsize.calibrate.distance import (
    check_distance,
    measure_samples,
    parse_input,
    scene_planes,
)
from fieldsize.calibrate.gate import (
    CalibrationError,
    CalibrationGate,
    check_gate,
    correct_depth,
    corrected_frames,
)
from fieldsize.calibrate.mount import check_mount
from fieldsize.calibrate.plane import (
    fit_least_squares,
    fit_robust,
    parse_roi,
    ransac,
)
from fieldsize.cli.app import app
from fieldsize.errors import ConfigError, SourceError
from fieldsize.evaluate import Score, read_truth, score_frame
from fieldsize.sinks import read_detections_csv
from fieldsize.sources import open_source
from fieldsize.survey import survey
from fieldsize.synth.depth_model import DepthModel
from fieldsize.types import CameraIntrinsics, Frame

WALL_DISTANCES = (400.0, 600.0, 800.0, 1000.0, 1250.0, 1500.0, 2000.0)
DEPTH_FX = 385.4  # the synth D435's depth camera at 640x480
REPO = Path(__file__).resolve().parents[1]
needs_faults = pytest.mark.skipif(not hasattr(synth, "CameraFaults"),
                                  reason="fieldsize.synth.CameraFaults (cameras made wrong on purpose) not available")
needs_ground = pytest.mark.skipif(not hasattr(synth, "MountPose"),
                                  reason="fieldsize.synth.MountPose and the 'ground' scenario not available")


def _frames(recording: Path) -> list[Frame]:
    with open_source(str(recording)) as source:
        return list(source)


@pytest.fixture(scope="module")
def wall(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """All seven distances at tilt 0, 15 and 30 degrees (21 frames), the default D435-like noise."""
    folder = tmp_path_factory.mktemp("wall")
    return synth.generate("wall", folder / "wall.db3", frames=21, seed=5).recording


@pytest.fixture(scope="module")
def wall_frames(wall: Path) -> list[Frame]:
    return _frames(wall)


@pytest.fixture(scope="module")
def quiet_wall(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The seven distances without disparity noise: only the front-glass offset (4.2 mm) and rounding remain."""
    folder = tmp_path_factory.mktemp("quiet")
    model = replace(DepthModel(), subpixel_rms_px=0.0)
    return synth.generate("wall", folder / "quiet.db3", frames=7, seed=5, depth_model=model).recording


@pytest.fixture(scope="module")
def scale_fault_wall(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The seven distances seen by a camera whose depth reads 2% far."""
    folder = tmp_path_factory.mktemp("fault")
    faults = synth.CameraFaults(depth_scale=1.02)  # type: ignore[attr-defined]
    return synth.generate("wall", folder / "wall.db3", frames=7, seed=5, faults=faults).recording  # type: ignore[call-arg]


# --- plane fits -----------------------------------------------------------------------------------------


def test_robust_fit_ignores_outliers_that_pull_least_squares() -> None:
    rng = np.random.default_rng(0)
    xy = rng.uniform(-300, 300, (4000, 2))
    normal = np.array([0.2, -0.1, 1.0]) / np.linalg.norm([0.2, -0.1, 1.0])
    z = (900.0 - xy @ normal[:2]) / normal[2]
    points = np.column_stack([xy, z + rng.normal(0, 2.0, len(z))])
    points[:300, 2] -= 150.0  # flying pixels in front of the target
    lsq = fit_least_squares(points)
    robust, inliers = fit_robust(points)
    assert abs(lsq.offset_mm - 900.0) > 5.0
    assert robust.offset_mm == pytest.approx(900.0, abs=0.5)
    assert np.degrees(np.arccos(robust.normal @ normal)) < 0.1
    assert not inliers[:300].any() and inliers[300:].mean() > 0.98
    plane, near = ransac(points, 10.0, np.random.default_rng(1))
    assert plane.offset_mm == pytest.approx(900.0, abs=0.5) and near[300:].mean() > 0.99


def test_roi_parsing_is_checked() -> None:
    assert parse_roi("0.3,0.3,0.7,0.7") == (0.3, 0.3, 0.7, 0.7)
    with pytest.raises(SourceError, match="--roi"):
        parse_roi("0.7,0.3,0.3,0.7")


# --- depth-quality --------------------------------------------------------------------------------------


def test_plane_rms_and_subpixel_match_the_rendered_noise(wall_frames: list[Frame]) -> None:
    model = DepthModel()
    for frame, distance in zip(wall_frames[:7], WALL_DISTANCES):
        m = frame_metrics(frame)
        rendered = math.sqrt(float(model.noise_sigma_mm(distance, DEPTH_FX)) ** 2 + 1.0 / 12.0)  # + 1 mm rounding
        assert m["plane_rms_mm"] == pytest.approx(rendered, rel=0.10), distance
        assert m["subpixel_rms_px"] == pytest.approx(model.subpixel_rms_px, rel=0.10)
        assert m["fill_rate"] > 99.0 and m["tilt_deg"] < 0.5


def test_tilt_is_measured(wall_frames: list[Frame]) -> None:
    for frame, tilt in ((wall_frames[10], 15.0), (wall_frames[17], 30.0)):
        assert frame_metrics(frame)["tilt_deg"] == pytest.approx(tilt, abs=0.5)


@needs_faults
def test_depth_quality_report_passes_a_good_camera_and_fails_a_scale_error(wall_frames: list[Frame],
                                                                           tmp_path: Path) -> None:
    at_2m = [wall_frames[6]]
    report = check_depth_quality(at_2m, 2000.0, "wall")
    assert report.status == "pass", report.to_dict()
    for key in ("fill_rate", "plane_rms_mm", "subpixel_rms_px", "z_accuracy_pct", "tilt_deg", "status"):
        assert key in report.to_dict()
    assert abs(report.value("z_accuracy_pct")) < 1.0
    faults = synth.CameraFaults(depth_scale=1.05)  # type: ignore[attr-defined]
    bad_wall = synth.generate("wall", tmp_path / "bad.db3", frames=7, seed=5, faults=faults).recording  # type: ignore[call-arg]
    bad = check_depth_quality(_frames(bad_wall)[6:], 2000.0, "wall x1.05")
    # 5% far, less the front-glass offset and the alignment's bias: about 4.5% at 2 m, beyond the 4% limit.
    assert bad.value("z_accuracy_pct") == pytest.approx(4.5, abs=0.5) and bad.status == "fail"


# --- distance -------------------------------------------------------------------------------------------


def test_distance_recovers_the_front_glass_bias(quiet_wall: Path) -> None:
    samples = measure_samples(_frames(quiet_wall), "quiet", None, scene_planes(quiet_wall))
    assert [round(s.true_mm) for s in samples] == [round(d) for d in WALL_DISTANCES]
    report = check_distance(samples)
    # The generator's depth is short by its front-glass offset: Z bias within 1 mm of it.
    assert report.value("bias_mm") == pytest.approx(-DepthModel().front_glass_offset_mm, abs=1.0)
    assert report.value("slope") == pytest.approx(1.0, abs=0.001)
    assert report.value("r2") > 0.99999 and report.status == "pass"


@needs_faults
def test_distance_fails_a_depth_scale_error_and_fits_its_correction(wall_frames: list[Frame], wall: Path,
                                                                    scale_fault_wall: Path) -> None:
    good = check_distance(measure_samples(wall_frames[:7], "wall", None, scene_planes(wall)))
    bad = check_distance(measure_samples(_frames(scale_fault_wall), "wall x1.02", None,
                                         scene_planes(scale_fault_wall)))
    assert good.status == "pass"
    assert bad.value("slope") == pytest.approx(1.02 * good.value("slope"), abs=0.002)
    assert bad.status == "fail" and next(m for m in bad.metrics if m.name == "slope").status == "fail"
    assert bad.value("scale") == pytest.approx(good.value("scale") / 1.02, abs=0.002)
    assert bad.value("corrected_rmse_mm") < 3.0 < bad.value("rmse_bc_mm")


def test_known_distance_inputs() -> None:
    assert parse_input("a/b.db3:1000") == ("a/b.db3", 1000.0)
    assert parse_input("a/b.db3") == ("a/b.db3", None)
    with pytest.raises(SourceError, match="no known distance"):
        measure_samples([], "x.db3", None, None)


# --- mount ----------------------------------------------------------------------------------------------


def _ground_frame(height: float, pitch_deg: float, roll_deg: float, seed: int = 0) -> Frame:
    """A camera above flat ground (with a box standing on it), depth by ray casting plus D435-like noise."""
    intr = CameraIntrinsics(640, 480, 615.0, 615.0, 320.0, 240.0)
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    up = np.array([-math.sin(r) * math.cos(p), -math.cos(r) * math.cos(p), math.sin(p)])  # roll: x dips
    v, u = np.mgrid[0:480, 0:640]
    rays = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones(u.shape)], axis=-1)
    toward = rays @ up
    with np.errstate(divide="ignore"):
        z = np.where(toward < -1e-3, -height / toward, 0.0)
    z[300:400, 250:350] = np.where(z[300:400, 250:350] > 0, 1200.0, 0.0)  # clutter
    rng = np.random.default_rng(seed)
    z = np.where((z > 0) & (z < 6000), z + rng.normal(0, 1, z.shape) * z**2 * 0.08 / (385.0 * 50.0), 0.0)
    depth = np.rint(z).astype(np.uint16)
    return Frame(0, 0.0, np.zeros((480, 640, 3), np.uint8), depth, 0.001, intr)


def test_mount_recovers_height_pitch_and_roll() -> None:
    report, mount = check_mount([_ground_frame(800.0, -15.0, 2.0, seed) for seed in range(3)], "ground")
    assert mount is not None and report.status == "pass"
    assert mount.height_mm == pytest.approx(800.0, abs=5.0)
    assert mount.pitch_deg == pytest.approx(-15.0, abs=0.5)
    assert mount.roll_deg == pytest.approx(2.0, abs=0.5)
    # The camera centre is `height` above the world origin; a ground point is at world Y = 0.
    assert mount.apply(np.zeros((1, 3)))[0] == pytest.approx([0.0, mount.height_mm, 0.0], abs=1e-6)
    level, _ = check_mount([_ground_frame(1000.0, 0.0, 0.0)], "level")
    level_mount = level.details["mount"]
    point = np.array([[100.0, 1000.0, 3000.0]])  # on the ground, 3 m ahead, 10 cm right (seed 000 eq. 10)
    world = np.asarray(level_mount["rotation"]).reshape(3, 3) @ point[0] + level_mount["translation_mm"]
    assert world == pytest.approx([100.0, 0.0, 3000.0], abs=2.0)


def test_mount_fails_when_no_ground_is_below() -> None:
    wall = _ground_frame(800.0, -15.0, 0.0)
    ceiling = replace(wall, depth=np.ascontiguousarray(wall.depth[::-1]))  # the plane is above the camera now
    report, mount = check_mount([ceiling], "ceiling", roi=(0.0, 0.0, 1.0, 0.5))
    assert mount is None and report.status == "fail"


@pytest.mark.slow
@needs_ground
def test_mount_on_a_rendered_ground(tmp_path: Path) -> None:
    pose = synth.MountPose(height_mm=800, pitch_deg=-15, roll_deg=2)  # type: ignore[attr-defined]
    recording = synth.generate("ground", tmp_path / "g.db3", frames=3, seed=1, mount=pose).recording  # type: ignore[call-arg]
    # Corrected for the generator's 4.2 mm front-glass offset, as `distance` measures it (see above).
    report, mount = check_mount(_frames(recording), "ground", correction=DepthCorrection(offset_mm=4.2))
    assert mount is not None and report.status == "pass"
    assert mount.height_mm == pytest.approx(800.0, abs=5.0)
    assert mount.pitch_deg == pytest.approx(-15.0, abs=0.5)
    assert mount.roll_deg == pytest.approx(2.0, abs=0.5)


# --- calibration file and gate --------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["cal.yaml", "cal.json"])
def test_calibration_file_round_trip_and_merge(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    update_calibration(path, "distance", "pass", {"serial": "123"},
                       depth_correction={"scale": 0.98, "offset_mm": 4.0})
    ground = _ground_frame(800.0, -10.0, 0.0)
    _, mount = check_mount([ground], "g")
    merged = update_calibration(path, "mount", "warn", mount=mount.model_dump())
    loaded = load_calibration(path)
    assert loaded == merged
    assert loaded.depth_correction == DepthCorrection(scale=0.98, offset_mm=4.0)
    assert loaded.mount.height_mm == pytest.approx(800.0, abs=5.0)
    assert loaded.checks == {"distance": "pass", "mount": "warn"} and loaded.camera == {"serial": "123"}


def test_calibration_file_errors_are_one_line(tmp_path: Path) -> None:
    path = tmp_path / "cal.yaml"
    path.write_text("format_version: 1\ndepth_correction: {scale: -1}\n")
    with pytest.raises(ConfigError, match=r"depth_correction\.scale") as info:
        load_calibration(path)
    assert "\n" not in str(info.value)
    with pytest.raises(ConfigError, match="cannot read"):
        load_calibration(tmp_path / "missing.yaml")


def test_gate_warns_or_refuses(tmp_path: Path) -> None:
    missing = CalibrationGate(file="nope.yaml")
    assert "not found" in check_gate(missing, tmp_path).warnings[0]
    with pytest.raises(CalibrationError, match="not found"):
        check_gate(CalibrationGate(file="nope.yaml", on_problem="refuse"), tmp_path)
    save_calibration(Calibration(checks={"distance": "fail"}), tmp_path / "failed.yaml")
    assert "failed checks: distance" in check_gate(CalibrationGate(file="failed.yaml"), tmp_path).warnings[0]
    old = datetime.now(timezone.utc) - timedelta(days=40)
    save_calibration(Calibration(created=old, checks={"distance": "pass"}), tmp_path / "old.yaml")
    assert "40 days old" in check_gate(CalibrationGate(file="old.yaml"), tmp_path).warnings[0]
    fresh = check_gate(CalibrationGate(file="old.yaml", max_age_days=60), tmp_path)
    assert fresh.warnings == [] and len(fresh.sha256 or "") == 64


def test_depth_correction_in_raw_units() -> None:
    intr = CameraIntrinsics(4, 1, 500.0, 500.0, 2.0, 0.5)
    frame = Frame(0, 0.0, np.zeros((1, 4, 3), np.uint8), np.array([[0, 1000, 2000, 100]], np.uint16), 0.0005, intr)
    corrected = correct_depth(frame, DepthCorrection(scale=0.98, offset_mm=5.0))  # 5 mm = 10 units of 0.5 mm
    assert corrected.depth.tolist() == [[0, 990, 1970, 108]] and corrected.depth.dtype == np.uint16
    frames = [frame]
    assert corrected_frames(frames, DepthCorrection()) is frames


# --- the survey with a calibration ----------------------------------------------------------------------


def _z_error(outputs, truth_csv: Path) -> tuple[float, float]:
    score = Score()
    rows = read_detections_csv(outputs.detections_csv)
    for frame, t in read_truth(truth_csv).items():
        mine = [r for r in rows if r["frame"] == frame]
        xyxy = np.array([[r["x1"], r["y1"], r["x2"], r["y2"]] for r in mine], float).reshape(-1, 4)
        values = {q: np.array([r[q] for r in mine], float) for q in ("x_mm", "y_mm", "z_mm", "height_mm", "width_mm")}
        score_frame(score, xyxy, values, t["xyxy"], t)
    return score.rmse("z_mm"), score.bias("z_mm")


def _profile(folder: Path, calibration: dict | None, depth_offset_mm: float) -> Path:
    doc = yaml.safe_load((REPO / "profiles" / "tomato-d435.yaml").read_text())
    doc["sampler"]["options"]["depth_offset_mm"] = depth_offset_mm
    doc["recording"]["rerun"] = False
    if calibration:
        doc["calibration"] = calibration
    path = folder / f"profile-{len(list(folder.glob('profile-*')))}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@needs_faults
def test_survey_with_the_distance_correction_has_lower_z_error(scale_fault_wall: Path, tmp_path: Path) -> None:
    # A camera whose depth reads 2% far: its wall recording calibrates it, its lab recording is surveyed.
    faults = synth.CameraFaults(depth_scale=1.02)  # type: ignore[attr-defined]
    faulty_lab = synth.generate("lab", tmp_path / "lab.db3", frames=6, seed=3, faults=faults).recording  # type: ignore[call-arg]
    calibration = tmp_path / "cal.yaml"
    result = CliRunner().invoke(app, ["calibrate", "distance", str(scale_fault_wall), "--save", str(calibration),
                                      "--report", str(tmp_path / "distance.json")])
    assert result.exit_code == 2, result.output  # the scale error fails the check
    assert json.loads((tmp_path / "distance.json").read_text())["status"] == "fail"
    # The failed check is recorded; a profile that only warns still surveys, with the correction applied
    # (which includes the front-glass offset, so that profile's sampler adds none).
    plain = _profile(tmp_path, None, 4.2)
    corrected = _profile(tmp_path, {"file": "cal.yaml", "on_problem": "warn"}, 0.0)
    _, without = survey(str(faulty_lab), str(plain), tmp_path / "without")
    _, with_correction = survey(str(faulty_lab), str(corrected), tmp_path / "with")
    assert any("failed checks: distance" in w for w in with_correction.warnings)
    manifest = json.loads(with_correction.manifest.read_text())["calibration"]
    assert manifest["depth_correction"]["scale"] == pytest.approx(1 / 1.02, abs=0.005)
    assert len(manifest["sha256"]) == 64 and manifest["created"]
    truth = faulty_lab.with_suffix(".truth.csv")
    rmse_without, bias_without = _z_error(without, truth)
    rmse_with, bias_with = _z_error(with_correction, truth)
    print(f"Z RMSE without correction {rmse_without:.2f} mm (bias {bias_without:.2f}), "
          f"with {rmse_with:.2f} mm (bias {bias_with:.2f})")
    assert rmse_with < rmse_without / 2 and rmse_with < 3.0
    refuse = _profile(tmp_path, {"file": "cal.yaml", "on_problem": "refuse"}, 0.0)
    with pytest.raises(CalibrationError, match="failed checks"):
        survey(str(faulty_lab), str(refuse), tmp_path / "refused")


def test_survey_writes_world_positions_to_every_output_with_a_mount(lab_recording: Path, tmp_path: Path) -> None:
    from fieldsize.sinks import read_fruits_csv, read_rrd_summary

    _, mount = check_mount([_ground_frame(800.0, 0.0, 0.0)], "g")
    save_calibration(Calibration(mount=mount, checks={"mount": "pass"}), tmp_path / "cal.yaml")
    profile = _profile(tmp_path, {"file": "cal.yaml"}, 4.2)
    doc = yaml.safe_load(profile.read_text())
    doc["recording"]["rerun"] = True
    doc["tracker"] = {"name": "none"}  # every detection a fruit: fruits.csv row for row with detections.csv
    profile.write_text(yaml.safe_dump(doc))
    _, outputs = survey(str(lab_recording), str(profile), tmp_path / "run", max_frames=2)
    rows = read_detections_csv(outputs.detections_csv)
    assert rows and outputs.warnings == []
    for row in rows:
        assert row["world_y_mm"] == pytest.approx(mount.height_mm - row["y_mm"], abs=2.0)
        assert row["world_z_mm"] == pytest.approx(row["z_mm"], abs=2.0)
    fruits = read_fruits_csv(outputs.fruits_csv)
    assert len(fruits) == len(rows)
    for fruit, row in zip(fruits, rows):
        assert fruit.world_center_mm == pytest.approx([row[f"world_{a}_mm"] for a in "xyz"], abs=0.01)
    logged = read_rrd_summary(outputs.recording)
    assert logged["per_detection"]["world_y_mm"] == pytest.approx([r["world_y_mm"] for r in rows], abs=0.01)
    assert logged["fruits"]["world_y_mm"] == pytest.approx([f.world_center_mm[1] for f in fruits], abs=0.01)


def test_cli_depth_quality_and_mount(wall: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    report = tmp_path / "dq.json"
    good = runner.invoke(app, ["calibrate", "depth-quality", str(wall), "--distance-mm", "400", "--max-frames", "1",
                               "--report", str(report)])
    assert good.exit_code == 0, good.output
    assert json.loads(report.read_text())["status"] == "pass"
    wrong = runner.invoke(app, ["calibrate", "depth-quality", str(wall), "--distance-mm", "500", "--max-frames", "1"])
    assert wrong.exit_code == 2 and "fail" in wrong.output
    bad_roi = runner.invoke(app, ["calibrate", "depth-quality", str(wall), "--roi", "1,2,3"])
    assert bad_roi.exit_code == 1 and "--roi" in bad_roi.output
    # mount on a wall: the lower half holds no ground below the camera, so nothing is saved.
    cal = tmp_path / "cal.yaml"
    mount = runner.invoke(app, ["calibrate", "mount", str(wall), "--max-frames", "1", "--save", str(cal)])
    assert mount.exit_code == 2 and not cal.exists()


def test_a_check_logs_its_frames_and_report_to_rerun(tmp_path):
    from typer.testing import CliRunner

    from fieldsize.cli.app import app
    from fieldsize.sinks import read_rrd_summary
    from fieldsize.synth import generate

    # One distance: depth-quality refuses a recording through several (tests/test_calibration_walkthrough.py).
    rec = generate("wall", tmp_path / "wall.db3", frames=4, seed=0, distances_mm=(1000.0,)).recording
    rrd = tmp_path / "dq.rrd"
    result = CliRunner().invoke(app, ["calibrate", "depth-quality", str(rec), "--rrd", str(rrd), "--report",
                                      str(tmp_path / "dq.json")])
    assert result.exit_code in (0, 2), result.output
    summary = read_rrd_summary(rrd)
    assert summary["frames"] == 4 and summary["camera"]["width"] == 640
    import rerun as rr

    store = rr.chunk.RrdReader(rrd).stream().collect()
    table = store.reader(index=None, contents=["/calibration/report"]).to_arrow_table()
    text = table.column("/calibration/report:TextDocument:text").to_pylist()[0][0]
    assert text.startswith("# depth-quality: ") and "plane_rms_mm" in text


def test_a_plane_check_logs_its_roi_and_fitted_points(tmp_path):
    from typer.testing import CliRunner

    import rerun as rr
    from fieldsize.cli.app import app
    from fieldsize.synth import generate

    rec = generate("wall", tmp_path / "wall.db3", frames=3, seed=1, distances_mm=(800.0,)).recording
    rrd = tmp_path / "dq.rrd"
    CliRunner().invoke(app, ["calibrate", "depth-quality", str(rec), "--rrd", str(rrd)])
    store = rr.chunk.RrdReader(rrd).stream().collect()
    points = store.reader(index="frame", contents=["/world/calibration/target"]).to_arrow_table()
    sizes = [len(p) for p in points.column("/world/calibration/target:Points3D:positions").to_pylist() if p]
    assert len(sizes) == 3 and min(sizes) > 1000
    roi = store.reader(index="frame", contents=["/world/camera/image/roi"]).to_arrow_table()
    assert any(roi.column("/world/camera/image/roi:Boxes2D:half_sizes").to_pylist())
