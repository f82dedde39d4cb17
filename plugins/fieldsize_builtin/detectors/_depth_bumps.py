"""Regions that stand out in depth: where a fruit may hang whatever its colour.

A fruit is a body in front of what lies around it. Grey-level closing of the depth image with a square wider
than the largest fruit fills every such body's footprint with the depth of what surrounds it, so the
closing less the depth is how far each pixel stands in front of its surroundings (a black top-hat). A sphere
of radius r stands about r in front of its rim's surroundings; a plane, however tilted, and a fruit-sized dent
stand out by nothing. Pixels standing out by more than half the smallest fruit's radius, and by more than
the depth noise allows, are the candidates.

They are only candidates: leaves in front of the ground stand out too. What is offered from here is judged by
the depth check like any weak evidence (convex, in front along its outline, of a plausible size).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from fieldsize_builtin.detectors._depth_split import D435_BASELINE_MM, D435_SUBPIXEL_PX, stereo_sigma_mm

NOISE_SIGMAS = 4.0  # a pixel stands out where it is nearer than its surroundings by this many noise sigmas
RADIUS_SHARE = 0.5  # ... and by this share of the smallest fruit's radius (a sphere stands out by its radius)
GRID_LONG_SIDE_PX = 160  # the surroundings are estimated on depth this coarse (each pixel is still judged on its own)
NEAR_PERCENTILE = 5  # of the frame's depth: where the largest fruit would look largest
MAX_KERNEL_PX = 161
_SPECK = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))
SMOOTHING_PX = 1.0  # Gaussian sigma of the averaging before the closing, in coarse pixels


def standing_out(depth_mm: np.ndarray, fx: float, depth_fx: float, size_mm: tuple[float, float]) -> np.ndarray:
    """uint8 mask (255 = set), `depth_mm`'s shape, of the pixels standing in front of their surroundings as a
    fruit of `size_mm` (smallest, largest diameter) would. `fx` is the focal length of `depth_mm`'s pixel grid,
    `depth_fx` the depth camera's (its noise). Pixels without depth (0) are never set and never count as
    surroundings."""
    h, w = depth_mm.shape
    valid = depth_mm > 0
    q = max(1, math.ceil(max(h, w) / GRID_LONG_SIDE_PX))
    coarse = cv2.resize(depth_mm.astype(np.float32, copy=False), (max(1, w // q), max(1, h // q)),
                        interpolation=cv2.INTER_NEAREST)
    have = coarse > 0
    known_depths = coarse[have]
    if known_depths.size < 16:
        return np.zeros((h, w), np.uint8)
    k = int(known_depths.size * NEAR_PERCENTILE / 100)
    near = float(np.partition(known_depths, k)[k])
    kernel_px = min(MAX_KERNEL_PX, 2 * int(fx / q * size_mm[1] / max(near, 1.0) / 2) + 3)
    # A square, not a disc: OpenCV runs a rectangle as two fast 1-D passes, and any fruit fits in either.
    square = cv2.getStructuringElement(cv2.MORPH_RECT, (kernel_px, kernel_px))
    # The closing runs on smoothed depth: of raw noise it would take the highest peaks.
    smooth = _smoothed(coarse, have)
    m = kernel_px // 2 + 1
    padded, known = _continued(smooth, have, m)
    # No depth must not look like surroundings: holes take no value in the dilation (they never raise a
    # maximum) and the largest depth in the erosion (they never lower its minimum).
    dilated = cv2.dilate(np.where(known, padded, 0.0).astype(np.float32), square)
    closed = cv2.erode(np.where(known, dilated, float(known_depths.max())).astype(np.float32), square)
    # Judged on the frame's grid: how near a pixel must be to stand out, interpolated from the coarse grid,
    # against each pixel's own depth as measured (smoothing would spread a fruit's near depth past its outline).
    surroundings = np.ascontiguousarray(closed[m:-m, m:-m])
    least = np.maximum(np.float32(RADIUS_SHARE * size_mm[0] / 2),
                       np.float32(NOISE_SIGMAS) * stereo_sigma_mm(surroundings, depth_fx, D435_BASELINE_MM,
                                                                  D435_SUBPIXEL_PX))
    nearer_than = cv2.resize(surroundings - least, (w, h), interpolation=cv2.INTER_LINEAR)
    bumps = ((depth_mm < nearer_than) & valid).view(np.uint8) * np.uint8(255)
    return cv2.morphologyEx(bumps, cv2.MORPH_OPEN, _SPECK)  # single pixels of noise


def _smoothed(depth: np.ndarray, have: np.ndarray) -> np.ndarray:
    """`depth` averaged over a few neighbours with depth (0 where it has none): the closing takes the
    maximum of what it covers, so unsmoothed noise alone would rise above its mean by a few sigma."""
    weight = cv2.GaussianBlur(have.astype(np.float32), (0, 0), SMOOTHING_PX)
    total = cv2.GaussianBlur(np.where(have, depth, 0.0).astype(np.float32), (0, 0), SMOOTHING_PX)
    return np.where(have, total / np.maximum(weight, 1e-6), 0.0).astype(np.float32)


def _continued(depth: np.ndarray, have: np.ndarray, margin: int) -> tuple[np.ndarray, np.ndarray]:
    """`depth` continued `margin` pixels past every edge by point reflection through the edge pixel
    (2 f(edge) - f(mirror)), and where that continuation has depth. A plane, however tilted, runs on as the same
    plane, so the frame's edge makes no rise of its own; a fruit at the edge is mirrored into a dent."""
    def border(image: np.ndarray, kind: int) -> np.ndarray:
        return cv2.copyMakeBorder(image, margin, margin, margin, margin, kind)

    mirrored = border(depth, cv2.BORDER_REFLECT_101)
    edge = border(depth, cv2.BORDER_REPLICATE)
    known_mask = have.view(np.uint8)
    known = (border(known_mask, cv2.BORDER_REFLECT_101) > 0) & (border(known_mask, cv2.BORDER_REPLICATE) > 0)
    padded = (2.0 * edge - mirrored).astype(np.float32)  # inside the frame: 2 f - f, the depth itself
    return padded, known & (padded > 0)

