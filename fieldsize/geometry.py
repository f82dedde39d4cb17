"""Pinhole projection, deprojection, the thin-lens size relation and depth-to-colour registration.

All lengths in millimetres unless a name says otherwise. Lens distortion is removed where a camera
model has it (OpenCV's Brown-Conrady), so the functions are exact for the pinhole model.
"""

from __future__ import annotations

import cv2
import numpy as np

from fieldsize.types import CameraIntrinsics, Extrinsics

_MAX_FOOTPRINT_PX = 8  # a depth pixel covers at most this many colour pixels a side


def _undistort(intr: CameraIntrinsics, uv: np.ndarray) -> np.ndarray:
    if not intr.has_distortion:
        return uv
    pts = cv2.undistortPoints(uv.reshape(-1, 1, 2).astype(np.float64), intr.matrix, np.array(intr.coeffs))
    return pts.reshape(-1, 2) * [intr.fx, intr.fy] + [intr.cx, intr.cy]


def deproject(intr: CameraIntrinsics, uv: np.ndarray, z_mm: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) with depth (N,) along z -> points (N, 3) in the camera frame (x right, y down)."""
    uv = _undistort(intr, np.asarray(uv, dtype=np.float64).reshape(-1, 2))
    z = np.asarray(z_mm, dtype=np.float64).reshape(-1)
    x = (uv[:, 0] - intr.cx) / intr.fx * z
    y = (uv[:, 1] - intr.cy) / intr.fy * z
    return np.stack([x, y, z], axis=1)


def project(intr: CameraIntrinsics, points: np.ndarray) -> np.ndarray:
    """Points (N, 3) in the camera frame -> pixels (N, 2). Points at z <= 0 give NaN."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(p[:, 2] > 0, p[:, 2], np.nan)
        if intr.has_distortion:
            uv, _ = cv2.projectPoints(
                p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), intr.matrix, np.array(intr.coeffs)
            )
            uv = uv.reshape(-1, 2)
            uv[np.isnan(z)] = np.nan
            return uv
        return np.stack([intr.fx * p[:, 0] / z + intr.cx, intr.fy * p[:, 1] / z + intr.cy], axis=1)


def thin_lens_size(z_mm: np.ndarray | float, size_px: np.ndarray | float, focal_px: float) -> np.ndarray:
    """Real size of an object of `size_px` pixels at distance z: s = z * s_px / f (seeds 000 and 002)."""
    return np.asarray(z_mm, dtype=np.float64) * np.asarray(size_px, dtype=np.float64) / float(focal_px)


def register_depth(
    depth: np.ndarray,
    depth_intr: CameraIntrinsics,
    color_intr: CameraIntrinsics,
    depth_to_color: Extrinsics,
    depth_scale: float,
) -> np.ndarray:
    """Re-project a depth image into the colour camera (z-buffered forward splat of each pixel's footprint).

    Returns uint16 depth in the same units, of the colour image's size, 0 where nothing maps; values are
    z in the colour camera. Each depth pixel's centre and four corners are moved to 3D at its depth,
    transformed and projected into colour. The pixel is written to every colour pixel whose centre lies
    in the box around its projected corners (to the pixel under its centre when that box holds no
    pixel centre), keeping the nearest value. Neighbouring footprints so tile the colour image: no holes
    where the colour camera has the higher resolution, no half-pixel shift at equal resolutions.
    """
    h, w = depth.shape
    if (w, h) != (depth_intr.width, depth_intr.height):
        raise ValueError(f"depth image is {w}x{h} but its intrinsics say {depth_intr.width}x{depth_intr.height}")
    out = np.zeros((color_intr.height, color_intr.width), np.uint16)
    vs, us = np.nonzero(depth)
    if vs.size == 0:
        return out
    z_mm = depth[vs, us].astype(np.float64) * depth_scale * 1000.0

    def to_color(du: float, dv: float) -> np.ndarray:
        pts_mm = deproject(depth_intr, np.stack([us + du, vs + dv], axis=1), z_mm)
        return depth_to_color.apply(pts_mm / 1000.0) * 1000.0

    centre = to_color(0.0, 0.0)
    c = project(color_intr, centre)
    corners = np.stack([project(color_intr, to_color(du, dv)) for du in (-0.5, 0.5) for dv in (-0.5, 0.5)])
    lo, hi = corners.min(axis=0), corners.max(axis=0)  # NaN (behind the camera) stays NaN
    ok = np.isfinite(c).all(axis=1) & np.isfinite(lo).all(axis=1) & np.isfinite(hi).all(axis=1)
    if not ok.any():
        return out
    c, lo, hi = c[ok], lo[ok], hi[ok]
    z_out = np.clip(np.round(centre[ok, 2] / 1000.0 / depth_scale), 1, 65535).astype(np.uint16)
    # Colour pixel k is covered when its centre is in [lo, hi); none covered -> the pixel under the centre.
    first = np.ceil(lo)
    last = np.ceil(hi) - 1
    empty = last < first
    first = np.where(empty, np.floor(c + 0.5), first)
    last = np.where(empty, first, last)
    span = np.clip(last - first, 0, _MAX_FOOTPRINT_PX - 1).astype(np.int64)
    # Footprints span a few pixels (the colour/depth focal ratio), so loop over offsets, not pixels.
    targets, values = [], []
    for dv in range(int(span[:, 1].max()) + 1):
        for du in range(int(span[:, 0].max()) + 1):
            uu = first[:, 0] + du
            vv = first[:, 1] + dv
            m = (du <= span[:, 0]) & (dv <= span[:, 1])
            m &= (uu >= 0) & (vv >= 0) & (uu < color_intr.width) & (vv < color_intr.height)
            targets.append(vv[m].astype(np.int64) * color_intr.width + uu[m].astype(np.int64))
            values.append(z_out[m])
    none = np.iinfo(np.uint32).max
    nearest = np.full(out.size, none, np.uint32)
    np.minimum.at(nearest, np.concatenate(targets), np.concatenate(values).astype(np.uint32))
    hit = nearest != none
    out.reshape(-1)[hit] = nearest[hit]
    return out


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box in a (N, 4) against every box in b (M, 4), xyxy."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    x1 = np.maximum(a[:, None, 0], b[None, :, 0])
    y1 = np.maximum(a[:, None, 1], b[None, :, 1])
    x2 = np.minimum(a[:, None, 2], b[None, :, 2])
    y2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(union > 0, inter / union, 0.0)
