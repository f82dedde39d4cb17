"""The registration check: depth edges against colour edges, and which variant of depth_to_color fits."""

from __future__ import annotations

import json
import logging

import cv2
import numpy as np
import pytest
import yaml
from conftest import make_intrinsics, sphere_on_wall_mm

from fieldsize.registration_check import RegistrationCheck, describe, estimate_shift, variants
from fieldsize.survey import survey
from fieldsize.types import CameraIntrinsics, Extrinsics, Frame

# A Kinect v2 at half colour resolution: colour 960x540 (f 1060 / 2), depth 512x424 with its own lens,
# the depth camera 52 mm to the colour camera's right: p_color = p_depth + (0.052, 0, 0) m.
COLOR = CameraIntrinsics(960, 540, 530.0, 530.0, 481.3, 268.1)
DEPTH = CameraIntrinsics(512, 424, 365.5, 365.5, 254.9, 205.2)
T_M = np.array([0.052, 0.0, 0.0])
WALL_MM = 1600.0
SPHERES = [((-260.0, -60.0, 1000.0), 85.0, (230, 120, 30)), ((150.0, 90.0, 1200.0), 75.0, (240, 160, 40)),
           ((420.0, -170.0, 1100.0), 60.0, (220, 90, 30))]
BOX = ((-560.0, -380.0), (100.0, 300.0), 900.0, (60, 110, 200))  # x range, y range (mm), z, colour
POSTERS = [((-700.0, -300.0), (-450.0, -150.0), (150, 150, 140)), ((250.0, 500.0), (200.0, 420.0), (80, 80, 76))]


