"""Helpers the built-in plugins share: 1-D k-means, box centres and regions, thin-lens results, moment ellipse.

Pixel conventions. Detection boxes use pixel-edge coordinates: a box covering columns c0..c1 is
x1 = c0, x2 = c1 + 1, so `x2 - x1` is the width in pixels and `Detections.box_slices` selects exactly
those columns. Camera intrinsics (and so `DepthSamples.pixel`) put pixel centres at integer
coordinates, so a box's centre in intrinsics coordinates is its edge-coordinate centre minus half a pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from fieldsize.geometry import deproject, thin_lens_size
from fieldsize.types import DepthSamples, Detections, Flag, Frame, Measurements


def box_center_pixel(detections: Detections) -> np.ndarray:
    """(N, 2) box centres as pixel coordinates of the intrinsics (pixel centres at integers)."""
    return detections.center - 0.5


def center_index(center_px: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Row and column of the pixel holding each centre (N, 2), clipped to the image."""
    h, w = shape
    cols = np.clip(np.floor(center_px[:, 0] + 0.5), 0, w - 1).astype(np.intp)
    rows = np.clip(np.floor(center_px[:, 1] + 0.5), 0, h - 1).astype(np.intp)
    return rows, cols


def inner_slices(region: tuple[slice, slice], fraction: float) -> tuple[slice, slice]:
    """The central `fraction` of a box's width and height (at least one pixel)."""
    out = []
    for s in region:
        length = s.stop - s.start
        keep = max(1, int(round(length * fraction)))
        start = s.start + (length - keep) // 2
        out.append(slice(start, start + keep))
    return out[0], out[1]


def valid_fraction(depth_roi: np.ndarray) -> float:
    """Fraction of pixels with non-zero depth."""
    return float(np.count_nonzero(depth_roi)) / depth_roi.size if depth_roi.size else 0.0


@dataclass(frozen=True)
class Clusters1D:
    """Result of `kmeans_1d`: clusters ordered by centre, each holding a contiguous interval of values."""

    centers: np.ndarray  # (k,) ascending
    upper: np.ndarray  # (k,) largest value in each cluster (clusters are intervals in 1-D)
    counts: np.ndarray  # (k,) number of values in each cluster
    inertia: float

    def members(self, values: np.ndarray, cluster: int) -> np.ndarray:
        """Boolean mask of `values` that belong to `cluster` (does not exclude invalid zeros)."""
        low = -np.inf if cluster == 0 else self.upper[cluster - 1]
        return (values > low) & (values <= self.upper[cluster])


