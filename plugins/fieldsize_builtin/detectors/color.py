"""Colour-threshold fruit detector (seeds 002 sections 2.6-2.8, 003 method 2).

Pixels whose HSV colour falls in a ripe-fruit range (red/orange for tomatoes by default) are candidates.
HSV saturation calls brown, tan, soil and wood saturated (they are dark or pale orange); the optional
chroma rule (`min_chroma`, `min_chroma_ratio`) keeps only pixels with CIE chroma C* >= max(min_chroma,
min_chroma_ratio * (L* + 16)), a test that shade does not change (docs/methods.md). Optionally Otsu's
threshold on L* over the candidates and their surroundings keeps the brighter, fruit-like class, and fixed a*/b* intervals then drop leaf and branch colours (seed 002). Opening
removes specks, closing bridges small gaps, connected components within an area window become
detections. Each detection's mask is its component with holes filled (a specular highlight is
unsaturated and would otherwise be a hole), every hole by default, or only those under
`fill_holes_px` (seed 002: 300 px). Confidence is the solidity of that mask (area / convex hull area):
about 1 for a whole round fruit, lower for merged or ragged blobs. Touching fruit are split only on request:
where the outline pinches (`split_touching`), and where one fruit hides part of another behind it, along
the depth steps at the front fruit's outline (`split_depth_edges`).

A frame whose long side exceeds `working_long_side_px` (default 1280) is thresholded and cleaned at that
size; boxes and masks are mapped back to the full frame, and every pixel option stays in full-frame
pixels. Masks are full-frame (Detections.mask), but allocated with np.zeros: only the rows of each box are
ever committed to memory. `max_detections` keeps the largest blobs when there are more.

With depth, regions that stand out in front of their surroundings as a fruit would, of a colour that no
range holds but foliage is not (`depth_proposals`: a breaker's yellow-green side, a fruit the light greyed),
are offered too, flagged weak_evidence: the depth check decides whether they are fruit.

Seed 002's shape steps are options, off by default: the 1-D stalk filter (`stalk_filter`) before the
components, and the four moment-ellipse tests after them. Fruit that fail the tests are kept and
flagged shape_rejected; a sizer can refit the same ellipse from the detection's mask.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from typing import Annotated

import cv2
import numpy as np
from pydantic import Field, model_validator
from typing_extensions import Self

from fieldsize.errors import PluginError
from fieldsize.protocols import PluginConfig
from fieldsize.types import Detections, Flag, Frame
from fieldsize_builtin._color_ranges import ColorRange, Degrees, Unit
from fieldsize_builtin._common import moment_ellipse
from fieldsize_builtin.detectors._depth_bumps import standing_out
from fieldsize_builtin.detectors._depth_grow import Grown, grow_in_depth
from fieldsize_builtin.detectors._depth_split import (
    D435_BASELINE_MM,
    D435_FOCAL_PX,
    D435_SUBPIXEL_PX,
    finite_median,
    split_at_depth_edges,
)
from fieldsize_builtin.detectors._highlights import fill_clipped_highlights

log = logging.getLogger("fieldsize")
LabChroma = Annotated[float, Field(ge=-128.0, le=127.0)]
AreaPx = Annotated[int, Field(ge=1, le=10_000_000)]
SizeMm = Annotated[float, Field(gt=0.0, le=1000.0)]
COARSE_LONG_SIDE_PX = 160  # depth_proposals judge colour and the colour blobs' margins on a grid this coarse
SEED_AREA_SHARE = 0.25  # with grow_in_depth: the least patch area, as a share of min_area_px
_OTSU_CONTEXT_PX = 31  # how far around the candidates Otsu looks for background, in full-frame pixels
_DISK_1 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))  # a disk of radius 1: the 4-neighbour cross


class EllipseTests(PluginConfig):
    """Seed 002's criteria for a whole, un-occluded fruit, on the moment ellipse of its mask."""

    area_px: tuple[AreaPx, AreaPx] = Field(
        (1000, 8000),
        description="Accepted mask area [low, high] in pixels (paper: 1000-8000 for mango at about 2 m with a "
        "Kinect v2; scale with 1/distance^2): smaller patches are fragments, larger ones clusters.",
    )
    min_area_ratio: float = Field(
        0.97,
        ge=0.0,
        le=1.0,
        description="Least mask area / ellipse area, r = A / (pi a b) with semi-axes a, b (paper: 0.97); a leaf "
        "cutting a chord or a neighbouring fruit lowers it.",
    )
    max_eccentricity: float = Field(
        0.75,
        ge=0.0,
        le=1.0,
        description="Largest ellipse eccentricity sqrt(1 - b^2/a^2) (paper: 0.75); clusters and leaves are longer.",
    )
    max_box_excess_px: float = Field(
        4.0,
        ge=0.0,
        le=1000.0,
        description="Largest amount, in pixels, by which the mask box's longer side may exceed the ellipse's "
        "major axis 2a (paper: 4 at about 2 m); a thick stalk end lengthens the box.",
    )

    @model_validator(mode="after")
    def _ordered(self) -> Self:
        if self.area_px[0] > self.area_px[1]:
            raise ValueError(f"area_px low {self.area_px[0]} is above high {self.area_px[1]}")
        return self

    def passed(self, mask: np.ndarray) -> bool:
        """Whether a component's mask (cropped to its box) passes all four tests."""
        ellipse = moment_ellipse(mask)
        if ellipse is None:
            return False
        box_length = max(mask.shape)
        return (
            self.area_px[0] <= ellipse.area_px <= self.area_px[1]
            and ellipse.area_ratio > self.min_area_ratio
            and ellipse.eccentricity < self.max_eccentricity
            and box_length - 2.0 * ellipse.semi_major <= self.max_box_excess_px
        )


@dataclasses.dataclass(frozen=True)
class _Component:
    box: tuple[int, int, int, int]  # x1, y1, x2, y2 in full-frame pixel-edge coordinates
    mask: np.ndarray  # bool, the box's size: the component's pixels with holes filled
    solidity: float
    seed: bool = False  # smaller than a fruit: kept only if it grows to one in depth (grow_in_depth)


_Labels = tuple[int, np.ndarray, np.ndarray]  # connectedComponentsWithStats' count, labels and stats


def _label(mask: np.ndarray) -> _Labels:
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=cv2.CV_32S)
    return n, labels, stats


@dataclasses.dataclass(frozen=True)
class _Window:
    """The part of the working mask (rows y0:y1, columns x0:x1 of `mask_shape`) that holds every candidate pixel
    with a margin around them."""

    x0: int
    y0: int
    x1: int
    y1: int
    mask_shape: tuple[int, int]

    @staticmethod
    def around(strong: np.ndarray, weak: np.ndarray | None, margin_px: int) -> _Window | None:
        """The set pixels' bounding box, `margin_px` wider on every side within the mask; None when none is set.

        The box starts on even rows and columns: OpenCV numbers components in the raster order of 2x2
        pixel blocks, which a crop keeps only where its blocks are the frame's.
        """
        boxes = [b for b in (cv2.boundingRect(m) for m in (strong, weak) if m is not None) if b[2] > 0]
        if not boxes:
            return None
        h, w = strong.shape
        x0 = max(0, min(b[0] for b in boxes) - margin_px) // 2 * 2
        y0 = max(0, min(b[1] for b in boxes) - margin_px) // 2 * 2
        x1 = min(w, max(b[0] + b[2] for b in boxes) + margin_px)
        y1 = min(h, max(b[1] + b[3] for b in boxes) + margin_px)
        return _Window(x0, y0, x1, y1, (h, w))

    def crop(self, image: np.ndarray) -> np.ndarray:
        return image[self.y0 : self.y1, self.x0 : self.x1]


