"""The depth check: is each detection a fruit, whatever the detector said? From geometry, not colour.

A fruit is a convex body hanging in front of what is behind it, so along its outline the depth steps
back: beyond the rim of a sphere of radius r the view passes at least about r behind its front, onto
whatever is behind (leaves, a wall, the sky gives no depth). A fruit-coloured patch of soil, bark or a
wall has the same depth inside its outline as just outside it. So a detection is a fruit when

- along enough of its outline (`min_behind_share` of the angular sectors that have depth on both sides),
  what lies just outside is farther than what lies just inside, by more than the depth noise allows
  (k sigma_z, with the stereo model sigma_z = z^2 * subpixel / (f * B)) and by more than a quarter of its
  own radius (`flat` otherwise). Comparing the two sides of the outline, sector by sector, makes a
  tilted plane flat however steep its tilt; leaves in front of part of the outline only step forward.
  Where the colour mask keeps only a fruit's middle (its rim in shadow), the outer band lies on the
  fruit's own surface: a detection whose surface curves, beyond the noise, at least as much as the
  largest plausible fruit's is not called flat;
- its surface bulges towards the camera as a spheroid's cap does (`not_convex` otherwise): a paraboloid
  fitted to its 3D points curves at least a third as much as a sphere of its size, where the depth noise
  is small enough to tell. A flat fruit-coloured board standing in front of the leaves steps back at its
  outline like a fruit, but does not bulge; the crescent of a fruit half hidden behind another still does;
- its front surface lies within the profile's working distance (`out_of_working_distance`);
- its metric size lies within the profile's plausible range for the fruit (`implausible_size`); of a fruit
  seen only in part (partial, occluded, cut by the image edge) the size measured is a lower bound, which
  can be too large but not too small.

A detection that fails is flagged `not_fruit` with its reason; it stays in detections.csv but never
sizes a fruit. Where there is too little depth inside it (its shape is not judged from under `MIN_FILL` of
its pixels) or around it to judge, it is flagged
`depth_unchecked` and is neither passed nor failed: where too little of the outline has depth beyond
it to call the detection flat, the convexity test decides, or, where the noise leaves the shape
undecided too, the detection is `depth_unchecked`.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from fieldsize.depth_check_options import DepthCheckOptions
from fieldsize.types import CameraIntrinsics, Detections, Flag, Frame, Measurements

SEEN_IN_PART = Flag.PARTIAL | Flag.OCCLUDED | Flag.EDGE_CUT
FRONT_PERCENTILE = 25  # of the interior's depth: the fruit's front half, robust to background in the box
RADIUS_SHARE = 0.25  # the step must exceed this share of the fruit's radius (a sphere steps back ~ r)
MIN_PIXELS = 12  # fewer valid depth pixels inside: not enough to judge
# Nor is its shape judged from depth on less than this share of the region: what little there is may be an
# occluder's edge, fattened past its outline by the stereo matcher, rather than the region's own surface (a
# textureless painted plate). Its distance and size are still judged.
MIN_FILL = 0.3
SECTORS = 16  # angular sectors of the outline, each judged on its own
MIN_SECTORS = 4  # fewer sectors with depth on both sides of the outline: not enough to judge
# Calling a detection flat takes more: depth on both sides of half its outline. Where the colour mask stops
# short of the fruit (its shadowed underside) and the sky gives no depth elsewhere, the few sectors left see
# the fruit's own surface run on.
MIN_SECTORS_FLAT = 8
MIN_SECTOR_PIXELS = 3
# A sector's outer band says what lies behind only where most of it has depth: against the sky (no depth) a
# stereo camera still reports a rim of the fruit's own depth a pixel or two past its outline (edge
# fattening), which would read as no step at all.
MIN_OUTER_VALID_SHARE = 0.5
BAND_GAP_PX = 2.0  # the bands start this far off the outline (mixed pixels, edge fattening)
BAND_SHARE = 0.15  # band width, as a share of the region's radius (at least 3 px)
# A surface whose fitted curvature is below this share of a sphere's of the detection's radius is not
# convex: its radius of curvature is over three times its outline's.
MIN_CURVATURE_SHARE = 0.3
CORRELATED_PX = 9  # stereo depth noise is correlated over about a 3 x 3 patch of pixels
MIN_FIT_POINTS = 20
MAX_FIT_POINTS = 1000  # larger regions are subsampled on a regular grid (the standard error allows for it)


class DepthCheck:
    def __init__(self, options: DepthCheckOptions) -> None:
        self.options = options

    def apply(self, frame: Frame, detections: Detections, measurements: Measurements) -> Measurements:
        """The measurements with each detection's verdict added to its flags."""
        if not len(detections):
            return measurements
        flags = measurements.flags.copy()
        for i in range(len(detections)):
            flags[i] |= int(self.verdict(frame, detections, measurements, i))
        return replace(measurements, flags=flags)

    def confirmed(self, frame: Frame, detections: Detections) -> np.ndarray:
        """Which detections of weak evidence (flagged weak_evidence) the check finds a fruit before they are
        sized, judged by their boxes' size at their front's distance: those it cannot judge are not kept."""
        weak = (detections.flags & int(Flag.WEAK_EVIDENCE)) != 0
        keep = ~weak
        if weak.any():
            n = len(detections)
            unsized = Measurements(np.full((n, 3), np.nan), np.full(n, np.nan), np.full(n, np.nan))
            for i in np.flatnonzero(weak):
                keep[i] = self.verdict(frame, detections, unsized, int(i)) == Flag.NONE
        return keep

    def verdict(self, frame: Frame, detections: Detections, measurements: Measurements, i: int) -> Flag:
        o = self.options
        region, window = _region(frame.shape, detections, i)
        depth = frame.depth_mm(window)
        inside = depth[region.astype(bool) & (depth > 0)]
        if inside.size < MIN_PIXELS:
            return Flag.DEPTH_UNCHECKED
        k = int(inside.size * FRONT_PERCENTILE / 100)
        front = float(np.partition(inside, k)[k])
        if not o.distance_mm[0] <= front <= o.distance_mm[1]:
            return Flag.NOT_FRUIT | Flag.OUT_OF_WORKING_DISTANCE
        size = _size_mm(detections, measurements, i, front, frame.intrinsics.fx)
        # Of a fruit seen in part (hidden, cut by the image edge, its outline too little seen) the size is
        # that of the part: a lower bound, too large or not, but never too small.
        in_part = (int(measurements.flags[i]) | int(detections.flags[i])) & int(SEEN_IN_PART)
        if o.size_mm is not None and np.isfinite(size) and (size > o.size_mm[1] or (size < o.size_mm[0] and not in_part)):
            return Flag.NOT_FRUIT | Flag.IMPLAUSIBLE_SIZE
        if inside.size < MIN_FILL * np.count_nonzero(region):  # too little of its own surface to judge its shape
            return Flag.DEPTH_UNCHECKED
        inside_px = cv2.distanceTransform(region, cv2.DIST_L2, 3)  # for the outline's bands and the fit
        steps = _outline_steps(region, depth, inside_px)
        if steps.size < MIN_SECTORS:
            return Flag.DEPTH_UNCHECKED
        fx = (frame.depth_intrinsics or frame.intrinsics).fx
        sigma = front**2 * o.subpixel / (fx * o.baseline_mm)
        radius = size / 2 if np.isfinite(size) else 0.0
        step = max(o.noise_sigmas * sigma, RADIUS_SHARE * radius)
        behind = float(np.mean(steps > step))
        looks_flat = behind < o.min_behind_share and steps.size >= MIN_SECTORS_FLAT
        curvature = _curvature(inside_px, depth, window, frame.intrinsics, front, radius, sigma, o.noise_sigmas)
        largest = o.size_mm[1] if o.size_mm is not None else None
        if looks_flat and not _fruit_curvature(curvature, largest, o.noise_sigmas):
            return Flag.NOT_FRUIT | Flag.FLAT
        convex = _convex(curvature, radius, o.noise_sigmas)
        if convex is False:
            return Flag.NOT_FRUIT | Flag.NOT_CONVEX
        if behind < o.min_behind_share:  # too little of the outline sees behind it, and the shape cannot tell
            return Flag.DEPTH_UNCHECKED if convex is None else Flag.NONE
        return Flag.NONE


