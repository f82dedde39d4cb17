"""The `registration` check: is depth registered to colour? A board seen in both answers it as numbers.

Per frame, the board's corners in the colour image and solvePnP (colour intrinsics) give the board plane
in 3D and its outline in the image. The aligned depth is compared with both:

(a) 3D: a plane fitted to the depth inside the board (one square in from its edge) against the PnP plane:
    the median distance of the depth points from it (mm, + when depth is farther) and the angle between
    the normals. Pass within 1% of the distance (warn), fail beyond 2% (the D435's spec at 2 m); the angle
    warns above 2 degrees and fails above 5.
(b) 2D: the region where depth shows the board plate (the connected pixels within a tolerance of the
    depth plane, holes filled) against the plate's projected outline (the board and its `plate_margin_mm`): the shift between their centroids,
    in px and in mm at the depth of the board's centre (the extrinsic's own error, whatever the distance).
    Each passes below 2 (px, mm), warns to 4 and fails above. The plate must
    stand free of its background in depth (a board flat on a wall has no depth edge to compare); the
    plate's border must be given when it has one.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from fieldsize.calibrate.board import BoardDetector, BoardError, BoardSpec
from fieldsize.calibrate.report import CheckReport, judge
from fieldsize.types import CameraIntrinsics, Frame

MIN_CORNERS = 6
MIN_DEPTH_POINTS = 200
PLANE_TOLERANCE_MM = 10.0  # at least; widened to 4 sigma of the depth's own scatter about its plane


@dataclass(frozen=True)
class FrameRegistration:
    index: int
    distance_mm: float  # camera to the board plane, from the colour pose
    plane_offset_mm: float
    plane_angle_deg: float
    shift_px: tuple[float, float] | None  # depth region centroid minus colour outline centroid; None: no depth edge
    shift_mm: tuple[float, float] | None = None  # the same shift in mm at the depth of the board's centre


def board_pose(object_mm: np.ndarray, image_px: np.ndarray, intr: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Board-to-camera rotation (3, 3) and translation (3,) in mm."""
    ok, rvec, tvec = cv2.solvePnP(object_mm, image_px, intr.matrix, np.asarray(intr.coeffs), flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise BoardError("solvePnP found no board pose")
    ok, rvec, tvec = cv2.solvePnP(object_mm, image_px, intr.matrix, np.asarray(intr.coeffs), rvec, tvec,
                                  useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
    return cv2.Rodrigues(rvec)[0], tvec.reshape(3)


def _project(points_mm: np.ndarray, rotation: np.ndarray, translation: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    projected, _ = cv2.projectPoints(points_mm, cv2.Rodrigues(rotation)[0], translation, intr.matrix,
                                     np.asarray(intr.coeffs))
    return projected.reshape(-1, 2)


def _polygon_mask(polygon_px: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    cv2.fillPoly(mask, [np.round(polygon_px * 256).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=8)
    return mask.astype(bool)


def _polygon_centroid(polygon_px: np.ndarray) -> np.ndarray:
    x, y = polygon_px[:, 0], polygon_px[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = cross.sum() / 2.0
    return np.array([((x + np.roll(x, -1)) * cross).sum(), ((y + np.roll(y, -1)) * cross).sum()]) / (6.0 * area)


def _rays(intr: CameraIntrinsics, shape: tuple[int, int]) -> np.ndarray:
    v, u = np.mgrid[0:shape[0], 0:shape[1]]
    return np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones(shape)], axis=-1)


def _fit_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares plane with one round of outlier removal: (normal towards +z, centroid, residual sigma)."""
    keep = np.ones(len(points), bool)
    for _ in range(2):
        centroid = points[keep].mean(axis=0)
        normal = np.linalg.svd(points[keep] - centroid, full_matrices=False)[2][2]
        normal = normal if normal[2] > 0 else -normal
        residual = (points - centroid) @ normal
        sigma = 1.4826 * float(np.median(np.abs(residual[keep])))
        keep = np.abs(residual) <= max(3.0 * sigma, 1.0)
    return normal, centroid, sigma


def _depth_region_centroid(on_plane: np.ndarray, inner: np.ndarray, window: tuple[slice, slice]) -> np.ndarray | None:
    """Centroid (u, v) of the connected on-plane region that holds the board's inner area, holes filled;
    None when that region reaches the window's border (the board does not stand free of its background)."""
    rows, cols = window
    crop = on_plane[rows, cols].astype(np.uint8)
    count, labels = cv2.connectedComponents(crop, connectivity=4)
    if count < 2:
        return None
    votes = np.bincount(labels[inner[rows, cols]], minlength=count)
    votes[0] = 0
    region = labels == int(np.argmax(votes))
    if region[0].any() or region[-1].any() or region[:, 0].any() or region[:, -1].any():
        return None
    contours, _ = cv2.findContours(region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    filled = np.zeros_like(crop)
    cv2.drawContours(filled, contours, -1, 1, thickness=cv2.FILLED)
    m = cv2.moments(filled, binaryImage=True)
    return np.array([m["m10"] / m["m00"] + cols.start, m["m01"] / m["m00"] + rows.start])


def frame_registration(frame: Frame, detector: BoardDetector) -> FrameRegistration | None:
    """The frame's numbers, or None when the board or enough depth on it is missing."""
    view = detector.detect(frame.color)
    if view is None or len(view) < MIN_CORNERS:
        return None
    spec, intr, shape = detector.spec, frame.intrinsics, frame.shape
    rotation, translation = board_pose(view.object_mm, view.image_px, intr)
    normal = rotation[:, 2] if rotation[2, 2] > 0 else -rotation[:, 2]
    distance = float(normal @ translation)

    depth = frame.depth_mm().astype(np.float64)
    rays = _rays(intr, shape)
    inner = _polygon_mask(_project(spec.outline_mm(spec.square_mm), rotation, translation, intr), shape) & (depth > 0)
    if inner.sum() < MIN_DEPTH_POINTS:
        return None
    points = rays[inner] * depth[inner][:, None]
    depth_normal, depth_centroid, sigma = _fit_plane(points)
    offset = float(np.median((points - translation) @ normal))
    angle = float(np.degrees(np.arccos(min(1.0, abs(float(normal @ depth_normal))))))

    outline = _project(spec.outline_mm(-spec.plate_margin_mm), rotation, translation, intr)
    with np.errstate(divide="ignore", invalid="ignore"):
        plane_z = (depth_normal @ depth_centroid) / (rays @ depth_normal)
    on_plane = (depth > 0) & (np.abs(depth - plane_z) < max(PLANE_TOLERANCE_MM, 4.0 * sigma))
    lo, hi = outline.min(axis=0), outline.max(axis=0)
    margin = max(20.0, 0.25 * float((hi - lo).max()))
    window = (slice(max(int(lo[1] - margin), 0), min(int(hi[1] + margin) + 1, shape[0])),
              slice(max(int(lo[0] - margin), 0), min(int(hi[0] + margin) + 1, shape[1])))
    centroid = _depth_region_centroid(on_plane, inner, window)
    shift = None if centroid is None else tuple(float(s) for s in centroid - _polygon_centroid(outline))
    centre_z = float((rotation @ (np.append(spec.size_mm, 0.0) / 2) + translation)[2])
    shift_mm = None if shift is None else (shift[0] * centre_z / intr.fx, shift[1] * centre_z / intr.fy)
    return FrameRegistration(frame.index, distance, offset, angle, shift, shift_mm)  # type: ignore[arg-type]


def check_registration(frames: Iterable[Frame], spec: BoardSpec, input_name: str, max_frames: int = 30) -> CheckReport:
    """Median of the per-frame numbers over the first `max_frames` frames that show the board."""
    detector = BoardDetector(spec)
    results: list[FrameRegistration] = []
    seen = 0
    for frame in frames:
        seen += 1
        result = frame_registration(frame, detector)
        if result is not None:
            results.append(result)
        if len(results) >= max_frames:
            break
    if not results:
        raise BoardError(f"the board ({spec.describe()}) was not found with depth on it in any of {seen} frames")
    distance = float(np.median([r.distance_mm for r in results]))
    offset = float(np.median([r.plane_offset_mm for r in results]))
    angle = float(np.median([r.plane_angle_deg for r in results]))

    report = CheckReport("registration", input_name)
    report.add("frames", len(results), note=f"of {seen} read; {spec.describe()}")
    report.add("board_distance_mm", distance, "mm", note="from the colour pose")
    report.add("plane_offset_mm", offset, "mm", judge(abs(offset), 0.01 * distance, 0.02 * distance),
               "|.| warn > 1%, fail > 2% of distance", "depth minus colour board plane (+: depth farther)")
    report.add("plane_angle_deg", angle, "deg", judge(angle, 2.0, 5.0), "warn > 2, fail > 5")
    shifts = np.array([r.shift_px for r in results if r.shift_px is not None])
    report.details = {"board_spec": spec.to_dict(), "per_frame": [
        {"index": r.index, "distance_mm": r.distance_mm, "plane_offset_mm": r.plane_offset_mm,
         "plane_angle_deg": r.plane_angle_deg, "shift_px": r.shift_px, "shift_mm": r.shift_mm} for r in results]}
    if not len(shifts):
        report.add("alignment_error_px", None, "px", "warn", "warn > 2, fail > 4",
                   "the board does not stand free of its background in depth: no depth edge to align")
        return report
    dx, dy = (float(v) for v in np.median(shifts, axis=0))
    error = float(np.hypot(dx, dy))
    report.add("alignment_error_px", error, "px", judge(error, 2.0, 4.0), "warn > 2, fail > 4",
               f"depth - colour = ({dx:+.2f}, {dy:+.2f}) px over {len(shifts)} frames")
    # In mm the shift is the registration's own error, whatever the distance it was seen at: a
    # translation error e in the depth-to-colour extrinsic moves depth by f * e / z pixels.
    mm = np.array([r.shift_mm for r in results if r.shift_mm is not None])
    error_mm = float(np.hypot(*np.median(mm, axis=0)))
    report.add("alignment_error_mm", error_mm, "mm", judge(error_mm, 2.0, 4.0), "warn > 2, fail > 4",
               "at the depth of the board's centre")
    report.add("alignment_dx_px", dx, "px")
    report.add("alignment_dy_px", dy, "px")
    return report