def _open_line(mask: np.ndarray, length: int, axis: int) -> np.ndarray:
    """Remove the runs of set pixels shorter than `length` along `axis` (1: rows, 0: columns).

    Opening with a line of `length` pixels keeps exactly the runs at least that long. The image border
    counts as unset. The dilation's anchor mirrors the erosion's, so even lengths do not shift the runs.
    """
    size = (length, 1) if axis == 1 else (1, length)  # OpenCV sizes are (width, height)
    kernel = np.ones(size[::-1], np.uint8)
    a = length // 2
    anchor, mirrored = ((a, 0), (length - 1 - a, 0)) if axis == 1 else ((0, a), (0, length - 1 - a))
    border = {"borderType": cv2.BORDER_CONSTANT, "borderValue": 0}
    eroded = cv2.erode(mask, kernel, anchor=anchor, **border)
    return cv2.dilate(eroded, kernel, anchor=mirrored, **border)


def stalk_filter(mask: np.ndarray, width_px: int) -> np.ndarray:
    """Seed 002's 1-D stalk filter on a uint8 mask: remove thin stalks while keeping the fruit's shape.

    Along each row, then each column, runs of set pixels shorter than `width_px` are cleared; a
    dilation with a disk of radius 1, limited to the input mask, then gives back the fruit's tips the
    line filter cut.
    """
    if width_px < 2:
        return mask
    thin_removed = _open_line(_open_line(mask, width_px, axis=1), width_px, axis=0)
    return cv2.dilate(thin_removed, _DISK_1) & mask


def fill_holes(mask: np.ndarray, max_area_px: float | None) -> np.ndarray:
    """Set the holes of a uint8 mask (unset regions the border cannot reach), all or those under an area."""
    # Flood the unset pixels from a one-pixel frame around the image: those left unreached are holes.
    unset = cv2.copyMakeBorder((mask == 0).view(np.uint8), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=1)
    cv2.floodFill(unset, None, (0, 0), 0, flags=4)
    holes = unset[1:-1, 1:-1]
    if max_area_px is not None and holes.any():
        _, labels, stats, _ = cv2.connectedComponentsWithStats(holes, connectivity=4, ltype=cv2.CV_32S)
        for k in np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= max_area_px) + 1:  # large holes are few
            x, y, w, h = stats[k, :4]
            box = holes[y : y + h, x : x + w]
            box[labels[y : y + h, x : x + w] == k] = 0
    return mask | holes * np.uint8(255)


def chroma_pass(lab_pixels: np.ndarray, min_chroma: float | None, min_ratio: float | None) -> np.ndarray:
    """Which pixels (N, 3) of OpenCV 8-bit Lab have C* >= max(min_chroma, min_ratio * (L* + 16)).

    OpenCV stores L* * 255 / 100, a* + 128 and b* + 128. Dimming the light by a factor f scales L* + 16,
    a* and b* alike by f^(1/3) (CIE 1976 above L* = 8), so the ratio C* / (L* + 16) is the same in sun and
    shade: it tells a dark-orange brown from a shaded orange fruit, which a fixed C* threshold cannot.
    """
    return _chroma_passes(lab_pixels, min_chroma, (min_ratio,))[0]


def _chroma_passes(lab_pixels: np.ndarray, min_chroma: float | None,
                   ratios: tuple[float | None, ...]) -> list[np.ndarray]:
    """`chroma_pass` for several minimum ratios, the chroma computed once."""
    pixels = lab_pixels.reshape(-1, 3).astype(np.float32)
    chroma = np.hypot(pixels[:, 1] - 128.0, pixels[:, 2] - 128.0)
    floor = np.full(len(pixels), 0.0 if min_chroma is None else float(min_chroma), np.float32)
    lightness = None
    out = []
    for ratio in ratios:
        limit = floor
        if ratio is not None:
            if lightness is None:
                lightness = pixels[:, 0] * np.float32(100.0 / 255.0) + 16.0
            limit = np.maximum(floor, lightness * np.float32(ratio))
        out.append(chroma >= limit)
    return out


def chroma_mask(lab: np.ndarray, min_chroma: float | None, min_ratio: float | None) -> np.ndarray:
    """uint8 mask (255 = pass) of the pixels of an OpenCV 8-bit Lab image that pass `chroma_pass`."""
    return chroma_pass(lab, min_chroma, min_ratio).reshape(lab.shape[:2]).view(np.uint8) * np.uint8(255)


def _chroma_candidates(rgb: np.ndarray, candidates: np.ndarray, min_chroma: float | None,
                       *ratios: float | None) -> list[np.ndarray]:
    """The candidates (uint8 mask) that pass the chroma rule, one mask per minimum ratio; Lab is computed
    for them alone, once."""
    outs = [np.zeros(candidates.shape, np.uint8) for _ in ratios]
    points = cv2.findNonZero(candidates)  # (x, y) in raster order, many times faster than np.nonzero on uint8
    if points is None:
        return outs
    cols, rows = points.reshape(-1, 2).T
    lab = cv2.cvtColor(rgb[rows, cols].reshape(-1, 1, 3), cv2.COLOR_RGB2Lab)
    for out, passed in zip(outs, _chroma_passes(lab, min_chroma, ratios)):
        out[rows[passed], cols[passed]] = 255
    return outs


def _hysteresis(strong: np.ndarray, weak: np.ndarray) -> np.ndarray:
    """The connected regions of `weak` (uint8 masks, strong within weak) that hold a pixel of `strong`."""
    n, labels = cv2.connectedComponents(weak, connectivity=8, ltype=cv2.CV_32S)
    keep = np.zeros(n, bool)
    keep[labels[strong > 0]] = True
    keep[0] = False
    return keep[labels].view(np.uint8) * np.uint8(255)


# Two fruit whose joining segment leaves their blob for more than this share of its length are not judged
# touching (two ends of a crescent).
MAX_OUTSIDE_SHARE = 0.25


