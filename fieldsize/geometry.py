"""Pinhole projection, deprojection, the thin-lens size relation and depth-to-colour registration.

All lengths in millimetres unless a name says otherwise. Lens distortion is removed where a camera
model has it (OpenCV's Brown-Conrady), so the functions are exact for the pinhole model.
"""

from __future__ import annotations

import cv2
import numpy as np

from fieldsize.types import CameraIntrinsics, Extrinsics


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
    """Re-project a depth image into the colour camera (z-buffered forward splat, 2x2 footprint).

    Returns uint16 depth in the same units, of the colour image's size, 0 where nothing maps. Each depth
    pixel is moved to 3D, transformed, projected into colour and written to the pixels its footprint
    covers, keeping the nearest value, which avoids the holes a one-pixel splat leaves when the colour
    camera has the higher resolution.
    """
    h, w = depth.shape
    if (w, h) != (depth_intr.width, depth_intr.height):
        raise ValueError(f"depth image is {w}x{h} but its intrinsics say {depth_intr.width}x{depth_intr.height}")
    vs, us = np.nonzero(depth)
    if vs.size == 0:
        return np.zeros((color_intr.height, color_intr.width), np.uint16)
    z_m = depth[vs, us].astype(np.float64) * depth_scale
    # Two opposite corners of each depth pixel bound where it lands in colour.
    out = np.zeros((color_intr.height, color_intr.width), np.uint16)
    best = np.full(out.shape, np.inf)
    corners = []
    for du in (-0.5, 0.5):
        uv = np.stack([us + du, vs + du], axis=1)
        pts = deproject(depth_intr, uv, z_m * 1000.0) / 1000.0
        pts = depth_to_color.apply(pts)
        corners.append(project(color_intr, pts * 1000.0))
    a, b = corners
    centre = depth_to_color.apply(deproject(depth_intr, np.stack([us, vs], axis=1), z_m * 1000.0) / 1000.0)
    z_color = np.clip(np.round(centre[:, 2] / depth_scale), 1, 65535).astype(np.uint16)
    u0 = np.floor(np.minimum(a[:, 0], b[:, 0]) + 0.5)
    v0 = np.floor(np.minimum(a[:, 1], b[:, 1]) + 0.5)
    u1 = np.floor(np.maximum(a[:, 0], b[:, 0]) - 0.5)
    v1 = np.floor(np.maximum(a[:, 1], b[:, 1]) - 0.5)
    ok = np.isfinite(u0) & np.isfinite(v0)
    u0, v0, u1, v1, zv = u0[ok], v0[ok], np.maximum(u1[ok], u0[ok]), np.maximum(v1[ok], v0[ok]), z_color[ok]
    # Footprints are small (usually 1-2 px a side), so loop over the few offsets rather than pixels.
    span_u = int(min(np.max(u1 - u0, initial=0), 4))
    span_v = int(min(np.max(v1 - v0, initial=0), 4))
    for dv in range(span_v + 1):
        for du in range(span_u + 1):
            uu = u0 + du
            vv = v0 + dv
            m = (uu <= u1) & (vv <= v1) & (uu >= 0) & (vv >= 0) & (uu < color_intr.width) & (vv < color_intr.height)
            ui, vi, zi = uu[m].astype(np.int64), vv[m].astype(np.int64), zv[m]
            order = np.argsort(-zi.astype(np.int64), kind="stable")  # far first, so near ones win on write
            ui, vi, zi = ui[order], vi[order], zi[order]
            nearer = zi < best[vi, ui]
            out[vi[nearer], ui[nearer]] = zi[nearer]
            best[vi[nearer], ui[nearer]] = zi[nearer]
    return out