def _region(shape: tuple[int, int], detections: Detections, i: int) -> tuple[np.ndarray, tuple[slice, slice]]:
    """The detection's region (its mask, or the ellipse inscribed in its box) as uint8 over `window`, a
    crop of the frame around the box with room for the outline's outer band."""
    h, w = shape
    x1, y1, x2, y2 = (float(v) for v in detections.xyxy[i])
    margin = int(np.ceil(BAND_GAP_PX + _band_px(0.5 * min(x2 - x1, y2 - y1)))) + 2
    c0, r0 = max(int(np.floor(x1)) - margin, 0), max(int(np.floor(y1)) - margin, 0)
    c1, r1 = min(int(np.ceil(x2)) + margin, w), min(int(np.ceil(y2)) + margin, h)
    window = (slice(r0, r1), slice(c0, c1))
    if detections.mask is not None:
        return detections.mask[i][window].astype(np.uint8), window
    region = np.zeros((r1 - r0, c1 - c0), np.uint8)
    centre = (int(round((x1 + x2) / 2 - c0)), int(round((y1 + y2) / 2 - r0)))
    axes = (max(int(round((x2 - x1) / 2)), 1), max(int(round((y2 - y1) / 2)), 1))
    cv2.ellipse(region, centre, axes, 0, 0, 360, 1, -1)
    return region, window