def split_touching(mask: np.ndarray, min_radius_px: float, neck_ratio: float, depth_mm: np.ndarray | None = None,
                   focal_px: float | None = None) -> list[np.ndarray]:
    """Split a blob of touching round fruit into one mask per fruit (distance transform, power diagram).

    Each fruit is a maximum of the distance to the blob's outline. Two maxima are different fruit when
    the outline pinches between them: the distance along the segment joining them, which must stay inside
    the blob, dips below `neck_ratio` times the smaller maximum. An elongated single fruit has no such dip
    and stays whole. With depth (mm, over the mask; `focal_px` in the mask's pixels), the depth between
    them must also fall back as between two bulges (see `_two_bulges`), and then two maxima whose segment
    crosses a little background are different fruit too where the blob narrows between them. The fruit kept are
    the most maxima that are pairwise different fruit (amid three touching fruit the blob is thickest at
    the middle, a maximum that joins them all). Returns [mask] when there is nothing to split.
    """
    roi = mask.astype(np.uint8)
    dist = cv2.distanceTransform(roi, cv2.DIST_L2, 5)
    size = max(3, 2 * int(min_radius_px) + 1)
    peaks = (dist >= cv2.dilate(dist, _ellipse_kernel(size))) & (dist >= min_radius_px)
    n, _, _, centroids = cv2.connectedComponentsWithStats(peaks.astype(np.uint8), connectivity=8)
    if n <= 2:
        return [mask]
    centres = centroids[1:]
    values = dist[np.clip(np.rint(centres[:, 1]).astype(int), 0, dist.shape[0] - 1),
                  np.clip(np.rint(centres[:, 0]).astype(int), 0, dist.shape[1] - 1)]
    strong = values >= 0.4 * values.max()  # ridge points of an irregular blob are not fruit centres
    centres, values = centres[strong], values[strong]
    count = len(values)
    separable = np.zeros((count, count), bool)
    for i in range(count):
        for j in range(i):
            length = float(np.hypot(*(centres[j] - centres[i])))
            t = np.linspace(0.0, 1.0, max(25, int(np.ceil(length)) + 1))[:, None]
            line = np.rint(centres[i] + t * (centres[j] - centres[i])).astype(int)
            along = dist[line[:, 1], line[:, 0]]
            smaller = min(values[i], values[j])
            # Touching fruit join through a narrow neck. Where their masks are ragged (a fruit's dark side
            # failing the colour rule) the neck may lie off the segment between their centres, which then
            # crosses a little background: they are still two when no path through the blob stays wider
            # than the neck and depth shows two bulges. A segment mostly outside the blob (two ends of a
            # crescent left by a leaf) or a blob that does not narrow (one fruit) is no reason to split.
            # Where depth can tell, it has the last word: one fruit whose mask pinches (a pale band failing
            # the colour rule) or that a stalk in front cuts almost in two has one bulge.
            outside = np.count_nonzero(along == 0) / len(along)
            pinched = outside == 0 and bool(along.min() < neck_ratio * smaller)
            bulges = None
            if depth_mm is not None and focal_px and (pinched or 0 < outside <= MAX_OUTSIDE_SHARE):
                bulges = _two_bulges(depth_mm, line, centres[i], centres[j], smaller, focal_px)
            if outside == 0:
                separable[i, j] = pinched and bulges is not False
            elif outside <= MAX_OUTSIDE_SHARE and bulges:
                wide = (dist >= neck_ratio * smaller).astype(np.uint8)
                labels = cv2.connectedComponents(wide, connectivity=8)[1]
                ends = [labels[int(round(c[1])), int(round(c[0]))] for c in (centres[i], centres[j])]
                separable[i, j] = ends[0] != ends[1]
            separable[j, i] = separable[i, j]
    # The most centres that are pairwise separable: greedily by depth, from each centre in turn. Amid three
    # or more touching fruit the blob is thickest at the gap between them (closed, filled): that maximum
    # joins every fruit, and starting from it alone would keep the cluster whole.
    order = np.argsort(-values)
    accepted: list[int] = []
    for seed in order:
        chosen = [int(seed)]
        for i in order:
            if i != seed and separable[i, chosen].all():
                chosen.append(int(i))
        if len(chosen) > len(accepted):
            accepted = chosen
    if len(accepted) < 2:
        return [mask]
    # Each pixel goes to the centre of smallest power |p - c|^2 - r^2: for overlapping circles the
    # dividing line is exactly the chord through the points where their outlines cross.
    ys, xs = np.nonzero(mask)
    c = centres[accepted]
    r = values[accepted]
    power = (xs[:, None] - c[None, :, 0]) ** 2 + (ys[:, None] - c[None, :, 1]) ** 2 - r[None, :] ** 2
    owner = np.argmin(power, axis=1)
    parts = []
    for k in range(len(accepted)):
        part = np.zeros(mask.shape, bool)
        part[ys[owner == k], xs[owner == k]] = True
        parts.append(part)
    smallest = np.pi * min_radius_px**2
    if any(part.sum() < smallest for part in parts):
        return [mask]  # a sliver is no fruit: the split was wrong
    return parts


def _two_bulges(depth_mm: np.ndarray, line: np.ndarray, a: np.ndarray, b: np.ndarray, radius_px: float,
                focal_px: float) -> bool | None:
    """Whether the depth along the segment `line` from centre `a` to centre `b` crosses two surfaces.

    Across one convex fruit depth is a convex function along any segment: it never lies behind the
    straight line joining its values at the two ends (a stalk in front only brings it nearer). Between two
    fruit it does: it falls back to their rims where they touch side by side, or steps back onto the one
    behind. True where it lies behind that line by more than a quarter of the smaller radius and the
    stereo noise; False where it nowhere lies behind it beyond the noise and somewhere bulges clearly in
    front of it (one fruit's front between the two ends); None otherwise, or where too little has depth.
    """
    def around(c: np.ndarray) -> float:
        r = max(1, int(0.3 * radius_px))
        y, x = int(round(c[1])), int(round(c[0]))
        patch = depth_mm[max(y - r, 0) : y + r + 1, max(x - r, 0) : x + r + 1]
        valid = patch[np.isfinite(patch) & (patch > 0)]
        return finite_median(valid) if valid.size else math.nan

    z_a, z_b = around(a), around(b)
    along = depth_mm[line[:, 1], line[:, 0]].astype(np.float64)
    t = np.linspace(0.0, 1.0, len(line))
    valid = np.isfinite(along) & (along > 0)
    if not (np.isfinite(z_a) and np.isfinite(z_b)) or valid.sum() < 3:
        return None
    behind = np.sort(along[valid] - (z_a + t[valid] * (z_b - z_a)))
    third = min(3, len(behind))  # the third largest and smallest: a stray pixel or two is no surface
    rise, dip = float(behind[-third]), -float(behind[third - 1])
    z = max(z_a, z_b)
    noise = 3.0 * z * z * D435_SUBPIXEL_PX / (D435_FOCAL_PX * D435_BASELINE_MM)
    radius_mm = radius_px * z / focal_px
    if rise > max(noise, 0.25 * radius_mm):
        return True
    if rise <= noise and dip > max(noise, 0.1 * radius_mm):
        return False
    return None  # neither a fall-back nor a bulge between them clear of the noise: the shape decides


def _outline_solidity(outline: np.ndarray) -> float:
    hull_area = cv2.contourArea(cv2.convexHull(outline))
    return min(1.0, cv2.contourArea(outline) / hull_area) if hull_area > 0 else 0.0