def kmeans_1d(
    values: np.ndarray, k: int, *, max_iter: int = 30, attempts: int = 1, seed: int = 0
) -> Clusters1D | None:
    """Lloyd k-means of non-negative integers (raw depth units), deterministic.

    Works on the histogram of the values: in one dimension every cluster is an interval of the sorted
    values, so one iteration is a few `searchsorted` calls on cumulative sums, whatever the pixel count.
    The first attempt starts from a bisecting split (repeatedly cut the interval with the largest
    squared error at its best point), which in 1-D lands close to the global optimum; further attempts
    start from k-means++ seeds drawn with `seed`. The attempt with the lowest inertia wins. Returns
    None when there are no values.
    """
    v = np.asarray(values).ravel()
    if v.size == 0:
        return None
    lo = int(v.min())
    hist = np.bincount((v - lo).astype(np.intp))
    levels = np.flatnonzero(hist)
    x = (levels + lo).astype(np.float64)
    w = hist[levels].astype(np.float64)
    k = max(1, min(k, x.size))
    cw = np.concatenate(([0.0], np.cumsum(w)))
    cwx = np.concatenate(([0.0], np.cumsum(w * x)))
    cwxx = np.concatenate(([0.0], np.cumsum(w * x * x)))

    def sse(a: np.ndarray | int, b: np.ndarray | int) -> np.ndarray:
        """Squared error of the values in levels [a, b) about their mean (0 for an empty interval)."""
        s = cwx[b] - cwx[a]
        return cwxx[b] - cwxx[a] - s * s / np.maximum(cw[b] - cw[a], 1.0)

    def segments(centers: np.ndarray) -> np.ndarray:
        cuts = np.searchsorted(x, (centers[:-1] + centers[1:]) / 2.0, side="right")
        return np.concatenate(([0], cuts, [x.size]))

    def lloyd(centers: np.ndarray) -> tuple[np.ndarray, float]:
        for _ in range(max_iter):
            edges = segments(centers)
            n = cw[edges[1:]] - cw[edges[:-1]]
            s = cwx[edges[1:]] - cwx[edges[:-1]]
            new = np.sort(np.where(n > 0, s / np.maximum(n, 1.0), centers))
            if np.array_equal(new, centers):
                break
            centers = new
        edges = segments(centers)
        return edges, float(np.sum(sse(edges[:-1], edges[1:])))

    def bisecting_init() -> np.ndarray:
        edges, errors = [0, x.size], [float(sse(0, x.size))]
        for _ in range(k - 1):
            j = max(range(len(errors)), key=errors.__getitem__)
            a, b = edges[j], edges[j + 1]
            if b - a < 2 or errors[j] <= 0:  # only single-level intervals are left
                break
            t = np.arange(a + 1, b)
            left, right = sse(a, t), sse(t, b)
            best = int(np.argmin(left + right))
            edges.insert(j + 1, int(t[best]))
            errors[j : j + 1] = [float(left[best]), float(right[best])]
        e = np.asarray(edges)
        return (cwx[e[1:]] - cwx[e[:-1]]) / (cw[e[1:]] - cw[e[:-1]])

    def plusplus_init(rng: np.random.Generator) -> np.ndarray:
        centers = [x[rng.choice(x.size, p=w / cw[-1])]]
        for _ in range(k - 1):
            d2 = w * np.min((x[:, None] - np.asarray(centers)[None, :]) ** 2, axis=1)
            if d2.sum() <= 0:
                break
            centers.append(x[rng.choice(x.size, p=d2 / d2.sum())])
        return np.unique(centers)

    rng = np.random.default_rng(seed)
    best: tuple[np.ndarray, float] | None = None
    for attempt in range(max(1, attempts)):
        init = bisecting_init() if attempt == 0 else plusplus_init(rng)
        result = lloyd(init)
        if best is None or result[1] < best[1]:
            best = result
    assert best is not None
    edges, inertia = best
    counts = cw[edges[1:]] - cw[edges[:-1]]
    keep = counts > 0
    centers = (cwx[edges[1:]] - cwx[edges[:-1]])[keep] / counts[keep]
    upper = x[edges[1:][keep] - 1]
    return Clusters1D(centers, upper, counts[keep].astype(np.int64), inertia)


def thin_lens_measurements(
    frame: Frame,
    depth_mm: np.ndarray,
    pixel: np.ndarray,
    size_px: np.ndarray,
    flags: np.ndarray | None = None,
) -> Measurements:
    """Centres deprojected at the sampled depth and sizes w = z * w_px / fx, h = z * h_px / fy.

    `size_px` is (N, 2) widths and heights in pixels. NaN depth gives NaN centres and sizes.
    """
    intr = frame.intrinsics
    z = np.asarray(depth_mm, dtype=np.float64)
    return Measurements(
        center_mm=deproject(intr, pixel, z),
        height_mm=thin_lens_size(z, size_px[:, 1], intr.fy),
        width_mm=thin_lens_size(z, size_px[:, 0], intr.fx),
        flags=np.zeros(z.shape[0], np.int64) if flags is None else flags,
    )


