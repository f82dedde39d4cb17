"""The `intrinsics` check: calibrate the colour camera from board views and compare with the stored intrinsics.

Thresholds: stored fx / fy more than 1% off the calibrated fail (warn above 0.5%); the principal point
more than 10 px off fails (warn above 5 px); an RMS reprojection error above 1 px fails (warn above
0.5 px), since a good board calibration reaches a few tenths of a pixel. The calibrated focal-length
imbalance ((fx - fy) / mean) warns above Intel's 0.2% and fails above 1%.
"""

from __future__ import annotations

from collections.abc import Iterable

import cv2
import numpy as np

from fieldsize.calibrate.board import BoardDetector, BoardError, BoardSpec, BoardView
from fieldsize.calibrate.report import CheckReport, judge
from fieldsize.types import CameraIntrinsics

MIN_VIEWS = 8
MIN_CORNERS = 6
# k1 and k2 only, no tangential terms: what seed 002 calibrated with (MATLAB defaults), and the most a
# couple of dozen board views pin down without trading focal length against distortion.
CALIBRATION_FLAGS = cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST


def detect_views(images: Iterable[tuple[str, np.ndarray]], spec: BoardSpec) -> tuple[list[BoardView], tuple[int, int]]:
    """The usable board views (>= MIN_CORNERS corners) among named RGB images, and the image size (w, h)."""
    detector = BoardDetector(spec)
    views: list[BoardView] = []
    size: tuple[int, int] | None = None
    for name, image in images:
        h, w = image.shape[:2]
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise BoardError(f"{name}: image is {w}x{h}, the first was {size[0]}x{size[1]}; calibrate one size at a time")
        view = detector.detect(image, name)
        if view is not None and len(view) >= MIN_CORNERS:
            views.append(view)
    if size is None:
        raise BoardError("no images to calibrate from")
    return views, size


def calibrate(views: list[BoardView], image_size: tuple[int, int]) -> tuple[CameraIntrinsics, float, list[float]]:
    """cv2.calibrateCamera over the views -> intrinsics, RMS reprojection error (px), per-view RMS (px)."""
    if len(views) < MIN_VIEWS:
        raise BoardError(f"only {len(views)} usable board views (need at least {MIN_VIEWS} with >= {MIN_CORNERS} "
                         "corners each): show the board in more positions and tilts")
    objects = [v.object_mm.astype(np.float32) for v in views]
    points = [v.image_px.astype(np.float32) for v in views]
    rms, k, dist, rvecs, tvecs = cv2.calibrateCamera(objects, points, image_size, None, None, flags=CALIBRATION_FLAGS)
    per_view = []
    for obj, img, r, t in zip(objects, points, rvecs, tvecs):
        projected, _ = cv2.projectPoints(obj, r, t, k, dist)
        per_view.append(float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - img) ** 2, axis=1)))))
    d = dist.reshape(-1)
    coeffs = (float(d[0]), float(d[1]), float(d[2]), float(d[3]), float(d[4]) if d.size > 4 else 0.0)
    intrinsics = CameraIntrinsics(image_size[0], image_size[1], float(k[0, 0]), float(k[1, 1]), float(k[0, 2]),
                                  float(k[1, 2]), coeffs)
    return intrinsics, float(rms), per_view


def focal_imbalance_pct(intr: CameraIntrinsics) -> float:
    return 100.0 * (intr.fx - intr.fy) / ((intr.fx + intr.fy) / 2.0)


def check_intrinsics(views: list[BoardView], image_size: tuple[int, int], stored: CameraIntrinsics | None,
                     input_name: str, spec: BoardSpec) -> CheckReport:
    """Calibrate, then judge the fit and (when known) the stored intrinsics against it."""
    calibrated, rms, per_view = calibrate(views, image_size)
    report = CheckReport("intrinsics", input_name)
    report.add("views", len(views), note=f"{spec.describe()}; {sum(len(v) for v in views)} corners")
    report.add("rms_reprojection_px", rms, "px", judge(rms, 0.5, 1.0), "warn > 0.5, fail > 1")
    imbalance = focal_imbalance_pct(calibrated)
    report.add("focal_imbalance_pct", imbalance, "%", judge(abs(imbalance), 0.2, 1.0), "|.| warn > 0.2, fail > 1",
               "calibrated (fx - fy) / mean")
    for name in ("fx", "fy", "cx", "cy"):
        report.add(name, getattr(calibrated, name), "px")
    report.details = {
        "calibrated": calibrated.to_dict(),
        "per_view_rms_px": {v.name: e for v, e in zip(views, per_view)},
        "board": spec.describe(),
        "board_spec": spec.to_dict(),
    }
    if stored is None:
        return report
    if (stored.width, stored.height) != image_size:
        raise BoardError(f"the stored intrinsics are for {stored.width}x{stored.height} images, the views are "
                         f"{image_size[0]}x{image_size[1]}")
    report.details["stored"] = stored.to_dict()
    report.add("stored_focal_imbalance_pct", focal_imbalance_pct(stored), "%")
    for name in ("fx", "fy"):
        diff = 100.0 * (getattr(stored, name) - getattr(calibrated, name)) / getattr(calibrated, name)
        report.add(f"{name}_diff_pct", diff, "%", judge(abs(diff), 0.5, 1.0), "|.| warn > 0.5, fail > 1",
                   "stored vs calibrated")
    offset = float(np.hypot(stored.cx - calibrated.cx, stored.cy - calibrated.cy))
    report.add("principal_point_offset_px", offset, "px", judge(offset, 5.0, 10.0), "warn > 5, fail > 10",
               f"stored - calibrated = ({stored.cx - calibrated.cx:+.1f}, {stored.cy - calibrated.cy:+.1f})")
    return report
