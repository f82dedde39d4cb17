"""Test data for the calibration checks: a ChArUco board, a mounted camera over the ground, faulty cameras."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from fieldsize.cli.app import app
from fieldsize.errors import ConfigError
from fieldsize.sources.realsense import RecordingSource
from fieldsize.synth import CameraFaults, MountPose, generate, load_truth
from fieldsize.synth.rig import d435_rig
from fieldsize.types import CameraIntrinsics


def _frames(path: Path) -> list:
    with RecordingSource(path) as source:  # depth aligned to colour by rs.align, with the written calibration
        return list(source)


def _matrix(intr: dict) -> np.ndarray:
    return CameraIntrinsics.from_dict(intr).matrix


@pytest.fixture(scope="module")
def board(tmp_path_factory: pytest.TempPathFactory):
    result = generate("board", tmp_path_factory.mktemp("board") / "board.db3", seed=1)
    return result, json.loads(result.scene.read_text()), _frames(result.recording)


def test_board_scene_lists_the_spec_and_a_pose_per_frame(board) -> None:
    result, scene, frames = board
    assert result.frames == len(frames) == 24 and result.fruit == 0
    assert len(load_truth(result.truth)) == 0
    assert result.truth.read_text().startswith("frame,fruit_id,")
    spec = scene["board"]
    assert (spec["kind"], spec["squares"], spec["square_mm"], spec["marker_mm"], spec["dictionary"]) == (
        "charuco", [7, 5], 40.0, 30.0, "DICT_5X5_100")
    poses = [f["board_pose"] for f in scene["per_frame"]]
    distances = np.array([p["translation_mm"][2] for p in poses])
    tilts = np.array([math.degrees(math.acos(np.array(p["rotation"])[2, 2])) for p in poses])
    assert distances.min() > 250 and distances.max() < 1400  # the board's corner, its centre at 400-1200
    assert tilts.max() > 30 and tilts.max() <= 40 * math.sqrt(2)
    for p in poses:
        r = np.array(p["rotation"])
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)


def test_board_is_found_and_solvepnp_with_the_true_intrinsics_recovers_the_recorded_pose(board) -> None:
    _, scene, frames = board
    spec = scene["board"]
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec["dictionary"]))
    charuco = cv2.aruco.CharucoBoard(tuple(spec["squares"]), spec["square_mm"], spec["marker_mm"], dictionary)
    detector = cv2.aruco.CharucoDetector(charuco)
    k = _matrix(scene["true_color_intrinsics"])
    corners = charuco.getChessboardCorners()
    offsets, distances, angles, reprojection = [], [], [], []
    for frame, info in zip(frames, scene["per_frame"], strict=True):
        found, ids, _, _ = detector.detectBoard(cv2.cvtColor(frame.color, cv2.COLOR_RGB2GRAY))
        if ids is None or len(ids) < 12:
            continue
        obj, found = corners[ids.ravel()], found.reshape(-1, 2)
        ok, rvec, tvec = cv2.solvePnP(obj, found, k, None)
        assert ok
        r_true, t_true = np.array(info["board_pose"]["rotation"]), np.array(info["board_pose"]["translation_mm"])
        offsets.append(tvec.ravel() - t_true)
        distances.append(float(np.linalg.norm(t_true)))
        r_found, _ = cv2.Rodrigues(rvec)
        angles.append(math.degrees(math.acos(np.clip((np.trace(r_found.T @ r_true) - 1) / 2, -1, 1))))
        projected, _ = cv2.projectPoints(obj, cv2.Rodrigues(r_true)[0], t_true, k, None)
        reprojection.append(float(np.mean(np.linalg.norm(projected.reshape(-1, 2) - found, axis=1))))
    assert len(offsets) >= 20, len(offsets)
    offsets_mm = np.array(offsets)
    # Corner noise (about 0.3 px on a far, tilted board) moves a pose mostly along the line of sight.
    assert np.all(np.abs(offsets_mm[:, :2]) < 3.0), offsets_mm
    assert np.all(np.abs(offsets_mm[:, 2]) < 0.006 * np.array(distances)), offsets_mm
    assert np.median(np.linalg.norm(offsets_mm, axis=1)) < 1.0, offsets_mm
    assert max(angles) < 0.75, angles
    assert max(reprojection) < 0.5 and np.median(reprojection) < 0.25, reprojection  # recorded pose vs corners


def test_ground_plane_fit_recovers_the_mount(tmp_path: Path) -> None:
    mount = MountPose(height_mm=800, pitch_deg=-15, roll_deg=2)
    result = generate("ground", tmp_path / "ground.db3", frames=2, seed=0, mount=mount)
    scene = json.loads(result.scene.read_text())
    recorded = scene["mount"]
    assert (recorded["height_mm"], recorded["pitch_deg"], recorded["roll_deg"]) == (800.0, -15.0, 2.0)
    transform = np.array(recorded["camera_to_world"])
    np.testing.assert_allclose(transform[:3, 3], [0.0, 0.0, 800.0])
    up = transform[:3, :3].T @ [0.0, 0.0, 1.0]  # world Z up, seen from the camera
    np.testing.assert_allclose(scene["per_frame"][0]["plane"]["normal"], -up, atol=1e-12)
    assert scene["per_frame"][0]["plane"]["distance_mm"] == pytest.approx(800.0)
    intr = scene["true_color_intrinsics"]
    glass = scene["depth_model"]["front_glass_offset_mm"]
    for frame in _frames(result.recording):
        z = frame.depth.astype(np.float64) * frame.depth_scale * 1000.0
        v, u = np.mgrid[0 : z.shape[0], 0 : z.shape[1]]
        near_ground = (z > 0) & (z < 2500) & (v > 0.55 * z.shape[0])
        assert near_ground.sum() > 50_000
        zz = z[near_ground] + glass
        points = np.stack([(u[near_ground] - intr["cx"]) / intr["fx"] * zz,
                           (v[near_ground] - intr["cy"]) / intr["fy"] * zz, zz], axis=1)
        centre = points.mean(axis=0)
        normal = np.linalg.svd(points - centre, full_matrices=False)[2][2]
        normal *= np.sign(normal @ centre)  # away from the camera: down
        fitted_up = -normal
        assert float(normal @ centre) == pytest.approx(800.0, abs=5.0)
        assert math.degrees(math.asin(fitted_up[2])) == pytest.approx(-15.0, abs=0.5)
        assert math.degrees(math.atan2(-fitted_up[0], -fitted_up[1])) == pytest.approx(2.0, abs=0.5)


def test_mount_formula_and_limits() -> None:
    mount = MountPose(height_mm=1200, pitch_deg=-25, roll_deg=-4)
    r = mount.rotation()
    assert np.linalg.det(r) == pytest.approx(1.0)
    p, q = math.radians(-25), math.radians(-4)
    np.testing.assert_allclose(r.T @ [0, 0, 1], [-math.sin(q) * math.cos(p), -math.cos(q) * math.cos(p), math.sin(p)])
    np.testing.assert_allclose(r @ [0, 0, 1], [0.0, math.cos(p), math.sin(p)], atol=1e-12)  # looks down, ahead
    np.testing.assert_allclose(MountPose(pitch_deg=0).scene_rotation(), np.eye(3), atol=1e-12)
    with pytest.raises(ConfigError, match="height"):
        MountPose(height_mm=0)
    with pytest.raises(ConfigError, match="scenario 'lab'"):
        generate("lab", Path("unused.db3"), frames=1, mount=mount)


@pytest.mark.slow
def test_mounted_wall_shows_the_ground_below_a_far_wall(tmp_path: Path) -> None:
    mount = MountPose(height_mm=700, pitch_deg=-10, roll_deg=0)
    result = generate("wall", tmp_path / "wall.db3", frames=7, seed=0, mount=mount)
    scene = json.loads(result.scene.read_text())
    assert scene["mount"]["height_mm"] == 700.0
    far = scene["per_frame"][6]["plane"]  # the 2000 mm setting
    assert far["tilt_deg"] == pytest.approx(10.0)
    depth = _frames(result.recording)[6].depth.astype(np.float64)
    bottom, middle = np.median(depth[-20:][depth[-20:] > 0]), np.median(depth[220:260, 300:340])
    assert middle == pytest.approx(far["z_on_axis_mm"] - 4.2, rel=0.02)
    assert bottom < 0.7 * middle  # the ground in front of the wall


def test_faults_change_what_is_written_not_what_is_rendered(tmp_path: Path) -> None:
    faults = CameraFaults(focal_scale=1.02, depth_scale=1.03, extrinsic_error_mm=(5.0, -2.0, 1.0))
    clean = generate("wall", tmp_path / "clean.db3", frames=2, seed=4)
    faulty = generate("wall", tmp_path / "faulty.db3", frames=2, seed=4, faults=faults)
    scene = json.loads(faulty.scene.read_text())
    rig = d435_rig()
    assert scene["faults"] == {"focal_scale": 1.02, "depth_scale": 1.03, "extrinsic_error_mm": [5.0, -2.0, 1.0]}
    assert scene["true_color_intrinsics"]["fx"] == pytest.approx(rig.color.fx)
    assert scene["color_intrinsics"]["fx"] == pytest.approx(1.02 * rig.color.fx)
    assert scene["color_intrinsics"]["fy"] == pytest.approx(1.02 * rig.color.fy)
    written_t = np.array(scene["depth_to_color"]["translation"])
    np.testing.assert_allclose(written_t - rig.depth_to_color.translation, [0.005, -0.002, 0.001], atol=1e-12)
    np.testing.assert_allclose(scene["true_depth_to_color"]["translation"], rig.depth_to_color.translation)
    a, b = _frames(clean.recording), _frames(faulty.recording)
    assert b[0].intrinsics.fx == pytest.approx(1.02 * rig.color.fx, abs=1e-3)  # as the recording states them
    assert b[0].intrinsics.fy == pytest.approx(1.02 * rig.color.fy, abs=1e-3)
    np.testing.assert_allclose(b[0].depth_to_color.translation, written_t, atol=1e-7)
    np.testing.assert_array_equal(a[1].color, b[1].color)  # rendered with the true camera
    # Depth reads 3 % long: a distance fit finds the scale, and undoing it brings Z back to the truth.
    truth = scene["per_frame"][1]["plane"]["z_on_axis_mm"] - scene["depth_model"]["front_glass_offset_mm"]
    centre = (slice(200, 280), slice(280, 360))
    measured = np.median(b[1].depth[centre][b[1].depth[centre] > 0].astype(float))
    reference = np.median(a[1].depth[centre][a[1].depth[centre] > 0].astype(float))
    assert measured / reference == pytest.approx(1.03, abs=0.002)
    assert abs(measured - truth) > 15.0 and abs(measured / 1.03 - truth) < 1.5


def test_same_seed_gives_the_same_board(tmp_path: Path) -> None:
    a = generate("board", tmp_path / "a.db3", frames=2, seed=9, width=320, height=240)
    b = generate("board", tmp_path / "b.db3", frames=2, seed=9, width=320, height=240)
    assert a.scene.read_bytes() == b.scene.read_bytes()
    fa, fb = _frames(a.recording), _frames(b.recording)
    for x, y in zip(fa, fb, strict=True):
        np.testing.assert_array_equal(x.color, y.color)
        np.testing.assert_array_equal(x.depth, y.depth)


@pytest.mark.slow
def test_cli_maps_fault_and_mount_flags(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "g.db3"
    result = runner.invoke(app, ["synth", "ground", "--out", str(out), "--frames", "1", "--height-mm", "950",
                                 "--pitch-deg", "-20", "--focal-error-pct", "2", "--depth-scale-error-pct", "-1.5",
                                 "--registration-error-mm", "1,2,3"])
    assert result.exit_code == 0, result.output
    scene = json.loads(out.with_suffix(".scene.json").read_text())
    assert (scene["mount"]["height_mm"], scene["mount"]["pitch_deg"], scene["mount"]["roll_deg"]) == (950.0, -20.0, 0.0)
    assert scene["faults"]["focal_scale"] == pytest.approx(1.02)
    assert scene["faults"]["depth_scale"] == pytest.approx(0.985)
    assert scene["faults"]["extrinsic_error_mm"] == [1.0, 2.0, 3.0]
    bad = runner.invoke(app, ["synth", "ground", "--out", str(out), "--registration-error-mm", "1,2"])
    assert bad.exit_code == 1 and "error: --registration-error-mm" in bad.output
