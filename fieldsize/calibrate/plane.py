"""Planes fitted to deprojected depth: the flat target of `depth-quality` and `distance`, the ground of `mount`.

A plane is `normal . p = offset_mm` in the colour camera frame (x right, y down, z forward, mm), with the
unit normal oriented so that the offset is positive: the offset is the camera centre's perpendicular
distance to the plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fieldsize.errors import ConfigError, SourceError
from fieldsize.geometry import deproject
from fieldsize.types import Frame

Roi = tuple[float, float, float, float]  # x0, y0, x1, y1 as fractions of the image width and height
CENTRE_ROI: Roi = (0.3, 0.3, 0.7, 0.7)  # the middle 40% of each axis
MIN_PLANE_POINTS = 50
# A known target distance a depth camera can see (a D4xx: about 0.1 to 10 m, with margin); anything else
# is a typing error (a sign, metres for millimetres) and is refused rather than judged against.
KNOWN_DISTANCE_RANGE_MM = (100.0, 20000.0)


def check_known_distance(value_mm: float, what: str = "--distance-mm") -> float:
    """`value_mm` when it is a plausible target distance (KNOWN_DISTANCE_RANGE_MM), else a one-line ConfigError."""
    low, high = KNOWN_DISTANCE_RANGE_MM
    if not (math.isfinite(value_mm) and low <= value_mm <= high):
        raise ConfigError(f"{what}: the target distance must be {low:g}-{high:g} mm, got {value_mm:g}")
    return float(value_mm)


@dataclass(frozen=True)
class Plane:
    normal: np.ndarray  # (3,) unit
    offset_mm: float

    def residuals(self, points: np.ndarray) -> np.ndarray:
        """Signed distances (mm) of (N, 3) points from the plane."""
        return points @ self.normal - self.offset_mm

    def z_along_ray(self, ray: np.ndarray) -> float:
        """z (mm) where the ray through the camera centre with direction (x/z, y/z, 1) meets the plane."""
        denominator = float(self.normal @ ray)
        return self.offset_mm / denominator if denominator > 1e-9 else math.nan

    @property
    def tilt_deg(self) -> float:
        """Angle between the normal and the optical axis."""
        return math.degrees(math.acos(min(abs(float(self.normal[2])), 1.0)))


def parse_roi(text: str) -> Roi:
    """'x0,y0,x1,y1' in fractions of the image (0..1), e.g. '0.3,0.3,0.7,0.7'."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4 or not (0 <= values[0] < values[2] <= 1 and 0 <= values[1] < values[3] <= 1):
        raise SourceError(f"--roi: expected x0,y0,x1,y1 as fractions with x0<x1 and y0<y1 in 0..1, got '{text}'")
    return values  # type: ignore[return-value]


def roi_slices(roi: Roi, shape: tuple[int, int]) -> tuple[slice, slice]:
    h, w = shape
    x0, y0, x1, y1 = roi
    r0, c0 = round(y0 * h), round(x0 * w)
    return slice(r0, max(round(y1 * h), r0 + 1)), slice(c0, max(round(x1 * w), c0 + 1))


def roi_points(frame: Frame, roi: Roi) -> tuple[np.ndarray, float, np.ndarray]:
    """(valid points (N, 3) mm, fill rate 0..1, the ray through the ROI centre) of a frame's ROI."""
    rows, cols = roi_slices(roi, frame.shape)
    depth = frame.depth_mm((rows, cols))
    valid = depth > 0
    v, u = np.nonzero(valid)
    uv = np.stack([u + cols.start, v + rows.start], axis=1).astype(np.float64)
    points = deproject(frame.intrinsics, uv, depth[valid])
    centre = np.array([[(cols.start + cols.stop - 1) / 2, (rows.start + rows.stop - 1) / 2]])
    ray = deproject(frame.intrinsics, centre, np.ones(1))[0]
    return points, float(valid.mean()), ray


def _oriented(normal: np.ndarray, centroid: np.ndarray) -> Plane:
    normal = normal / np.linalg.norm(normal)
    offset = float(normal @ centroid)
    if offset < 0:
        normal, offset = -normal, -offset
    return Plane(normal, offset)


def fit_least_squares(points: np.ndarray) -> Plane:
    """Total least squares: the normal is the direction of least variance."""
    if len(points) < 3:
        raise SourceError(f"too few depth points for a plane fit ({len(points)})")
    centroid = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centroid, full_matrices=False)
    return _oriented(vt[2], centroid)


def fit_robust(points: np.ndarray, start: Plane | None = None, k: float = 3.0,
               iterations: int = 10) -> tuple[Plane, np.ndarray]:
    """Least squares refitted on the points within k robust sigmas (1.4826 MAD) until the inliers settle.

    Returns the plane and the inlier mask; flying pixels and holes' rims do not pull the plane.
    """
    plane = start or fit_least_squares(points)
    inliers = np.ones(len(points), bool)
    for _ in range(iterations):
        residuals = plane.residuals(points)
        sigma = 1.4826 * float(np.median(np.abs(residuals - np.median(residuals))))
        keep = np.abs(residuals) <= k * max(sigma, 1e-6)
        if keep.sum() < MIN_PLANE_POINTS or np.array_equal(keep, inliers):
            break
        inliers = keep
        plane = fit_least_squares(points[inliers])
    return plane, inliers


def ransac(points: np.ndarray, threshold_mm: float, rng: np.random.Generator, iterations: int = 300,
           max_scored: int = 20000) -> tuple[Plane, np.ndarray]:
    """The plane most points lie within `threshold_mm` of (3-point samples), refined by `fit_robust`."""
    if len(points) < MIN_PLANE_POINTS:
        raise SourceError(f"too few depth points for a plane fit ({len(points)}, need {MIN_PLANE_POINTS})")
    scored = points if len(points) <= max_scored else points[rng.choice(len(points), max_scored, replace=False)]
    best: Plane | None = None
    best_count = -1
    for _ in range(iterations):
        a, b, c = scored[rng.choice(len(scored), 3, replace=False)]
        normal = np.cross(b - a, c - a)
        if np.linalg.norm(normal) < 1e-9:
            continue
        candidate = _oriented(normal, a)
        count = int((np.abs(candidate.residuals(scored)) <= threshold_mm).sum())
        if count > best_count:
            best, best_count = candidate, count
    if best is None:
        raise SourceError("no plane found: the depth points are degenerate (collinear)")
    near = np.abs(best.residuals(points)) <= threshold_mm
    return fit_robust(points[near], start=fit_least_squares(points[near]))[0], near