def _render(intr: CameraIntrinsics, offset_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth (mm) and colour of the scene in a camera whose origin is at `offset_mm` in the colour frame."""
    v, u = np.mgrid[0 : intr.height, 0 : intr.width]
    rx, ry = (u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy
    z = np.full(u.shape, WALL_MM)
    # the wall: grey with posters on it, edges in colour that depth does not have
    rgb = np.zeros((*u.shape, 3))
    rgb[:] = (115, 115, 110)
    wall_x, wall_y = rx * WALL_MM + offset_mm[0], ry * WALL_MM + offset_mm[1]
    for (x0, x1), (y0, y1), col in POSTERS:
        rgb[(wall_x >= x0) & (wall_x <= x1) & (wall_y >= y0) & (wall_y <= y1)] = col
    (x0, x1), (y0, y1), bz, bcol = BOX
    bx, by = rx * bz + offset_mm[0], ry * bz + offset_mm[1]
    box = (bx >= x0) & (bx <= x1) & (by >= y0) & (by <= y1) & (bz < z)
    z[box], rgb[box] = bz, bcol
    for centre, radius, col in SPHERES:
        zs, hit = sphere_on_wall_mm(intr, np.asarray(centre) - offset_mm, radius, np.inf)
        near = hit & (zs < z)
        z[near] = zs[near]
        rgb[near] = col
    return z, rgb.astype(np.uint8)


def _kinect_folder(folder, translation_m, frames: int = 2):
    """A folder as a Kinect v2 user writes it: colour, raw depth in the depth camera, camera.yaml."""
    (folder / "color").mkdir(parents=True)
    (folder / "depth").mkdir()
    _, rgb = _render(COLOR, np.zeros(3))
    z, _ = _render(DEPTH, T_M * 1000.0)  # the depth camera's origin (p_depth = 0) is at p_color = t
    rng = np.random.default_rng(1)
    for i in range(frames):
        noisy = np.clip(rgb + rng.normal(0, 3, rgb.shape), 0, 255).astype(np.uint8)
        cv2.imwrite(str(folder / "color" / f"{i:06d}.png"), cv2.cvtColor(noisy, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(folder / "depth" / f"{i:06d}.png"), np.round(z + rng.normal(0, 2, z.shape)).astype(np.uint16))
    intr = lambda k: {key: getattr(k, key) for key in ("width", "height", "fx", "fy", "cx", "cy")}  # noqa: E731
    camera = {"color": intr(COLOR), "depth": intr(DEPTH), "depth_scale": 0.001,
              "depth_to_color": {"rotation": np.eye(3).tolist(), "translation": [float(v) for v in translation_m]}}
    (folder / "camera.yaml").write_text(yaml.safe_dump(camera))
    return folder


def _warnings(caplog) -> list[str]:
    messages = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    return [m for m in messages if "registered depth" in m]


def test_estimator_finds_a_known_shift():
    k = make_intrinsics(640, 480, 600.0)
    depth, hit = sphere_on_wall_mm(k, np.array([50.0, -20.0, 900.0]), 120.0, 1500.0)
    box = np.zeros_like(hit)
    box[300:420, 60:200] = True  # a box nearer still: straight edges both ways
    depth[box] = 700.0
    color = np.full((480, 640, 3), 90, np.uint8)
    color[hit], color[box] = (200, 40, 30), (40, 60, 200)
    color = np.clip(color + np.random.default_rng(0).normal(0, 4, color.shape), 0, 255).astype(np.uint8)
    for dx, dy in ((0, 0), (-37, 12), (90, -5)):
        moved = cv2.warpAffine(depth.astype(np.float32), np.float32([[1, 0, -dx], [0, 1, -dy]]), (640, 480),
                               flags=cv2.INTER_NEAREST)  # colour = depth + (dx, dy)
        shift = estimate_shift(color, moved)
        assert shift.measurable, shift.reason
        assert abs(shift.dx_px - dx) <= 1 and abs(shift.dy_px - dy) <= 1
        assert shift.agreement > 1.5
        if (dx, dy) == (0, 0):
            assert shift.agreement_at_zero == pytest.approx(shift.agreement)
        else:
            assert shift.agreement_at_zero < shift.agreement / 1.4


def test_flat_or_edgeless_frames_are_not_measurable():
    k = make_intrinsics(320, 240, 300.0)
    wall = np.full((240, 320), 1500.0, np.float32)
    color = np.full((240, 320, 3), 100, np.uint8)
    color[:, 160:] = 180  # colour edges, but no depth edge to lay on them
    shift = estimate_shift(color, wall)
    assert not shift.measurable and "depth-edge pixels" in shift.reason
    depth, _ = sphere_on_wall_mm(k, np.array([0.0, 0.0, 800.0]), 100.0, 1500.0)
    flat = np.full((240, 320, 3), 100, np.uint8)  # depth edges, no colour edge
    assert not estimate_shift(flat, depth.astype(np.float32)).measurable


def test_variants_drop_the_inverse_when_it_is_the_negated_translation():
    names = [n for n, _, _ in variants(Extrinsics(np.eye(3), T_M))]
    assert names == ["as given", "negated translation", "mirrored"]
    c, s = np.cos(0.05), np.sin(0.05)
    rotated = Extrinsics(np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]), T_M)
    assert [n for n, _, _ in variants(rotated)] == ["as given", "negated translation", "inverse", "mirrored"]


def test_kinect_folder_with_the_documented_sign_passes(tmp_path, caplog):
    folder = _kinect_folder(tmp_path / "right", T_M)
    with caplog.at_level(logging.WARNING, logger="fieldsize"):
        stats, outputs = survey(str(folder), "mango-kinect2", tmp_path / "run", rerun=False)
    assert _warnings(caplog) == [] and not any("registered depth" in w for w in outputs.warnings)
    reg = json.loads(outputs.manifest.read_text())["stats"]["registration"]
    assert reg["measurable"] and not reg["off"]
    assert max(abs(v) for v in reg["shift_px"]) <= 2
    assert reg["better_variant"] is None
    scored = reg["variants"]
    assert scored["as given"]["agreement_as_registered"] > scored["negated translation"]["agreement_as_registered"]
    assert describe(stats.registration).startswith("shift (+0, +0) px")


def test_kinect_folder_with_the_negated_sign_warns_and_names_the_fix(tmp_path, caplog):
    folder = _kinect_folder(tmp_path / "wrong", -T_M)
    with caplog.at_level(logging.WARNING, logger="fieldsize"):
        stats, outputs = survey(str(folder), "mango-kinect2", tmp_path / "run", rerun=False)
    (warning,) = _warnings(caplog)
    assert warning.startswith("warning: registered depth lies") and "\n" not in warning
    assert "negated translation" in warning
    reg = json.loads(outputs.manifest.read_text())["stats"]["registration"]
    assert reg["off"] and "negated translation" in reg["better_variant"]
    # twice the baseline of parallax: f * 2t / Z is 42-55 px over the fruit's 1.0-1.3 m (colour = depth + shift)
    assert 30 <= reg["shift_px"][0] <= 70 and abs(reg["shift_px"][1]) <= 3
    assert max(abs(v) for v in reg["variants"]["negated translation"]["shift_px"]) <= 2
    assert "fits better: negated translation" in describe(stats.registration)


def test_a_check_without_depth_reports_nothing():
    check = RegistrationCheck()
    frame = Frame(0, 0.0, np.zeros((48, 64, 3), np.uint8), np.zeros((48, 64), np.uint16), 0.001,
                  make_intrinsics(64, 48, 60.0))
    assert list(check.watch([frame])) == [frame]
    assert check.summary() is None and check.finish() is None


def test_real_azure_kinect_depth_registered_by_the_sdk(shared_data):
    # The SDK's transformed_depth (see shared/data/PROVENANCE.md), registered by the camera's own
    # calibration: a few pixels off at the spheres on the left (docs/folder-input.md), nowhere near the
    # tens of pixels of a wrong extrinsic.
    folder = shared_data / "rgbd" / "azure_kinect_spheres"
    for n in (0, 1):
        rgb = cv2.cvtColor(cv2.imread(str(folder / f"frame_0_{n}_color.png")), cv2.COLOR_BGR2RGB)
        depth = cv2.imread(str(folder / f"frame_0_{n}_depth.png"), cv2.IMREAD_UNCHANGED).astype(np.float32)
        shift = estimate_shift(rgb, depth)
        assert shift.measurable, shift.reason
        assert shift.magnitude_px < 10
        assert shift.agreement_at_zero > 2.0 and shift.agreement_at_zero > 0.8 * shift.agreement
