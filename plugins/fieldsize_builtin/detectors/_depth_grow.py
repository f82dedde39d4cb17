"""Grow a colour blob to the whole fruit it lies on, along the fruit's own depth surface.

A breaker shows its colour on a patch (a blush), and a fruit in shade or under a leaf's shadow shows it on
part of its face only: the colour mask then holds a piece of the fruit, and the fruit is sized as that
piece. Depth does not stop there: the fruit's surface runs on smoothly from the patch to the fruit's rim,
where it steps back to whatever is behind. Growing the blob over neighbouring pixels whose depth
differs by no more than a smooth surface allows (a flood fill with a floating range) finds the fruit's
silhouette, whatever its colour.

A growth is kept only where it behaves like a fruit: it stops by itself inside a disc one largest fruit
across around the patch (a fill that reaches the disc has run on to a leaf, a stem or the ground), it is
convex, a sphere fits its surface (two fruit grown into one fit none), and it is larger than the patch
(otherwise nothing changes). Pixels of the other blobs and pixels without depth are never taken.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fieldsize.types import CameraIntrinsics
from fieldsize_builtin.detectors._depth_split import D435_BASELINE_MM, D435_SUBPIXEL_PX, stereo_sigma_mm

# A smooth surface steps by at most this many pixel footprints between neighbours: a slope of 72 degrees,
# which a sphere reaches within the outer 5 % of its radius (the rim's last pixel or two are left out).
SLOPE_STEPS = 3.0
MIN_STEP_MM = 2.0  # below the depth's quantisation and the smoothest stereo noise
LEAK_SHARE = 0.02  # of the grown region's border that may touch the disc before the growth counts as a leak
MIN_SOLIDITY = 0.85  # a fruit's silhouette is convex; a leaf or a stem taken with it is not
# The opening that cuts thin strips off the fill, as a share of the patch's own diameter.
NECK_SHARE = 0.15
MIN_GAIN = 1.15  # a growth smaller than this (of the patch's area) is the rim the colour missed: kept as it was
# The grown surface is one fruit's: a sphere fits it to within this share of its radius (a tomato 27 %
# flatter than round is within 7 %), plus twice the depth noise. Two fruit grown into one fit no sphere.
SPHERE_RMS_SHARE = 0.08
_FIT_POINTS = 3000  # pixels the sphere is fitted to, at most
_FILL_VALUE = 2


@dataclass(frozen=True)
class Grown:
    box: tuple[int, int, int, int]  # x1, y1, x2, y2 (exclusive) in the frame
    mask: np.ndarray  # bool, the box's size


def _noise_mm(z_mm: float, depth_fx: float) -> float:
    return float(stereo_sigma_mm(np.float64(z_mm), depth_fx, D435_BASELINE_MM, D435_SUBPIXEL_PX))


def _sphere_misfit(points: np.ndarray) -> tuple[float, float]:
    """RMS distance (mm) of 3-D points from their least-squares sphere, and its radius (mm)."""
    a = np.column_stack([2.0 * points, np.ones(len(points))])
    b = (points * points).sum(axis=1)
    (cx, cy, cz, d), *_ = np.linalg.lstsq(a, b, rcond=None)
    centre = np.array([cx, cy, cz])
    radius = float(np.sqrt(max(d + centre @ centre, 0.0)))
    return float(np.sqrt(np.mean((np.linalg.norm(points - centre, axis=1) - radius) ** 2))), radius


def _trimmed(filled: np.ndarray, patch: np.ndarray) -> np.ndarray:
    """The fill less the thin strips it ran along (a neighbour's rim that its own blob left out, a stalk):
    an opening a few pixels wider than such a strip, then the part that holds the patch, and the patch."""
    diameter = NECK_SHARE * np.sqrt(4.0 * np.count_nonzero(patch) / np.pi)
    size = max(3, 2 * int(diameter / 2) + 1)
    opened = cv2.morphologyEx(filled.view(np.uint8), cv2.MORPH_OPEN,
                              cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)))
    _, labels = cv2.connectedComponents(opened | patch.view(np.uint8), connectivity=4, ltype=cv2.CV_32S)
    return np.isin(labels, np.unique(labels[patch])) & (labels > 0)


def grow_in_depth(
    depth_mm: np.ndarray,
    patch: np.ndarray,
    box: tuple[int, int, int, int],
    claimed: np.ndarray,
    own_label: int,
    intrinsics: CameraIntrinsics,
    depth_fx: float,
    max_fruit_mm: float,
) -> Grown | None:
    """The fruit under `patch` (bool, the size of `box` in the frame), grown over `depth_mm` (float32, the
    frame's, 0 where there is none), never into another blob's pixels (`claimed`: frame-sized labels, 0
    where no blob is, `own_label` on the patch's); None when the growth is not a fruit or adds nothing."""
    x1, y1, x2, y2 = box
    inside = depth_mm[y1:y2, x1:x2][patch]
    inside = inside[inside > 0]
    if inside.size < 4:
        return None
    z = float(np.median(inside))
    footprint_mm = z / intrinsics.fx
    step_mm = max(MIN_STEP_MM, SLOPE_STEPS * footprint_mm) + _noise_mm(z, depth_fx)
    # The patch lies somewhere on the fruit: the fruit lies within one largest fruit's width of its centre.
    ys, xs = np.nonzero(patch)
    cx, cy = float(xs.mean()) + x1, float(ys.mean()) + y1
    reach = max_fruit_mm / footprint_mm
    h, w = depth_mm.shape
    wx1, wy1 = min(x1, max(0, int(cx - reach) - 1)), min(y1, max(0, int(cy - reach) - 1))
    wx2, wy2 = max(x2, min(w, int(cx + reach) + 2)), max(y2, min(h, int(cy + reach) + 2))
    window = depth_mm[wy1:wy2, wx1:wx2]
    disc = np.zeros(window.shape, np.uint8)
    cv2.circle(disc, (round(cx) - wx1, round(cy) - wy1), int(reach), 1, -1)
    patch_in_window = np.zeros(window.shape, bool)
    patch_in_window[y1 - wy1 : y2 - wy1, x1 - wx1 : x2 - wx1] = patch
    # A pixel of the patch itself whose depth is nearest its median: the fill starts on the fruit's surface.
    rows, cols = np.nonzero(patch_in_window & (window > 0))
    k = int(np.argmin(np.abs(window[rows, cols] - z)))
    seed = (int(cols[k]), int(rows[k]))
    fence = np.ones((window.shape[0] + 2, window.shape[1] + 2), np.uint8)  # floodFill's mask: 0 may be filled
    fence[1:-1, 1:-1] = (disc == 0) | (window <= 0) | ((claimed[wy1:wy2, wx1:wx2] != 0) & (claimed[wy1:wy2, wx1:wx2] != own_label))
    flags = 4 | cv2.FLOODFILL_MASK_ONLY | (_FILL_VALUE << 8)
    cv2.floodFill(np.ascontiguousarray(window, np.float32), fence, seed, 0, step_mm, step_mm, flags)
    grown = _trimmed((fence[1:-1, 1:-1] == _FILL_VALUE) | patch_in_window, patch_in_window)
    area = int(np.count_nonzero(grown))
    if area < MIN_GAIN * np.count_nonzero(patch):
        return None
    border = cv2.dilate(grown.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool) & ~grown
    if np.count_nonzero(border & (disc == 0)) > LEAK_SHARE * max(np.count_nonzero(border), 1):
        return None
    contours, _ = cv2.findContours(grown.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    outline = max(contours, key=cv2.contourArea)
    hull_area = cv2.contourArea(cv2.convexHull(outline))
    if hull_area <= 0 or cv2.contourArea(outline) / hull_area < MIN_SOLIDITY:
        return None
    gx, gy, gw, gh = cv2.boundingRect(outline)
    if max(gw, gh) * footprint_mm > max_fruit_mm:
        return None
    rows, cols = np.nonzero(grown & (window > 0))
    if rows.size > _FIT_POINTS:
        pick = np.linspace(0, rows.size - 1, _FIT_POINTS).astype(np.intp)
        rows, cols = rows[pick], cols[pick]
    zs = window[rows, cols].astype(np.float64)
    points = np.column_stack([(cols + wx1 - intrinsics.cx) * zs / intrinsics.fx,
                              (rows + wy1 - intrinsics.cy) * zs / intrinsics.fy, zs])
    misfit, radius = _sphere_misfit(points)
    if misfit > SPHERE_RMS_SHARE * radius + 2.0 * _noise_mm(z, depth_fx) or radius > max_fruit_mm:
        return None
    silhouette = np.zeros((gh, gw), np.uint8)  # the outline filled: holes without depth (highlights) are fruit
    cv2.drawContours(silhouette, [outline - [gx, gy]], -1, 1, thickness=cv2.FILLED)
    return Grown((wx1 + gx, wy1 + gy, wx1 + gx + gw, wy1 + gy + gh), silhouette.view(bool))
