"""The intrinsics, registration, on-chip and tare checks.

Board views are rendered here: a ChArUco image from cv2.aruco warped into a pinhole camera through the
homography K [r1 r2 t] of a known pose (4x supersampled), and depth as the board plate in front of a wall,
shifted on purpose to mimic a registration error. The synth `board` scenario is used when it exists.
"""

from __future__ import annotations

import inspect
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from fieldsize.calibrate import autocal
from fieldsize.calibrate.board import BoardDetector, BoardError, BoardSpec
from fieldsize.calibrate.intrinsics import check_intrinsics, detect_views
from fieldsize.calibrate.registration import check_registration
from fieldsize.cli.calibrate import app
from fieldsize.errors import ConfigError
from fieldsize.types import CameraIntrinsics, Frame

CAMERA = CameraIntrinsics(640, 480, 615.0, 612.0, 322.0, 238.0)
SPEC = BoardSpec()
SUPERSAMPLE = 4
PX_PER_MM = 4
runner = CliRunner()


def _pose(rx: float, ry: float, rz: float, t_mm: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    return cv2.Rodrigues(np.array([rx, ry, rz]))[0], np.asarray(t_mm, float)


def render_view(spec: BoardSpec, intr: CameraIntrinsics, rotation: np.ndarray, t_mm: np.ndarray) -> np.ndarray:
    """RGB image of the board at pose (rotation, t_mm) on a grey background."""
    w, h = spec.size_mm
    board = spec.charuco_board().generateImage((int(w * PX_PER_MM), int(h * PX_PER_MM)), marginSize=0)
    s = SUPERSAMPLE
    k = intr.matrix.copy()
    k[:2, :2] *= s
    k[:2, 2] = s * (k[:2, 2] + 0.5) - 0.5  # pixel centres of the fine image onto the coarse one
    mm = 1.0 / PX_PER_MM
    board_px_to_mm = np.array([[mm, 0, 0.5 * mm], [0, mm, 0.5 * mm], [0, 0, 1]])
    homography = k @ np.column_stack([rotation[:, 0], rotation[:, 1], t_mm]) @ board_px_to_mm
    fine = cv2.warpPerspective(board, homography, (intr.width * s, intr.height * s), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=200)
    gray = cv2.resize(fine, (intr.width, intr.height), interpolation=cv2.INTER_AREA)
    return np.repeat(gray[..., None], 3, axis=2)


def render_depth(spec: BoardSpec, intr: CameraIntrinsics, rotation: np.ndarray, t_mm: np.ndarray,
                 shift_px: tuple[float, float], seed: int) -> np.ndarray:
    """Depth (mm) of the board plate 1 mm noisy in front of a wall at 1.5 m, moved by shift_px in the image."""
    v, u = np.mgrid[0:intr.height, 0:intr.width].astype(float)
    rays = np.stack([(u - shift_px[0] - intr.cx) / intr.fx, (v - shift_px[1] - intr.cy) / intr.fy,
                     np.ones_like(u)], axis=-1)
    normal = rotation[:, 2]
    z = (normal @ t_mm) / (rays @ normal)
    local = (rays * z[..., None] - t_mm) @ rotation
    w, h = spec.size_mm
    on_board = (local[..., 0] >= 0) & (local[..., 0] <= w) & (local[..., 1] >= 0) & (local[..., 1] <= h)
    depth = np.where(on_board, z, 1500.0) + np.random.default_rng(seed).normal(0.0, 1.0, z.shape)
    return np.round(depth).astype(np.uint16)


def calibration_views(count: int = 12, seed: int = 1) -> list[tuple[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    images = []
    for i in range(count):
        rx, ry = rng.uniform(-0.6, 0.6, 2)
        pose = _pose(rx, ry, rng.uniform(-0.2, 0.2),
                     (rng.uniform(-190, -90), rng.uniform(-140, -60), rng.uniform(450, 700)))
        images.append((f"view{i}", render_view(SPEC, CAMERA, *pose)))
    return images


@pytest.fixture(scope="module")
def views() -> tuple[list[Any], tuple[int, int]]:
    return detect_views(calibration_views(), SPEC)


def board_frames(shift_px: tuple[float, float] = (0.0, 0.0), stored: CameraIntrinsics = CAMERA,
                 count: int = 3) -> list[Frame]:
    frames = []
    for i in range(count):
        rotation, t_mm = _pose(0.25, -0.3 + 0.15 * i, 0.05, (-150.0 + 20 * i, -90.0, 600.0 + 30 * i))
        color = render_view(SPEC, CAMERA, rotation, t_mm)
        depth = render_depth(SPEC, CAMERA, rotation, t_mm, shift_px, seed=i)
        frames.append(Frame(i, i / 30.0, color, depth, 0.001, stored))
    return frames


# --- board -----------------------------------------------------------------------------------------------

def test_charuco_corners_found_at_their_projected_positions() -> None:
    rotation, t_mm = _pose(0.3, -0.2, 0.1, (-140.0, -100.0, 550.0))
    view = BoardDetector(SPEC).detect(render_view(SPEC, CAMERA, rotation, t_mm))
    assert view is not None and len(view) == SPEC.corner_count == 24
    expected, _ = cv2.projectPoints(view.object_mm, cv2.Rodrigues(rotation)[0], t_mm, CAMERA.matrix, None)
    assert np.abs(expected.reshape(-1, 2) - view.image_px).max() < 0.3


def test_no_board_is_none_and_bad_specs_are_one_line_errors() -> None:
    assert BoardDetector(SPEC).detect(np.full((480, 640, 3), 128, np.uint8)) is None
    with pytest.raises(BoardError, match="--dictionary"):
        BoardSpec(dictionary="DICT_9X9_1")
    with pytest.raises(BoardError, match="--marker-mm"):
        BoardSpec(marker_mm=45.0)


# --- intrinsics ------------------------------------------------------------------------------------------

def test_intrinsics_recovered_and_stored_match_passes(views: tuple[list[Any], tuple[int, int]]) -> None:
    report = check_intrinsics(*views, CAMERA, "rendered", SPEC)
    fx, fy, cx, cy = (report.value(k) for k in ("fx", "fy", "cx", "cy"))
    assert abs(fx / CAMERA.fx - 1) < 0.005 and abs(fy / CAMERA.fy - 1) < 0.005
    assert abs(cx - CAMERA.cx) < 2.0 and abs(cy - CAMERA.cy) < 2.0
    assert report.value("rms_reprojection_px") < 0.3
    assert report.value("views") == 12
    assert report.value("focal_imbalance_pct") == pytest.approx(100 * 3 / 613.5, abs=0.3)
    # CAMERA's fx / fy differ by 0.49%, more than Intel's 0.2%: only that warns.
    statuses = {m.name: m.status for m in report.metrics if m.status != "info"}
    assert statuses.pop("focal_imbalance_pct") == "warn"
    assert set(statuses.values()) == {"pass"} and report.status == "warn"
    assert len(report.details["per_view_rms_px"]) == 12


def test_wrong_stored_focal_fails(views: tuple[list[Any], tuple[int, int]]) -> None:
    wrong = replace(CAMERA, fx=CAMERA.fx * 1.03, fy=CAMERA.fy * 1.03)
    report = check_intrinsics(*views, wrong, "rendered", SPEC)
    assert report.value("fx_diff_pct") == pytest.approx(3.0, abs=0.6)
    assert report.status == "fail"
    moved = replace(CAMERA, cx=CAMERA.cx + 15)
    assert check_intrinsics(*views, moved, "rendered", SPEC).value("principal_point_offset_px") > 13


def test_too_few_views_is_a_clear_error() -> None:
    views, size = detect_views(calibration_views(count=5), SPEC)
    with pytest.raises(BoardError, match="only 5 usable board views"):
        check_intrinsics(views, size, None, "rendered", SPEC)


@pytest.mark.slow
def test_intrinsics_cli_from_a_folder_with_expected_yaml(tmp_path: Path) -> None:
    for name, rgb in calibration_views(count=9):
        cv2.imwrite(str(tmp_path / f"{name}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    expected = tmp_path / "expected.yaml"
    wrong = replace(CAMERA, fx=CAMERA.fx * 1.03, fy=CAMERA.fy * 1.03)
    expected.write_text(json.dumps({"color": wrong.to_dict()}))  # JSON is YAML
    result = runner.invoke(app, ["intrinsics", str(tmp_path), "--expected", str(expected),
                                 "--report", str(tmp_path / "r.json")])
    assert result.exit_code == 2, result.output
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["status"] == "fail" and report["views"] == 9
    assert report["fx_diff_pct"] == pytest.approx(3.0, abs=0.7)
    result = runner.invoke(app, ["intrinsics", str(tmp_path), "--board", "chessboard"])
    assert result.exit_code == 1 and "only 0 usable board views" in result.output


# --- registration ----------------------------------------------------------------------------------------

def test_registered_depth_passes() -> None:
    report = check_registration(board_frames(), SPEC, "rendered")
    assert report.value("frames") == 3
    assert report.value("alignment_error_px") < 0.3
    assert abs(report.value("plane_offset_mm")) < 1.5
    assert report.value("plane_angle_deg") < 0.5
    assert report.status == "pass"


@pytest.mark.parametrize("shift, status", [((3.0, -1.0), "warn"), ((5.0, 2.0), "fail")])
def test_shifted_depth_is_measured_and_judged(shift: tuple[float, float], status: str) -> None:
    report = check_registration(board_frames(shift), SPEC, "rendered")
    assert report.value("alignment_dx_px") == pytest.approx(shift[0], abs=0.3)
    assert report.value("alignment_dy_px") == pytest.approx(shift[1], abs=0.3)
    assert report.value("alignment_error_mm") == pytest.approx(np.hypot(*shift) * 630 / 613.5, rel=0.15)
    assert report.status == status


def test_wrong_focal_shows_as_plane_offset() -> None:
    wrong = replace(CAMERA, fx=CAMERA.fx * 1.03, fy=CAMERA.fy * 1.03)
    report = check_registration(board_frames(stored=wrong, count=1), SPEC, "rendered")
    assert report.value("plane_offset_mm") < -12  # the colour pose puts the board 3% too far
    assert report.status == "fail"


def test_board_against_a_wall_has_no_edge_to_align() -> None:
    frames = [replace(f, depth=np.where(f.depth > 1000, f.depth[240, 320], f.depth).astype(np.uint16))
              for f in board_frames(count=1)]
    report = check_registration(frames, SPEC, "rendered")
    assert report.value("alignment_error_px") is None
    assert report.status == "warn"


def test_no_board_in_any_frame_is_a_clear_error() -> None:
    frames = [replace(f, color=np.full_like(f.color, 90)) for f in board_frames(count=2)]
    with pytest.raises(BoardError, match="not found with depth on it in any of 2 frames"):
        check_registration(frames, SPEC, "rendered")


# --- on-chip and tare --------------------------------------------------------------------------------------

class FakeAutoCalibratedDevice:
    """Stands in for rs.auto_calibrated_device: returns a fixed health, records what was written."""

    def __init__(self, health: float) -> None:
        self.health = health
        self.calls: list[tuple[Any, ...]] = []
        self.table_set: list[int] | None = None
        self.written = False

    def run_on_chip_calibration(self, json_content: str, timeout_ms: int) -> tuple[list[int], tuple[float, float]]:
        self.calls.append(("on-chip", json.loads(json_content), timeout_ms))
        return [1, 2, 3], (self.health, 0.0)

    def run_tare_calibration(self, ground_truth_mm: float, json_content: str,
                             timeout_ms: int) -> tuple[list[int], tuple[float, float]]:
        self.calls.append(("tare", ground_truth_mm, json.loads(json_content), timeout_ms))
        return [4, 5], (self.health, 0.0)

    def set_calibration_table(self, table: list[int]) -> None:
        self.table_set = table

    def write_calibration(self) -> None:
        self.written = True


@pytest.mark.parametrize("health, status", [(0.1, "pass"), (-0.2, "pass"), (0.5, "warn"), (-0.9, "fail")])
def test_health_thresholds(health: float, status: str) -> None:
    report = autocal.run_on_chip(FakeAutoCalibratedDevice(health))
    assert report.value("health") == health
    assert report.status == status


def test_on_chip_cli_writes_the_table_only_with_apply(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    device = FakeAutoCalibratedDevice(0.1)
    monkeypatch.setattr(autocal, "open_device", lambda serial=None: device)
    result = runner.invoke(app, ["on-chip", "--speed", "1", "--timeout-s", "5"])
    assert result.exit_code == 0, result.output
    assert device.calls == [("on-chip", {"calib type": 0, "speed": 1, "scan parameter": 0, "data sampling": 0}, 5000)]
    assert device.table_set is None and not device.written
    result = runner.invoke(app, ["on-chip", "--apply", "--report", str(tmp_path / "r.json")])
    assert result.exit_code == 0, result.output
    assert device.table_set == [1, 2, 3] and device.written
    assert json.loads((tmp_path / "r.json").read_text())["applied"] == "yes"


def test_tare_cli_fails_with_exit_2_on_bad_health(monkeypatch: pytest.MonkeyPatch) -> None:
    device = FakeAutoCalibratedDevice(0.8)
    monkeypatch.setattr(autocal, "open_device", lambda serial=None: device)
    result = runner.invoke(app, ["tare", "--ground-truth-mm", "850"])
    assert result.exit_code == 2, result.output
    assert device.calls[0][:2] == ("tare", 850.0)
    assert "fail" in result.output and not device.written
    with pytest.raises(ConfigError, match="--ground-truth-mm"):
        autocal.run_tare(device, -5.0)


@pytest.mark.parametrize("command", [["on-chip"], ["tare", "--ground-truth-mm", "1000"]])
def test_no_camera_is_one_line(command: list[str]) -> None:
    result = runner.invoke(app, command)
    assert result.exit_code == 1
    assert "error: no RealSense camera connected" in result.output
    assert len(result.output.strip().splitlines()) == 1


# --- synth board ---------------------------------------------------------------------------------------------

def _synth_board() -> Any:
    from fieldsize.synth import SCENARIOS, generate

    if "board" not in SCENARIOS or "faults" not in inspect.signature(generate).parameters:
        pytest.skip("the synth 'board' scenario / generate(faults=) is not available yet")
    from fieldsize.synth.faults import CameraFaults

    return generate, CameraFaults


def _synth_frames(tmp_path: Path, faults: Any) -> tuple[BoardSpec, list[Frame]]:
    from fieldsize.sources import open_source

    generate, _ = _synth_board()
    result = generate("board", tmp_path / "board.db3", frames=12, seed=0, faults=faults)
    spec = BoardSpec.from_dict(json.loads(result.scene.read_text())["board"])
    with open_source(str(result.recording)) as source:
        return spec, list(source.frames())


def test_synth_board_intrinsics_and_registration_pass(tmp_path: Path) -> None:
    spec, frames = _synth_frames(tmp_path, None)
    assert spec == replace(SPEC, plate_margin_mm=15.0)
    views, size = detect_views([(str(f.index), f.color) for f in frames], spec)
    report = check_intrinsics(views, size, frames[0].intrinsics, "synth", spec)
    assert abs(report.value("fx_diff_pct")) < 0.5 and abs(report.value("fy_diff_pct")) < 0.5
    assert report.value("principal_point_offset_px") < 5.0
    assert report.status == "pass"
    report = check_registration(frames, spec, "synth")
    assert report.value("alignment_error_px") < 0.5
    assert report.status == "pass"


@pytest.mark.slow
def test_synth_wrong_focal_and_wrong_extrinsic_fail(tmp_path: Path) -> None:
    _, camera_faults = _synth_board()
    spec, frames = _synth_frames(tmp_path, camera_faults(focal_scale=1.03))
    views, size = detect_views([(str(f.index), f.color) for f in frames], spec)
    report = check_intrinsics(views, size, frames[0].intrinsics, "synth", spec)
    assert report.value("fx_diff_pct") == pytest.approx(3.0, abs=0.5)
    assert report.status == "fail"
    spec, frames = _synth_frames(tmp_path, camera_faults(extrinsic_error_mm=(10.0, 0.0, 0.0)))
    report = check_registration(frames, spec, "synth")
    assert report.value("alignment_dx_px") > 4.0
    assert report.status == "fail"


@pytest.mark.slow
@pytest.mark.parametrize("error_mm", [(5.0, 0.0, 0.0), (0.0, 5.0, 0.0)])
def test_synth_registration_error_is_measured_in_mm_whatever_the_distance(tmp_path: Path, error_mm) -> None:
    _, camera_faults = _synth_board()
    spec, frames = _synth_frames(tmp_path, camera_faults(extrinsic_error_mm=error_mm))
    report = check_registration(frames, spec, "synth")
    # A 5 mm translation error moves depth by f * 5 / z pixels: 3-8 px over the board's 400-1200 mm, but
    # 5 mm at every distance.
    assert report.value("alignment_error_mm") == pytest.approx(5.0, abs=0.8)
    assert report.status == "fail"


def test_registration_recording_shows_the_board_corners(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    import rerun as rr
    from fieldsize.cli.app import app

    generate, camera_faults = _synth_board()
    recording = generate("board", tmp_path / "b.db3", frames=4, seed=0, faults=camera_faults()).recording
    rrd = tmp_path / "reg.rrd"
    result = CliRunner().invoke(app, ["calibrate", "registration", str(recording), "--plate-margin-mm", "15",
                                      "--rrd", str(rrd)])
    assert result.exit_code in (0, 2), result.output
    store = rr.chunk.RrdReader(rrd).stream().collect()
    table = store.reader(index="frame", contents=["/world/camera/image/target"]).to_arrow_table()
    counts = [len(p) for p in table.column("/world/camera/image/target:Points2D:positions").to_pylist() if p]
    assert len(counts) >= 3 and min(counts) >= 6  # the corners found in each frame
