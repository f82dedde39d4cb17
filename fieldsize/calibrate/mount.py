"""`mount`: the camera's height, pitch and roll from the ground plane -> the camera-to-world transform.

The ground is the dominant plane in the lower part of the image (RANSAC on the deprojected points, then a
robust refit). Its normal, oriented from the camera towards the ground, is "down"; the world frame
(origin on the ground below the camera, Y up, Z forward and horizontal, X right) follows from it, as in
seed 000 eq. 10 (Y = 800 - y_camera for a camera 800 mm up) and seed 001 eq. 6 (a rigid [R T] between
the frames). See `MountTransform` for the sign conventions.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from fieldsize.calibrate.calibration_file import DepthCorrection, MountTransform
from fieldsize.calibrate.gate import corrected_frames
from fieldsize.calibrate.plane import MIN_PLANE_POINTS, Plane, Roi, ransac, roi_points
from fieldsize.calibrate.report import CheckReport, judge
from fieldsize.errors import SourceError
from fieldsize.types import Frame

LOWER_ROI: Roi = (0.0, 0.5, 1.0, 1.0)
MIN_THRESHOLD_MM = 10.0


def mount_from_ground(ground: Plane) -> MountTransform:
    """The transform for a ground plane given in the camera frame (normal pointing from camera to ground)."""
    up = -ground.normal
    forward = np.array([0.0, 0.0, 1.0]) - up[2] * up
    norm = float(np.linalg.norm(forward))
    if norm < 1e-6:
        raise SourceError("the camera looks straight down: forward (Z) is undefined")
    forward /= norm
    right = np.cross(forward, up)
    rotation = np.stack([right, up, forward])
    return MountTransform(
        height_mm=ground.offset_mm,
        pitch_deg=math.degrees(math.asin(float(np.clip(up[2], -1.0, 1.0)))),
        roll_deg=math.degrees(math.atan2(float(-up[0]), float(-up[1]))),
        rotation=rotation.reshape(-1).tolist(),
        translation_mm=[0.0, ground.offset_mm, 0.0],
    )


LEVEL_DEG = 0.5  # within this, the report calls the camera level


def pitch_note(pitch_deg: float) -> str:
    """What a pitch means, in words: < 0 looks down (optical axis below the horizon), > 0 up."""
    if abs(pitch_deg) < LEVEL_DEG:
        return "looks level (optical axis on the horizon; < 0 would be down)"
    if pitch_deg < 0:
        return f"looks down: optical axis {-pitch_deg:.1f} deg below the horizon (< 0 is down)"
    return f"looks up: optical axis {pitch_deg:.1f} deg above the horizon (> 0 is up)"


def roll_note(roll_deg: float) -> str:
    """What a roll means, in words: > 0 lowers the camera's right side (its x axis dips below the horizon)."""
    if abs(roll_deg) < LEVEL_DEG:
        return "level (camera x axis on the horizon; > 0 would lower the right side)"
    side, other = ("right", "below") if roll_deg > 0 else ("left", "above")
    return f"{side} side down: camera x axis {abs(roll_deg):.1f} deg {other} the horizon (> 0 lowers the right side)"


def _threshold_mm(points: np.ndarray) -> float:
    """Inlier band: 3x the D435's noise at the median distance, at least 10 mm."""
    z = float(np.median(points[:, 2]))
    return max(MIN_THRESHOLD_MM, 3.0 * z**2 * 0.08 / (385.0 * 50.0))


def check_mount(frames: Iterable[Frame], input_name: str = "", roi: Roi = LOWER_ROI, max_frames: int | None = 10,
                seed: int = 0, correction: DepthCorrection | None = None) -> tuple[CheckReport, MountTransform | None]:
    """Height, pitch and roll from the ground, after the depth `correction` (from `distance`) when given:
    a depth bias (e.g. the D435's 4.2 mm front-glass offset) shortens the height by about as much."""
    rng = np.random.default_rng(seed)
    normals, offsets, inlier_share, rms = [], [], [], []
    for count, frame in enumerate(corrected_frames(frames, correction), start=1):
        points, _, _ = roi_points(frame, roi)
        if len(points) >= MIN_PLANE_POINTS:
            plane, inliers = ransac(points, _threshold_mm(points), rng)
            normals.append(plane.normal)
            offsets.append(plane.offset_mm)
            inlier_share.append(float(inliers.mean()))
            rms.append(float(np.sqrt(np.mean(plane.residuals(points[inliers]) ** 2))))
        if max_frames is not None and count >= max_frames:
            break
    if not normals:
        raise SourceError(f"{input_name or 'input'}: no frame with enough depth in the ROI to find the ground")
    normal = np.mean(normals, axis=0)
    ground = Plane(normal / np.linalg.norm(normal), float(np.mean(offsets)))
    report = CheckReport("mount", input_name)
    below = float(ground.normal[1])  # cosine between "down" in the image and the plane's normal
    inliers_pct = 100.0 * float(np.mean(inlier_share))
    report.add("ground_inliers_pct", inliers_pct, "%", judge(100.0 - inliers_pct, 50.0, 75.0),
               ">= 50% pass, >= 25% warn", "ROI points on the ground plane")
    report.add("ground_rms_mm", float(np.mean(rms)), "mm")
    if below < 0.3:
        report.add("ground_below", below, "", "fail", "normal within 72 deg of image-down",
                   "the dominant plane is not below the camera")
        return report, None
    mount = mount_from_ground(ground)
    report.add("height_mm", mount.height_mm, "mm", note=f"sd {np.std(offsets):.3g} over {len(offsets)} frames")
    report.add("pitch_deg", mount.pitch_deg, "deg", note=pitch_note(mount.pitch_deg))
    report.add("roll_deg", mount.roll_deg, "deg", note=roll_note(mount.roll_deg))
    report.details.update(frames=len(offsets), roi=list(roi), mount=mount.model_dump(),
                          depth_correction=correction.model_dump() if correction else None)
    return report, mount