def _solidity(mask: np.ndarray) -> float:
    """Area / convex hull area of a mask's largest outline."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    return _outline_solidity(max(contours, key=len))


def _solidity_behind(parts: list[np.ndarray], depth_mm: np.ndarray) -> list[float]:
    """Each depth part's solidity counting the nearer parts' pixels inside its convex hull as its own: a crescent
    peeking out behind another fruit is one fruit, not two touching."""
    valid = np.isfinite(depth_mm) & (depth_mm > 0)
    z = []
    for p in parts:
        seen = p & valid
        z.append(finite_median(depth_mm[seen]) if seen.any() else np.inf)
    # The parts strictly nearer than each, gathered front to back (parts at one depth are not nearer than
    # each other).
    nearer_than: dict[float, np.ndarray] = {}
    union = np.zeros(depth_mm.shape, bool)
    for zp in sorted(set(z)):
        nearer_than[zp] = union.copy()
        for q, zq in zip(parts, z):
            if zq == zp:
                union |= q
    out = []
    for p, zp in zip(parts, z):
        hull = np.zeros(p.shape, np.uint8)
        cv2.fillConvexPoly(hull, cv2.convexHull(cv2.findNonZero(p.view(np.uint8))), 1)
        covered = np.count_nonzero((nearer_than[zp] | p) & hull.view(bool))
        out.append(min(1.0, float(covered) / max(cv2.countNonZero(hull), 1)))
    return out


def _grey(rgb: np.ndarray) -> bool:
    """Whether an RGB image is a grey picture (equal channels everywhere, not all one level: a black frame
    is a dark scene, not a grey stream), looking at a sparse grid first."""
    sparse = rgb[::7, ::7]
    if not (np.array_equal(sparse[..., 0], sparse[..., 1]) and np.array_equal(sparse[..., 1], sparse[..., 2])):
        return False
    red = rgb[..., 0]
    return bool(np.array_equal(red, rgb[..., 1]) and np.array_equal(red, rgb[..., 2]) and red.min() != red.max())


def _largest(components: list[_Component], count: int) -> list[_Component]:
    """The `count` components of largest mask, in their order."""
    if count <= 0:
        return []
    keep = sorted(np.argsort([-int(c.mask.sum()) for c in components], kind="stable")[:count])
    return [components[i] for i in keep]


def _ellipse_kernel(diameter_px: float) -> np.ndarray:
    size = 2 * int(diameter_px / 2) + 1  # odd, so the kernel is centred and the mask does not shift
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))


def _on_grid(component: _Component, full_shape: tuple[int, int], grid_shape: tuple[int, int]) -> np.ndarray:
    """bool mask, `grid_shape`, of the grid cells whose centre lies on `component` (full-frame coordinates)."""
    h, w = full_shape
    gh, gw = grid_shape
    x1, y1, x2, y2 = component.box
    rows = ((np.arange(gh) + 0.5) * (h / gh)).astype(np.intp)
    cols = ((np.arange(gw) + 0.5) * (w / gw)).astype(np.intp)
    r = np.flatnonzero((rows >= y1) & (rows < y2))
    c = np.flatnonzero((cols >= x1) & (cols < x2))
    out = np.zeros(grid_shape, bool)
    if r.size and c.size:
        out[np.ix_(r, c)] = component.mask[np.ix_(rows[r] - y1, cols[c] - x1)]
    return out


def _held_most(labels: np.ndarray, area: np.ndarray, region: np.ndarray) -> np.ndarray:
    """bool per label of `labels` (0 = none): the blobs with half their area or more in `region`."""
    inside = np.bincount(labels[region], minlength=area.size)
    most = (inside * 2 >= area) & (area > 0)
    most[0] = False
    return most


def _depth_on_grid(depth: np.ndarray, mask_shape: tuple[int, int]) -> np.ndarray:
    """Raw depth on a mask's pixel grid: the frame pixel under each mask pixel's centre, never mixed across a
    depth step."""
    h, w = depth.shape
    mh, mw = mask_shape
    if (mh, mw) == (h, w):
        return depth
    rows = np.minimum(((np.arange(mh) + 0.5) * (h / mh)).astype(np.intp), h - 1)
    cols = np.minimum(((np.arange(mw) + 0.5) * (w / mw)).astype(np.intp), w - 1)
    return depth[np.ix_(rows, cols)]


class ColorDetector:
    """Fruit as connected regions of ripe-fruit colour."""

    class Config(PluginConfig):
        ranges: list[ColorRange] = Field(
            default_factory=lambda: [ColorRange(hue_deg=(330.0, 40.0))],
            min_length=1,
            description="HSV ranges of ripe and half-ripe fruit (red, orange, yellow); a pixel in any range is "
            "a candidate. Default: tomato red to orange with saturation >= 0.4.",
        )
        green_range: ColorRange | None = Field(
            None,
            description="Also accept green-stage fruit in this HSV range, e.g. {hue_deg: [70, 100]}; off by "
            "default because green fruit and foliage overlap.",
        )
        min_chroma: float | None = Field(
            None,
            ge=0.0,
            le=150.0,
            description="Keep only candidates with CIE chroma C* = sqrt(a*^2 + b*^2) of at least this: drops "
            "grey, and with min_chroma_ratio brown (HSV calls dark orange saturated; its chroma is low). "
            "None = off (default); the tomato-d435 profile uses 20.",
        )
        min_chroma_ratio: float | None = Field(
            None,
            ge=0.0,
            le=5.0,
            description="Keep only candidates with C* >= this * (L* + 16), a chroma that scales with lightness. "
            "Shade leaves C* / (L* + 16) unchanged (both scale with the cube root of the light), so a shaded "
            "fruit passes where it passes in the sun; brown, tan, sand, wood and soil lie at 0.25-0.65, ripe "
            "red fruit at 1.0-1.4, orange and yellow-orange at 0.75-0.95, breaker tomatoes about 0.6. None = "
            "off (default); the tomato-d435 profile uses 0.55 (keeps breakers), 0.7 also drops reddish browns.",
        )
        grow_chroma_ratio: float | None = Field(
            None,
            ge=0.0,
            le=5.0,
            description="Hysteresis on the chroma ratio: candidates down to this C* / (L* + 16) are kept where they "
            "touch a region that passes min_chroma_ratio (a fruit's paler rim, highlight edge or blush), never "
            "on their own. None = no growing (default).",
        )
        weak_chroma_ratio: float | None = Field(
            None,
            ge=0.0,
            le=5.0,
            description="Also offer regions of candidates down to this C* / (L* + 16) that hold no fruit-colour "
            "blob (a breaker's pale blush, a fruit the camera's white balance greyed) as detections of weak "
            "evidence, flagged weak_evidence: soil, bark and dead leaves share these colours, so such a "
            "detection is kept only where the depth check finds a fruit (a convex body in front of its "
            "surroundings, of plausible size), never without depth. None = off (default).",
        )
        fill_clipped: bool = Field(
            False,
            description="Pixels the sensor clipped (a channel at 250 or more: no colour to judge) join the fruit "
            "where fruit colour borders most of their region: a flash's or the sun's highlight reaching a "
            "fruit's rim then leaves no open ring that hole filling cannot close. Clipped sky, plates and glare "
            "on leaves, bordered by other colours, stay out. Off by default (the seed methods do without).",
        )
        otsu_lightness: bool = Field(
            False,
            description="Keep only candidates brighter than Otsu's threshold on L* over the candidates and "
            "their surroundings (seed 002; for lit fruit on a darker background).",
        )
        lab_a: tuple[LabChroma, LabChroma] | None = Field(
            None,
            description="Keep only candidates with CIE a* in [low, high] (signed, green < 0 < red); seed 002 uses "
            "[-25, 25] for mango. Off by default.",
        )
        lab_b: tuple[LabChroma, LabChroma] | None = Field(
            None,
            description="Keep only candidates with CIE b* in [low, high] (signed, blue < 0 < yellow); seed 002 "
            "uses [-20, 35] for mango. Off by default.",
        )
        open_px: int = Field(3, ge=0, le=31, description="Opening kernel diameter in pixels (0 = no opening).")
        close_px: int = Field(7, ge=0, le=51, description="Closing kernel diameter in pixels (0 = no closing).")
        fill_holes_px: int | None = Field(
            None,
            ge=0,
            le=1_000_000,
            description="Fill only the holes in a mask smaller than this many pixels (seed 002: 300); larger "
            "ones stay and lower the area ratio of the ellipse tests. None fills every hole, 0 none.",
        )
        stalk_filter_px: int = Field(
            0,
            ge=0,
            le=100,
            description="Seed 002's stalk filter width w: runs narrower than w pixels along rows, then columns, "
            "are removed, then a radius-1 dilation within the mask restores the fruit's tips (paper: 8 at "
            "about 2 m, some 14 mm). 0 = off.",
        )
        ellipse_tests: EllipseTests | None = Field(
            None,
            description="Flag shape_rejected on components that fail seed 002's moment-ellipse tests, e.g. "
            "{area_px: [1000, 8000]} with the paper's other criteria as defaults. None = no tests.",
        )
        split_touching: bool = Field(
            False,
            description="Split blobs of touching fruit where their outline pinches (distance-transform "
            "centres, pixels to the nearest circle); a blob is tried when its solidity is below split_solidity.",
        )
        split_solidity: float = Field(
            0.95, gt=0.0, le=1.0, description="Try to split components less solid (area / convex hull) than this."
        )
        split_neck_ratio: float = Field(
            0.75,
            gt=0.0,
            lt=1.0,
            description="Two centres are different fruit when the blob between them narrows below this "
            "fraction of the smaller one's radius.",
        )
        split_depth_edges: bool = Field(
            False,
            description="Split blobs along depth steps (one fruit in front of another) before split_touching, "
            "with the depth aligned to colour; pixels without depth never cut. Parts smaller than min_area_px "
            "join their nearest neighbour.",
        )
        depth_jump_mm: float = Field(
            15.0,
            gt=0.0,
            le=1000.0,
            description="Smallest depth step between neighbouring pixels that cuts a blob, in mm (fruit hiding "
            "fruit: typically 10-40 mm at 0.6-0.9 m).",
        )
        depth_jump_sigmas: float = Field(
            6.0,
            ge=0.0,
            le=100.0,
            description="A step must also exceed this many times the stereo depth noise at its distance, "
            "z^2 * 0.08 / (f * B) with a D435's f = 383 px and B = 50 mm (about 2 mm at 0.7 m).",
        )
        min_area_px: int = Field(
            150,
            ge=1,
            le=1_000_000,
            description="Smallest component area kept, in pixels (seed 002's area opening: 300).",
        )
        max_area_px: int = Field(
            150_000, ge=1, le=10_000_000, description="Largest component area kept, in pixels."
        )
        areas_at_fx: float | None = Field(
            None,
            gt=0.0,
            le=100_000.0,
            description="min_area_px and max_area_px are for a colour camera of this focal length in pixels (a "
            "D435 at 640x480: 615); a frame of another focal length scales them by (fx / areas_at_fx)^2, as the "
            "image area of one fruit at one distance grows. None = the areas are used as given.",
        )
        downscale: int = Field(
            1,
            ge=1,
            le=4,
            description="Threshold and clean an image at least this many times smaller (faster, boxes and masks "
            "coarser).",
        )
        working_long_side_px: int | None = Field(
            1280,
            ge=64,
            le=100_000,
            description="Threshold and clean an image whose long side is longer than this at a reduced scale "
            "with this long side (a 4000x3000 photo at 1280x960); boxes and masks are mapped back to full "
            "resolution, and every pixel option (kernels, areas, widths) stays in full-frame pixels. None = "
            "always full resolution (or `downscale`).",
        )
        grow_in_depth: bool = Field(
            False,
            description="Grow each blob over the depth surface it lies on, to the fruit's rim, where the colour "
            "covers part of the fruit only (a breaker's blush, a face in shadow): kept where the growth stops by "
            "itself within grow_max_mm, is convex, fits a sphere and is larger than the blob; blobs down to a "
            "quarter of min_area_px are kept where they grow to a fruit. Needs depth aligned to colour.",
        )
        grow_max_mm: float = Field(
            120.0,
            gt=0.0,
            le=1000.0,
            description="The largest fruit across (mm): a growth that runs farther from its blob has left the fruit.",
        )
        depth_proposals: bool = Field(
            False,
            description="Also offer, as weak evidence, regions that stand out in front of their surroundings in "
            "depth as a fruit of proposal_size_mm would, whose colour is in proposal_range and that no colour blob "
            "holds (a breaker's yellow-green side, a fruit the light greyed): kept only where the depth check finds "
            "a fruit there. Needs depth aligned to colour.",
        )
        proposal_range: ColorRange = Field(
            default_factory=lambda: ColorRange(hue_deg=(330.0, 70.0), saturation=(0.2, 1.0), value=(0.1, 1.0)),
            description="The colours a region found by depth alone may have (default: red to yellow with some "
            "colour; foliage, yellowing leaves and green fruit lie at hue 75-140, grey and white posts, pipes and "
            "sky below saturation 0.2).",
        )
        proposal_size_mm: tuple[SizeMm, SizeMm] = Field(
            (18.0, 120.0),
            description="The smallest and largest fruit across (mm) that depth_proposals looks for: a region must "
            "stand in front of its surroundings by a quarter of the smallest one's diameter.",
        )
        max_detections: int | None = Field(
            None,
            ge=1,
            le=100_000,
            description="Keep at most this many detections per frame, the largest masks (a 12 MP frame's full-frame "
            "masks take 12 MB each once copied downstream). None = no limit.",
        )
        edge_margin_px: int = Field(
            0, ge=0, le=100, description="Flag edge_cut when a box comes within this many pixels of the border."
        )
        class_name: str = Field("tomato", min_length=1, description="Class name given to every detection.")
        class_id: int = Field(0, ge=0, le=10_000, description="Class id given to every detection.")

        @model_validator(mode="after")
        def _intervals_ordered(self) -> Self:
            if self.min_area_px > self.max_area_px:
                raise ValueError(f"min_area_px {self.min_area_px} is above max_area_px {self.max_area_px}")
            if self.weak_chroma_ratio is not None and not (self.min_chroma_ratio or 0.0) > self.weak_chroma_ratio:
                raise ValueError(f"weak_chroma_ratio {self.weak_chroma_ratio} must be below min_chroma_ratio "
                                 f"({self.min_chroma_ratio}): it offers the candidates that fail it")
            if self.proposal_size_mm[0] > self.proposal_size_mm[1]:
                raise ValueError(f"proposal_size_mm {self.proposal_size_mm[0]} is above {self.proposal_size_mm[1]}")
            for name in ("lab_a", "lab_b"):
                interval = getattr(self, name)
                if interval is not None and interval[0] > interval[1]:
                    raise ValueError(f"{name} low {interval[0]} is above high {interval[1]}")
            return self

    def __init__(self, config: Config) -> None:
        self.config = config
        ranges = [*config.ranges, *([config.green_range] if config.green_range else [])]
        self._bounds = [b for r in ranges for b in r.bounds()]
        self._chroma_bounds = self._lab_chroma_bounds()
        self._set_scale(float(config.downscale))
        self._area_scale = 1.0
        self._set_weak_kernels()
        self._fx: float | None = None
        self._seeding = False  # this frame: grow_in_depth with depth, so patches smaller than a fruit are kept
        self._warned_cap = False

    def _set_scale(self, s: float) -> None:
        """Kernels and pixel limits for a mask `s` times smaller than the frame."""
        config = self.config
        self._scale = s
        self._open = _ellipse_kernel(config.open_px / s) if config.open_px else None
        self._close = _ellipse_kernel(config.close_px / s) if config.close_px else None
        self._otsu_context = _ellipse_kernel(_OTSU_CONTEXT_PX / s)
        self._stalk_px = round(config.stalk_filter_px / s)
        self._hole_limit_px = None if config.fill_holes_px is None else config.fill_holes_px / (s * s)

    def _set_weak_kernels(self) -> None:
        """The weak tier's kernels for this frame's scale and area scale."""
        smallest_radius = math.sqrt(self.config.min_area_px * self._area_scale / math.pi) / self._scale
        self._weak_opening = _ellipse_kernel(max(smallest_radius, 3.0))
        margin = max(self.config.close_px, self.config.open_px, 3) / self._scale
        self._claim_margin = _ellipse_kernel(2 * margin + 1)

    def _window_margin_px(self) -> int:
        """A margin around the candidates beyond which no cleaning step reaches (twice the sum of every kernel's
        radius, in working-mask pixels): outside it the masks stay empty, so cropping to it changes nothing."""
        kernels = [k for k in (self._open, self._close, self._weak_opening, self._claim_margin) if k is not None]
        reach = sum(k.shape[0] // 2 for k in kernels) + (self._stalk_px + 1 if self._stalk_px >= 2 else 0)
        return 2 * reach + 2

    def _working_scale(self, shape: tuple[int, int]) -> float:
        """How many times smaller than the frame the colour mask is made: `downscale`, or more for a large frame."""
        s = float(self.config.downscale)
        limit = self.config.working_long_side_px
        if limit is not None and max(shape) > limit * s:
            s = max(shape) / limit
        return s

    def _lab_chroma_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """cv2.inRange bounds on OpenCV's 8-bit Lab, which stores a* + 128 and b* + 128 (L* * 255 / 100)."""
        if self.config.lab_a is None and self.config.lab_b is None:
            return None
        low, high = [0, 0, 0], [255, 255, 255]
        for channel, interval in ((1, self.config.lab_a), (2, self.config.lab_b)):
            if interval is not None:
                low[channel] = max(0, math.ceil(interval[0]) + 128)
                high[channel] = min(255, math.floor(interval[1]) + 128)
        return np.array(low, np.uint8), np.array(high, np.uint8)

    def _colour_masks(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """The fruit-colour mask, and with `weak_chroma_ratio` the weak-colour mask (which holds it)."""
        hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV_FULL)
        mask = cv2.inRange(hsv, *self._bounds[0])
        for low, high in self._bounds[1:]:
            mask |= cv2.inRange(hsv, low, high)
        c = self.config
        weak = None
        if (c.min_chroma is not None or c.min_chroma_ratio is not None) and mask.any():
            ratios = [c.min_chroma_ratio, *[r for r in (c.grow_chroma_ratio, c.weak_chroma_ratio) if r is not None]]
            strong, *lower = _chroma_candidates(rgb, mask, c.min_chroma, *ratios)
            if c.grow_chroma_ratio is not None:
                strong = _hysteresis(strong, lower.pop(0))
            weak = lower.pop(0) if c.weak_chroma_ratio is not None else None
            mask = strong
        mask = self._lab_filters(rgb, mask)
        return mask, None if weak is None else self._lab_filters(rgb, weak)

    def _lab_filters(self, rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """`mask` less the candidates that Otsu's lightness threshold or the a*/b* intervals drop."""
        if not (self.config.otsu_lightness or self._chroma_bounds is not None) or not mask.any():
            return mask
        lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2Lab)
        if self.config.otsu_lightness:
            # Otsu over the candidates and their surroundings separates bright fruit from the darker
            # background around it (seed 002 thresholds L* in a box twice the fruit's size).
            lightness = cv2.extractChannel(lab, 0)
            if cv2.countNonZero(mask) == mask.size:
                around = lightness  # every pixel is a candidate (no HSV gate): the context is the frame
            else:
                context = cv2.dilate(mask, self._otsu_context)
                around = lightness[context > 0].reshape(-1, 1)
            t, _ = cv2.threshold(around, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
            mask &= cv2.threshold(lightness, t, 255, cv2.THRESH_BINARY)[1]
        if self._chroma_bounds is not None:
            mask &= cv2.inRange(lab, *self._chroma_bounds)
        return mask

    def _weak_only(self, weak: np.ndarray, strong: np.ndarray, strong_labels: _Labels,
                   pixel_area: float) -> np.ndarray:
        """The (cleaned) weak-colour mask less the fruit-colour blobs large enough to be detections and a margin
        around them: a fruit found by its colour is never found again by its paler rim, while a pale fruit
        touching it is still offered on its own. `strong_labels` are the components of `strong`; `pixel_area`
        is the frame area of one mask pixel."""
        rest = cv2.morphologyEx(cv2.subtract(weak, strong), cv2.MORPH_OPEN, self._weak_opening)
        if not rest.any():  # nothing pale enough to be a fruit of its own: the common case, kept cheap
            return rest
        _, labels, stats = strong_labels
        smallest = self.config.min_area_px * self._area_scale * (SEED_AREA_SHARE if self._seeding else 1.0)
        large = stats[:, cv2.CC_STAT_AREA] * pixel_area >= smallest
        large[0] = False
        if not large.any():
            return cv2.morphologyEx(weak, cv2.MORPH_OPEN, self._weak_opening)
        kept = large[labels]  # the blobs that are detections of their own
        claimed = fill_holes(kept.view(np.uint8) * np.uint8(255), None)
        claimed = cv2.dilate(claimed, self._claim_margin)
        # What is left of a pale rim is a thin ring: an opening as wide as the smallest fruit's radius
        # removes it and keeps a pale fruit. A wider rim would close, holes filled, into that fruit again.
        rest = cv2.morphologyEx(cv2.subtract(weak, claimed), cv2.MORPH_OPEN, self._weak_opening)
        if not rest.any():
            return rest
        n_rest, rest_labels = cv2.connectedComponents(fill_holes(rest, None), connectivity=8, ltype=cv2.CV_32S)
        encloses = np.zeros(n_rest, bool)
        encloses[rest_labels[kept]] = True
        encloses[0] = False
        if encloses.any():
            rest[encloses[rest_labels]] = 0
        return rest

    def _clean(self, mask: np.ndarray) -> np.ndarray:
        if self._open is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._open)
        if self._close is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self._close)
        if self._stalk_px >= 2 or self._hole_limit_px is not None:
            # Holes first, as in seed 002: the stalk filter would cut the thin rim beside a highlight.
            mask = fill_holes(mask, self._hole_limit_px)
        if self._stalk_px >= 2:
            mask = stalk_filter(mask, self._stalk_px)
        return mask

    def _depth_proposals(self, frame: Frame, rgb: np.ndarray, window: _Window | None,
                         strong: np.ndarray | None, weak: np.ndarray | None) -> tuple[list[_Component], np.ndarray | None]:
        """Regions standing out in depth as a fruit would, of a colour in proposal_range, each split as colour
        blobs are (fieldsize_builtin.detectors._depth_bumps), with the weak colour blobs they supersede.

        A region holding most of a strong blob (`strong`, the window's part of the working mask) is that blob's
        fruit, found already (its shaded side, the rest of a breaker whose blush the colour found): not offered.
        A region holding most of a weak blob (`weak`) is that blob's fruit with the outline depth gives it (a
        pale breaker whose blush alone passed, a reddish leaf on its rim): offered, and the blob's pixels are
        returned (on the window's grid; None when there are none) to be dropped from the weak tier."""
        mask_shape = rgb.shape[:2]
        depth = _depth_on_grid(frame.depth, mask_shape)
        depth_mm = depth.astype(np.float32) * np.float32(frame.depth_mm_per_unit)
        depth_fx = frame.depth_intrinsics.fx if frame.depth_intrinsics is not None else D435_FOCAL_PX
        bumps = standing_out(depth_mm, frame.intrinsics.fx / self._scale, depth_fx, self.config.proposal_size_mm)
        if not bumps.any():
            return [], None
        # Where a fruit found by depth alone may lie: of a colour in proposal_range, judged on a coarse grid where
        # a pale fruit's average colour is its own; the outline comes from the depth.
        mh, mw = mask_shape
        q = max(1, math.ceil(max(mh, mw) / COARSE_LONG_SIDE_PX))
        coarse_size = (max(1, mw // q), max(1, mh // q))
        hsv = cv2.cvtColor(cv2.resize(rgb, coarse_size, interpolation=cv2.INTER_LINEAR), cv2.COLOR_RGB2HSV_FULL)
        allowed = np.zeros(hsv.shape[:2], np.uint8)
        for low, high in self.config.proposal_range.bounds():
            allowed |= cv2.inRange(hsv, low, high)
        bumps &= cv2.resize(allowed, (mw, mh), interpolation=cv2.INTER_NEAREST)
        bumps = cv2.morphologyEx(bumps, cv2.MORPH_OPEN, self._weak_opening)  # holes: filled per component
        margin = _ellipse_kernel(self._claim_margin.shape[0] / q + 2)
        if strong is not None and window is not None:
            bumps = self._room_for_a_fruit(bumps, self._coarse(strong, window, coarse_size), margin, frame.shape)
        if not bumps.any():
            return [], None
        whole = _Window(0, 0, mw, mh, mask_shape)
        split_depth = depth if self.config.split_depth_edges else None
        found = self._components(bumps, whole, frame.shape, split_depth, frame.depth_mm_per_unit)
        # Depth alone must see the whole outline step back: a region the frame's edge cuts may be a post, a
        # trunk or the ground running on out of view.
        h, w = frame.shape
        found = [c for c in found if c.box[0] > 0 and c.box[1] > 0 and c.box[2] < w and c.box[3] < h]
        if not found or strong is None or window is None:
            return found, None
        # Each region is judged against the colour blobs on the coarse grid; one lying mostly in a blob's margin
        # is its rim, standing out with it.
        n_strong, strong_labels = cv2.connectedComponents(self._coarse(strong, window, coarse_size), connectivity=8)
        strong_area = np.bincount(strong_labels.ravel(), minlength=n_strong)
        if weak is not None:
            n_weak, weak_labels = cv2.connectedComponents(self._coarse(weak, window, coarse_size), connectivity=8)
        else:
            n_weak, weak_labels = 1, np.zeros_like(strong_labels)
        weak_area = np.bincount(weak_labels.ravel(), minlength=n_weak)
        regions = [_on_grid(c, (h, w), strong_labels.shape) for c in found]
        owned_strong = [_held_most(strong_labels, strong_area, r) for r in regions]
        owned_weak = [_held_most(weak_labels, weak_area, r) for r in regions]
        superseded_labels = np.zeros(n_weak, bool)
        for own_s, own_w in zip(owned_strong, owned_weak):
            if not own_s.any():
                superseded_labels |= own_w
        held = (strong_labels > 0) | ((weak_labels > 0) & ~superseded_labels[weak_labels])
        near_held = cv2.dilate(held.view(np.uint8), margin) > 0
        kept = [c for c, r, own_s in zip(found, regions, owned_strong)
                if not own_s.any() and np.count_nonzero(near_held & r) * 2 < np.count_nonzero(r)]
        if not kept or not superseded_labels.any():
            return kept, None
        full = cv2.resize(superseded_labels[weak_labels].view(np.uint8) * np.uint8(255), (mw, mh),
                          interpolation=cv2.INTER_NEAREST)
        return kept, cv2.bitwise_and(window.crop(full), weak)

    def _room_for_a_fruit(self, bumps: np.ndarray, coarse_strong: np.ndarray, margin: np.ndarray,
                          full_shape: tuple[int, int]) -> np.ndarray:
        """`bumps` without its connected regions (on the coarse grid of `coarse_strong`) that hold, beyond
        the strong blobs and their margin, less than half the smallest blob: no part of them could be
        offered (a part mostly in a blob's margin is not), so they are not split at all."""
        gh, gw = coarse_strong.shape
        coarse = cv2.resize(bumps, (gw, gh), interpolation=cv2.INTER_NEAREST)
        n, labels = cv2.connectedComponents(coarse, connectivity=8, ltype=cv2.CV_32S)
        if n <= 1:
            return bumps
        free = np.bincount(labels[cv2.dilate(coarse_strong, margin) == 0], minlength=n)
        h, w = full_shape
        least = self.config.min_area_px * self._area_scale / ((h / gh) * (w / gw)) / 2
        drop = free < least
        drop[0] = False
        if not drop.any():
            return bumps
        mh, mw = bumps.shape
        dropped = cv2.resize(drop[labels].view(np.uint8), (mw, mh), interpolation=cv2.INTER_NEAREST)
        return cv2.bitwise_and(bumps, cv2.bitwise_not(dropped * np.uint8(255)))

    @staticmethod
    def _coarse(window_mask: np.ndarray, window: _Window, coarse_size: tuple[int, int]) -> np.ndarray:
        full = np.zeros(window.mask_shape, np.uint8)
        window.crop(full)[:] = window_mask
        return cv2.resize(full, coarse_size, interpolation=cv2.INTER_NEAREST)

    def _depth(self, frame: Frame, mask_shape: tuple[int, int]) -> np.ndarray | None:
        """Raw depth on the mask's pixel grid (the centre sample of each downscaled pixel), or None."""
        if not self.config.split_depth_edges:
            return None
        depth = _depth_on_grid(frame.depth, mask_shape)
        return depth if depth.any() else None

    def _split(self, roi: np.ndarray, depth_mm: np.ndarray | None, solidity: float, scale: float) -> list[np.ndarray]:
        """One component's mask as one mask per fruit: cut at depth steps, then where the outline pinches."""
        min_area = self.config.min_area_px * self._area_scale / (scale * scale)
        parts = [roi]
        if depth_mm is not None:
            parts = split_at_depth_edges(roi, depth_mm, min_area, self.config.depth_jump_mm,
                                         self.config.depth_jump_sigmas)
        if not self.config.split_touching:
            return parts
        min_radius = np.sqrt(min_area / np.pi)
        out = []
        solidities = [solidity] if len(parts) == 1 and parts[0] is roi else _solidity_behind(parts, depth_mm)
        for part, part_solidity in zip(parts, solidities):
            if part_solidity < self.config.split_solidity:
                out.extend(split_touching(part, min_radius, self.config.split_neck_ratio, depth_mm,
                                          self._fx / scale if self._fx else None))
            else:
                out.append(part)
        return out

    def _components(
        self, mask: np.ndarray, window: _Window, full_shape: tuple[int, int], depth: np.ndarray | None = None,
        mm_per_unit: float = 1.0, labelled: _Labels | None = None,
    ) -> list[_Component]:
        """The detections among the blobs of `mask`, the window's part of the working mask (`labelled`: its
        components, when already found); `depth` is the window's too."""
        if labelled is None:
            if not mask.any():
                return []
            labelled = _label(mask)
        _, labels, stats = labelled
        h, w = full_shape
        sy, sx = h / window.mask_shape[0], w / window.mask_shape[1]
        area = stats[1:, cv2.CC_STAT_AREA] * (sx * sy)
        low, high = self.config.min_area_px * self._area_scale, self.config.max_area_px * self._area_scale
        # With growth in depth the smallest area is the fruit's: a smaller patch of colour may grow to one.
        smallest = low * SEED_AREA_SHARE if self._seeding else low
        # Too large a blob may be fruit merged with fruit-coloured background that depth can cut away: with
        # depth to split it, the largest area applies to its parts, not to it.
        splittable = depth is not None and self.config.split_depth_edges
        keep = np.flatnonzero((area >= smallest) & ((area <= high) | splittable)) + 1
        out = []
        for label in keep:
            x, y, bw, bh = (int(v) for v in stats[label, :4])
            roi = (labels[y : y + bh, x : x + bw] == label).astype(np.uint8)
            contours, _ = cv2.findContours(roi, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            outline = max(contours, key=len)
            if self._hole_limit_px is None:
                cv2.drawContours(roi, [outline], -1, 1, thickness=cv2.FILLED)  # fills holes (highlights)
            solidity = _outline_solidity(outline)
            roi_depth = None if depth is None else depth[y : y + bh, x : x + bw] * np.float32(mm_per_unit)
            whole = roi.astype(bool)
            parts = self._split(whole, roi_depth, solidity, max(sx, sy))
            x, y = x + window.x0, y + window.y0  # from here on in the working mask's coordinates
            if len(parts) > 1 or parts[0] is not whole:  # split, or background behind one fruit trimmed off
                out.extend(self._part(part, x, y, sx, sy, full_shape) for part in parts
                           if part.sum() * (sx * sy) <= high)
                continue
            if area[label - 1] <= high:
                component = self._scaled(whole, (x, y, bw, bh), solidity, sx, sy, full_shape)
                out.append(dataclasses.replace(component, seed=True) if area[label - 1] < low else component)
        return out

    @staticmethod
    def _scaled(
        roi: np.ndarray, xywh: tuple[int, int, int, int], solidity: float, sx: float, sy: float,
        full_shape: tuple[int, int],
    ) -> _Component:
        """A component found on the (possibly downscaled) mask, in full-frame coordinates."""
        h, w = full_shape
        x, y, bw, bh = xywh
        x1, y1 = round(x * sx), round(y * sy)
        x2, y2 = min(w, round((x + bw) * sx)), min(h, round((y + bh) * sy))
        if (x2 - x1, y2 - y1) != (bw, bh):
            roi = cv2.resize(roi.astype(np.uint8), (x2 - x1, y2 - y1), interpolation=cv2.INTER_NEAREST) > 0
        return _Component((x1, y1, x2, y2), roi, solidity)

    def _part(self, part: np.ndarray, x: int, y: int, sx: float, sy: float, full_shape: tuple[int, int]) -> _Component:
        """One fruit split off a blob: its own tight box, mask and solidity."""
        ys, xs = np.nonzero(part)
        r0, r1, c0, c1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        roi = part[r0:r1, c0:c1]
        return self._scaled(roi, (x + int(c0), y + int(r0), int(c1 - c0), int(r1 - r0)), _solidity(roi), sx, sy,
                            full_shape)

    def _grown(self, components: list[_Component], frame: Frame) -> list[_Component | None]:
        """Each component grown to the fruit's rim along its depth surface, where that growth is a fruit
        (fieldsize_builtin.detectors._depth_grow). None for a seed (a patch smaller than a fruit) that grew
        to no fruit of the smallest area, and for a patch lying mostly on a fruit that a larger patch grew
        to already (two blush patches of one fruit are one fruit)."""
        h, w = frame.shape
        claimed = np.zeros((h, w), np.int32)
        for i, c in enumerate(components, start=1):
            x1, y1, x2, y2 = c.box
            claimed[y1:y2, x1:x2][c.mask] = i
        depth_mm = frame.depth.astype(np.float32) * np.float32(frame.depth_mm_per_unit)
        depth_fx = frame.depth_intrinsics.fx if frame.depth_intrinsics is not None else frame.intrinsics.fx
        low = self.config.min_area_px * self._area_scale
        out: list[_Component | None] = list(components)
        taken = np.zeros((h, w), bool)  # the fruit grown so far
        for k in np.argsort([-int(np.count_nonzero(c.mask)) for c in components], kind="stable"):
            c, label = components[k], int(k) + 1
            x1, y1, x2, y2 = c.box
            if np.count_nonzero(taken[y1:y2, x1:x2][c.mask]) > 0.5 * np.count_nonzero(c.mask):
                out[k] = None
                continue
            grown = grow_in_depth(depth_mm, c.mask, c.box, claimed, label, frame.intrinsics, depth_fx,
                                  self.config.grow_max_mm)
            if grown is None:
                out[k] = None if c.seed else c
                continue
            if c.seed and np.count_nonzero(grown.mask) < low:
                out[k] = None
                continue
            grown = self._one_fruit(grown, c, depth_mm)
            out[k] = _Component(grown.box, grown.mask, _solidity(grown.mask))
            gx1, gy1, gx2, gy2 = grown.box
            region = claimed[gy1:gy2, gx1:gx2]
            region[grown.mask & (region == 0)] = label  # later patches grow around this fruit, not into it
            taken[gy1:gy2, gx1:gx2] |= grown.mask
        return out

    def _one_fruit(self, grown: Grown, patch: _Component, depth_mm: np.ndarray) -> Grown:
        """A growth that took a touching fruit with it, cut where the outline pinches (split_touching):
        the part holding most of the patch."""
        solidity = _solidity(grown.mask)
        if not self.config.split_touching or solidity >= self.config.split_solidity:
            return grown
        gx1, gy1, gx2, gy2 = grown.box
        min_radius = np.sqrt(self.config.min_area_px * self._area_scale / np.pi)
        parts = split_touching(grown.mask, min_radius, self.config.split_neck_ratio, depth_mm[gy1:gy2, gx1:gx2],
                               self._fx)
        if len(parts) < 2:
            return grown
        own = np.zeros(grown.mask.shape, bool)
        x1, y1, x2, y2 = patch.box
        ox1, oy1, ox2, oy2 = max(x1, gx1), max(y1, gy1), min(x2, gx2), min(y2, gy2)
        own[oy1 - gy1 : oy2 - gy1, ox1 - gx1 : ox2 - gx1] = patch.mask[oy1 - y1 : oy2 - y1, ox1 - x1 : ox2 - x1]
        best = max(parts, key=lambda part: int(np.count_nonzero(part & own)))
        ys, xs = np.nonzero(best)
        r0, r1, c0, c1 = int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1
        return Grown((gx1 + c0, gy1 + r0, gx1 + c1, gy1 + r1), best[r0:r1, c0:c1])

    def detect(self, frame: Frame) -> Detections:
        rgb = frame.color
        h, w = frame.shape
        if _grey(rgb):
            raise PluginError(
                f"the color detector needs a colour image, and frame {frame.index} is grey (R = G = B in every "
                "pixel: a y8 or infrared stream recorded as colour?); record the RGB stream, or use a learned detector"
            )
        s = self._working_scale((h, w))
        if s != self._scale:
            self._set_scale(s)
        reference = self.config.areas_at_fx
        self._area_scale = 1.0 if reference is None else (frame.intrinsics.fx / reference) ** 2
        self._fx = frame.intrinsics.fx
        self._seeding = self.config.grow_in_depth and bool(frame.depth.any())  # patches that may grow to fruit
        if s > 1:
            rgb = cv2.resize(rgb, (max(1, int(w / s)), max(1, int(h / s))), interpolation=cv2.INTER_AREA)
        strong, weak = self._colour_masks(rgb)
        if self.config.fill_clipped:
            strong = fill_clipped_highlights(strong, rgb)
            weak = None if weak is None else cv2.bitwise_or(weak, strong)  # the weak mask holds the strong one
        self._set_weak_kernels()
        window = _Window.around(strong, weak, self._window_margin_px())
        proposing = self.config.depth_proposals and bool(frame.depth.any())
        if window is None and not proposing:  # no candidate pixel: nothing to clean or label
            return Detections.empty()
        components: list[_Component] = []
        weak_components: list[_Component] = []
        mask = weak_only = depth = None
        if window is not None:
            # Cleaning and labelling see only the candidates' box with a margin wider than what the morphology
            # reaches: outside it the masks stay empty, and the results inside are those of the whole frame.
            mask = self._clean(window.crop(strong))
            depth = self._depth(frame, window.mask_shape)
            depth = None if depth is None else window.crop(depth)
            labelled = _label(mask)
            components = self._components(mask, window, (h, w), depth, frame.depth_mm_per_unit, labelled)
            if weak is not None and frame.depth.any():
                pixel_area = (h / window.mask_shape[0]) * (w / window.mask_shape[1])
                weak_only = self._weak_only(self._clean(window.crop(weak)), mask, labelled, pixel_area)
                weak_components = self._components(weak_only, window, (h, w), depth, frame.depth_mm_per_unit)
        if proposing:
            proposals, superseded = self._depth_proposals(frame, rgb, window, mask, weak_only)
            if superseded is not None:
                weak_only = cv2.subtract(weak_only, superseded)
                weak_components = self._components(weak_only, window, (h, w), depth, frame.depth_mm_per_unit)
            weak_components += proposals
        cap = self.config.max_detections
        if cap is not None and len(components) + len(weak_components) > cap:
            if not self._warned_cap:
                self._warned_cap = True
                log.warning("warning: color detector: %d blobs in frame %d, kept the largest %d (max_detections); "
                            "later frames over the limit are not reported", len(components) + len(weak_components),
                            frame.index, cap)
            components = _largest(components, cap)
            weak_components = _largest(weak_components, cap - len(components))
        n_strong = len(components)
        components = components + weak_components
        n = len(components)
        if n == 0:
            return Detections.empty()
        if self._seeding:
            grown = self._grown(components, frame)
            n_strong = sum(c is not None for c in grown[:n_strong])
            components = [c for c in grown if c is not None]
            n = len(components)
            if n == 0:
                return Detections.empty()
        xyxy = np.array([c.box for c in components], np.float64)
        # np.zeros commits memory only for the pages written: each mask costs about its box's rows, not h * w.
        masks = np.zeros((n, h, w), bool)
        for i, c in enumerate(components):
            x1, y1, x2, y2 = c.box
            masks[i, y1:y2, x1:x2] = c.mask
        m = self.config.edge_margin_px
        edge = (xyxy[:, 0] <= m) | (xyxy[:, 1] <= m) | (xyxy[:, 2] >= w - m) | (xyxy[:, 3] >= h - m)
        flags = np.where(edge, int(Flag.EDGE_CUT), 0).astype(np.int64)
        flags[n_strong:] |= int(Flag.WEAK_EVIDENCE)
        tests = self.config.ellipse_tests
        if tests is not None:
            rejected = np.array([not tests.passed(c.mask) for c in components])
            flags[rejected] |= int(Flag.SHAPE_REJECTED)
        return Detections(
            xyxy=xyxy,
            confidence=np.array([c.solidity for c in components]),
            class_id=np.full(n, self.config.class_id, np.int64),
            class_name=np.full(n, self.config.class_name, dtype=object),
            mask=masks,
            flags=flags,
        )