def _band_px(radius_px: float) -> float:
    return max(3.0, BAND_SHARE * radius_px)


def _outline_steps(region: np.ndarray, depth: np.ndarray, inside_px: np.ndarray | None = None) -> np.ndarray:
    """The depth step back across the outline (mm, positive: what lies outside is farther), one per
    angular sector around the region's centre that has depth on both sides of the outline.

    Each sector compares the median depth of a band just inside the outline with that of a band just
    outside it, both a couple of pixels off the outline (mixed pixels belong to neither). A tilted plane
    steps by almost nothing across it; a body in front of its surroundings by about its radius or more.
    """
    if not region.any():
        return np.zeros(0)
    if inside_px is None:
        inside_px = cv2.distanceTransform(region, cv2.DIST_L2, 3)
    outside_px = cv2.distanceTransform((region == 0).astype(np.uint8), cv2.DIST_L2, 3)
    rows, cols = np.nonzero(region)
    radius_px = float(inside_px.max())
    band = _band_px(radius_px)
    inner = (inside_px >= BAND_GAP_PX) & (inside_px < BAND_GAP_PX + band) & (depth > 0)
    outer_all = (outside_px >= BAND_GAP_PX) & (outside_px < BAND_GAP_PX + band)
    centre = rows.mean(), cols.mean()

    def sectors(pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r, c = np.nonzero(pixels)
        angle = np.arctan2(r - centre[0], c - centre[1])
        return np.minimum(((angle + np.pi) / (2 * np.pi) * SECTORS).astype(int), SECTORS - 1), depth[r, c]

    # the outer band's pixels with depth are a subset of its pixels: their sectors are found once
    all_sector, all_depth = sectors(outer_all)
    has_depth = all_depth > 0
    outer_sector, outer_depth = all_sector[has_depth], all_depth[has_depth]
    valid_share = np.bincount(outer_sector, minlength=SECTORS) / np.maximum(
        np.bincount(all_sector, minlength=SECTORS), 1)
    outside = np.where(valid_share >= MIN_OUTER_VALID_SHARE, _sector_medians(outer_sector, outer_depth), np.nan)
    steps = outside - _sector_medians(*sectors(inner))
    return steps[np.isfinite(steps)]


def _curvature(inside_px: np.ndarray, depth: np.ndarray, window: tuple[slice, slice], intrinsics: CameraIntrinsics,
                front_mm: float, radius_mm: float, sigma_mm: float, k: float) -> tuple[float, float] | None:
    """How much the region's surface bulges towards the camera: (d, its standard error) in 1/mm, or None
    where too few points have depth to fit. `inside_px` is the region's distance transform (0 outside it).

    Fits z = a + b x + c y + d (x^2 + y^2) to the region's 3D points (mm; a plane, tilted or not, is
    exactly linear there) within a radius in depth of its front (a fruit's surface cannot lie farther
    from its front than its depth, nor much nearer: what does is background seen past the outline or a
    leaf in front), twice, the second time without the points the first fit leaves far off. A sphere of
    radius r fitted so gives d of about 1.2-1.6 / (2 r), more on a crescent left by an occluder, and
    1 / (2 r) on its middle alone. The standard error allows for the noise (sigma per pixel, correlated
    over CORRELATED_PX).
    """
    if not radius_mm > 0:
        return None
    slack = radius_mm + k * sigma_mm
    on_body = (depth >= front_mm - slack) & (depth <= front_mm + 1.5 * slack)
    rows, cols = np.nonzero((inside_px >= min(BAND_GAP_PX, 0.2 * float(inside_px.max()))) & on_body & (depth > 0))
    if rows.size < MIN_FIT_POINTS:
        return None
    step = max(1, int(np.ceil(np.sqrt(rows.size / MAX_FIT_POINTS))))
    if step > 1:
        keep = (rows % step == 0) & (cols % step == 0)
        rows, cols = rows[keep], cols[keep]
    z = depth[rows, cols].astype(np.float64)
    x = (cols + window[1].start - intrinsics.cx) * z / intrinsics.fx
    y = (rows + window[0].start - intrinsics.cy) * z / intrinsics.fy
    x, y = x - x.mean(), y - y.mean()
    design = np.column_stack([np.ones_like(z), x, y, x * x + y * y])
    try:  # normal equations: four unknowns, a 4 x 4 system
        fit = np.linalg.solve(design.T @ design, design.T @ z)
        residual = np.abs(z - design @ fit)
        near = residual <= max(3.0 * 1.4826 * float(np.median(residual)), 3.0 * sigma_mm)
        if near.sum() < MIN_FIT_POINTS:
            return None
        design, z = design[near], z[near]
        inverse = np.linalg.inv(design.T @ design)
    except np.linalg.LinAlgError:
        return None
    fit = inverse @ (design.T @ z)
    variance = inverse[3, 3]
    # Subsampling by `step` leaves step^2 pixels per point: fewer of them correlated with each other.
    standard_error = sigma_mm * np.sqrt(variance * max(CORRELATED_PX / step**2, 1.0))
    return float(fit[3]), float(standard_error)


def _convex(curvature: tuple[float, float] | None, radius_mm: float, k: float) -> bool | None:
    """Convex: curving at least MIN_CURVATURE_SHARE as much as a sphere of `radius_mm`; None where k standard
    errors exceed that (the noise leaves the shape undecided) or there was nothing to fit."""
    least = MIN_CURVATURE_SHARE / (2.0 * radius_mm) if radius_mm > 0 else np.inf
    if curvature is None or least < k * curvature[1]:
        return None
    return curvature[0] >= least


def _fruit_curvature(curvature: tuple[float, float] | None, largest_mm: float | None, k: float) -> bool:
    """Curving at least as much as a sphere of the largest plausible fruit (z ~ (x^2 + y^2) / (2 R) at its
    front), and curving at all k standard errors clear: the surface of a fruit, even where the detection
    covers only its middle or leaves at the depth of its rim surround it. A plane is curved only by noise
    (k standard errors: as rare as any k-sigma verdict of this check), a gentle mound or a post wider
    than a fruit curves less."""
    if curvature is None or largest_mm is None:
        return False
    d, standard_error = curvature
    return d >= max(1.0 / largest_mm, k * standard_error)


def _sector_medians(sector: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The median of `values` in each sector (NaN where fewer than MIN_SECTOR_PIXELS), in one sort."""
    order = np.lexsort((values, sector))
    counts = np.bincount(sector, minlength=SECTORS)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    ranked = values[order]
    low = ranked[np.minimum(starts + (counts - 1) // 2, max(len(ranked) - 1, 0))] if len(ranked) else np.zeros(SECTORS)
    high = ranked[np.minimum(starts + counts // 2, max(len(ranked) - 1, 0))] if len(ranked) else np.zeros(SECTORS)
    return np.where(counts >= MIN_SECTOR_PIXELS, (low + high) / 2.0, np.nan)


def _size_mm(detections: Detections, measurements: Measurements, i: int, front_mm: float, fx: float) -> float:
    """The sizer's size (the larger of height and width), or the box's at the front's distance."""
    sized = np.array([measurements.height_mm[i], measurements.width_mm[i]])
    if np.isfinite(sized).any():
        return float(np.nanmax(sized))
    x1, y1, x2, y2 = detections.xyxy[i]
    return float(max(x2 - x1, y2 - y1) * front_mm / fx)