@dataclass(frozen=True)
class MomentEllipse:
    """The ellipse with a region's area, centroid and second moments (seed 002, its reference [42]).

    Coordinates are those of the mask it was fitted to, pixel centres at integers. `angle_rad` is the
    major axis's direction from +x towards +y (image down), in [-pi/2, pi/2].
    """

    center: tuple[float, float]  # (x, y)
    semi_major: float
    semi_minor: float
    angle_rad: float
    area_px: int

    @property
    def eccentricity(self) -> float:
        return math.sqrt(max(0.0, 1.0 - (self.semi_minor / self.semi_major) ** 2)) if self.semi_major else 0.0

    @property
    def area_ratio(self) -> float:
        """Region area over ellipse area: 1 for an ellipse, lower for any other shape (seed 002 eq. 1)."""
        ellipse_area = math.pi * self.semi_major * self.semi_minor
        return self.area_px / ellipse_area if ellipse_area > 0 else 0.0

    @property
    def box_size(self) -> tuple[float, float]:
        """Width and height of the ellipse's axis-aligned bounding box."""
        a, b = self.semi_major, self.semi_minor
        c, s = math.cos(self.angle_rad), math.sin(self.angle_rad)
        return 2.0 * math.hypot(a * c, b * s), 2.0 * math.hypot(a * s, b * c)


def moment_ellipse(mask: np.ndarray) -> MomentEllipse | None:
    """Fit the moment ellipse to a boolean mask (None when it is empty).

    A solid ellipse with semi-axes a >= b has second central moments a^2/4 and b^2/4 along its axes,
    so a and b are twice the square roots of the eigenvalues of the region's covariance. Each pixel is
    a unit square rather than a point: its own variance, 1/12 per axis, is added (as MATLAB's regionprops
    does), which makes a rasterised ellipse's fitted axes match the drawn ones.
    """
    m = cv2.moments(mask.view(np.uint8), binaryImage=True)
    n = m["m00"]
    if n == 0:
        return None
    xx = m["mu20"] / n + 1.0 / 12.0
    yy = m["mu02"] / n + 1.0 / 12.0
    xy = m["mu11"] / n
    spread = math.hypot((xx - yy) / 2.0, xy)
    major = (xx + yy) / 2.0 + spread
    minor = max(0.0, (xx + yy) / 2.0 - spread)
    return MomentEllipse(
        center=(m["m10"] / n, m["m01"] / n),
        semi_major=2.0 * math.sqrt(major),
        semi_minor=2.0 * math.sqrt(minor),
        angle_rad=0.5 * math.atan2(2.0 * xy, xx - yy),
        area_px=round(n),
    )


class BoxSampler:
    """The loop shared by samplers that judge each box on its own; a subclass gives `_sample_box`.

    `_sample_box(frame, detections, i, box)` returns (depth in mm, the pixels it used as a bool mask of
    `where`, `where`: the slices of the frame that mask covers); (NaN, None, box) when it found no depth.
    The loop computes each box's valid fraction, flags no_depth, and low_depth_fill when the plugin's
    config has a `min_valid_fraction`, and assembles the DepthSamples with the used pixels as regions.
    """

    config: Any

    def _sample_box(
        self, frame: Frame, detections: Detections, i: int, box: tuple[slice, slice]
    ) -> tuple[float, np.ndarray | None, tuple[slice, slice]]:
        raise NotImplementedError

    def sample(self, frame: Frame, detections: Detections) -> DepthSamples:
        n = len(detections)
        if n == 0:
            return DepthSamples.empty()
        depth_mm = np.full(n, np.nan)
        fill = np.zeros(n)
        flags = np.zeros(n, np.int64)
        region = np.zeros((n, *frame.shape), bool)
        min_fill = getattr(self.config, "min_valid_fraction", None)
        for i in range(n):
            box = detections.box_slices(i, frame.shape)
            fill[i] = valid_fraction(frame.depth[box])
            if min_fill is not None and fill[i] < min_fill:
                flags[i] |= Flag.LOW_DEPTH_FILL
            depth, used, where = self._sample_box(frame, detections, i, box)
            if used is None or not np.isfinite(depth):
                flags[i] |= Flag.NO_DEPTH
                continue
            depth_mm[i] = depth
            region[i][where] = used
        return DepthSamples(
            depth_mm=depth_mm, valid_fraction=fill, pixel=box_center_pixel(detections), flags=flags, region=region
        )
