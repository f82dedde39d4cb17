"""Split one colour blob into fruit at different depths: cut it along the depth steps where one fruit hides another.

Where a fruit hangs in front of another, both are fruit-coloured and the colour mask holds them as one blob,
but the depth jumps at the front fruit's outline. Cutting the blob along those jumps separates the fruit; a
single fruit's steep rim makes cuts too, but they only fray its outline and never enclose a part of it.
"""

from __future__ import annotations

import cv2
import numpy as np

D435_FOCAL_PX = 383.0  # the depth imager's focal length at 640x480
D435_BASELINE_MM = 50.0
D435_SUBPIXEL_PX = 0.08  # rms disparity noise
MIN_COMPACTNESS = 0.3  # half a fruit is 0.5; a stalk strip ten times as long as wide 0.13
MIN_OCCLUDING_FRACTION = 0.3  # of a shared border that must be an occluding step for two parts to stay apart
EDGE_RIM_PX = 3.0  # depth and colour edges agree within this much
MAX_FRUIT_MM = 150.0  # the largest fruit: two parts of one fruit seen from the front differ in depth by less
# than its radius, so parts farther apart in depth than that are never one fruit


def stereo_sigma_mm(z_mm: np.ndarray, focal_px: float, baseline_mm: float, subpixel_px: float) -> np.ndarray:
    """Depth noise of an active stereo camera: sigma_z = z^2 * subpixel / (f * B)."""
    return z_mm * z_mm * (subpixel_px / (focal_px * baseline_mm))


def finite_median(values: np.ndarray) -> float:
    """np.median of a 1-D array without NaN: the same value, at a fraction of the cost on the few thousand pixels
    of a part (np.median's checks and dispatch cost more than its partition)."""
    n = values.size
    half = n // 2
    if n % 2:
        return float(np.partition(values, half)[half])
    return float(np.partition(values, (half - 1, half))[half - 1 : half + 1].mean())


def _nearest_filled(depth_mm: np.ndarray, source: np.ndarray) -> np.ndarray:
    """`depth_mm` where `source` is set, elsewhere the value of the nearest `source` pixel."""
    # With DIST_LABEL_PIXEL every zero pixel of the input gets its own label, in raster order.
    _, labels = cv2.distanceTransformWithLabels(
        (~source).view(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    return depth_mm[source][labels - 1]


def _depth_steps(z: np.ndarray, mask: np.ndarray, threshold: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per axis (rows, then columns), the 4-neighbour pairs (i, i+1) inside the mask whose depths differ by more
    than the threshold: (where pixel i is the farther, where pixel i+1 is)."""
    out = []
    for axis in (0, 1):
        a = [slice(None), slice(None)]
        b = [slice(None), slice(None)]
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        za, zb = z[tuple(a)], z[tuple(b)]
        limit = np.maximum(threshold[tuple(a)], threshold[tuple(b)])
        step = mask[tuple(a)] & mask[tuple(b)] & (np.abs(za - zb) > limit)
        out.append((step & (za > zb), step & (zb > za)))
    return out


def _cut(steps: list[tuple[np.ndarray, np.ndarray]], shape: tuple[int, int]) -> np.ndarray:
    """The farther pixel of every step.

    Marking the farther side of each step leaves no 4-neighbour pair across it unmarked, so the parts, taken
    4-connected, cannot leak through a diagonal step of the cut line.
    """
    cut = np.zeros(shape, bool)
    for axis, (a_far, b_far) in enumerate(steps):
        a = [slice(None), slice(None)]
        b = [slice(None), slice(None)]
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        cut[tuple(a)] |= a_far
        cut[tuple(b)] |= b_far
    return cut


def _labels_at(labels: np.ndarray, rows: np.ndarray, cols: np.ndarray, axis: int, k: int) -> np.ndarray:
    """labels at (rows, cols) moved k pixels along `axis` (0 past the border)."""
    at = (rows if axis == 0 else cols) + k
    inside = (at >= 0) & (at < labels.shape[axis])
    out = np.zeros(len(at), labels.dtype)
    out[inside] = labels[at[inside], cols[inside]] if axis == 0 else labels[rows[inside], at[inside]]
    return out


def _occlusion_steps(steps: list[tuple[np.ndarray, np.ndarray]], labels: np.ndarray, n: int) -> np.ndarray:
    """counts[i, j]: steps from a pixel of part i straight onto part j behind it (across a cut line 1-2 pixels
    wide). A stalk lying across one fruit has the fruit behind it on both sides, but its two sides never step
    onto each other. Only the step pixels are looked at."""
    counts = np.zeros((n + 1, n + 1), np.int64)
    for axis, (a_far, b_far) in enumerate(steps):
        for far, near_shift, beyond in ((b_far, 0, (2, 3)), (a_far, 1, (-1, -2))):
            rows, cols = np.nonzero(far)
            if not rows.size:
                continue
            near = _labels_at(labels, rows, cols, axis, near_shift)
            first = _labels_at(labels, rows, cols, axis, beyond[0])
            behind = np.where(first > 0, first, _labels_at(labels, rows, cols, axis, beyond[1]))
            hit = (near > 0) & (behind > 0) & (near != behind)
            np.add.at(counts, (near[hit], behind[hit]), 1)
    return counts


def _borders(owner: np.ndarray, near_enough: np.ndarray, n: int) -> np.ndarray:
    """counts[i, j]: 4-neighbour pixel pairs owned by parts i and j, both near a part, i.e. their shared border."""
    counts = np.zeros((n + 1, n + 1), np.int64)
    for axis in (0, 1):
        a = [slice(None), slice(None)]
        b = [slice(None), slice(None)]
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        oa, ob = owner[tuple(a)], owner[tuple(b)]
        hit = (oa != ob) & (oa > 0) & (ob > 0) & near_enough[tuple(a)] & near_enough[tuple(b)]
        np.add.at(counts, (oa[hit], ob[hit]), 1)
    return counts + counts.T


def _compactness(part: np.ndarray, offset: tuple[int, int] = (0, 0)) -> float:
    """Area / area of the smallest enclosing circle: about 1 for a fruit seen whole, 0.5 for half a fruit, small
    for a stalk. `offset` (x, y): where `part`, a crop, lies in the mask (the circle is found in the mask's
    coordinates, so a crop gives exactly the whole mask's value)."""
    points = cv2.findNonZero(part.view(np.uint8))
    if offset != (0, 0):
        points = points + np.array(offset, points.dtype)
    _, radius = cv2.minEnclosingCircle(points)
    return float(part.sum()) / (np.pi * max(radius, 0.5) ** 2)


def _box(stats: np.ndarray, k: int) -> tuple[slice, slice]:
    """The rows and columns of component k's bounding box (connectedComponentsWithStats' stats)."""
    x, y, w, h = (int(v) for v in stats[k, :4])
    return slice(y, y + h), slice(x, x + w)


def _nearest_labelled(kept: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every pixel's nearest set pixel of `kept` (1-based, in raster order), and the distance to it."""
    dist, nearest = cv2.distanceTransformWithLabels(
        (~kept).view(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    return nearest, dist


def _nearest_owner(parts: np.ndarray, nearest: tuple[np.ndarray, np.ndarray] | None = None,
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Every pixel's nearest labelled pixel's label, and the distance to it. `nearest`: `_nearest_labelled` of
    parts > 0, where already known (relabelling parts leaves it as it is)."""
    kept = parts > 0
    index, dist = _nearest_labelled(kept) if nearest is None else nearest
    return parts[kept][index - 1], dist


def split_at_depth_edges(
    mask: np.ndarray,
    depth_mm: np.ndarray,
    min_area_px: float,
    min_jump_mm: float = 15.0,
    noise_sigmas: float = 6.0,
    focal_px: float = D435_FOCAL_PX,
    baseline_mm: float = D435_BASELINE_MM,
    subpixel_px: float = D435_SUBPIXEL_PX,
    min_compactness: float = MIN_COMPACTNESS,
    min_occluding_fraction: float = MIN_OCCLUDING_FRACTION,
    max_fruit_mm: float = MAX_FRUIT_MM,
) -> list[np.ndarray]:
    """Split a blob's mask along depth discontinuities; every mask pixel ends in exactly one part.

    `mask` (bool) and `depth_mm` (float, 0 or NaN where there is no depth) have the same shape, e.g. one
    component's box. Neighbours differ by a step when their depths (invalid ones take the nearest valid
    depth in the mask, so a hole is never a cut by itself) differ by more than max(min_jump_mm,
    noise_sigmas * sigma_z(z)), sigma_z the stereo noise at focal length `focal_px` (depth imager pixels),
    baseline and rms subpixel disparity noise. The 4-connected parts of the mask less the steps' pixels with
    at least `min_area_px` pixels and as thick as a small fruit are candidates. Two neighbouring candidates
    join unless one steps straight onto the other (an occluding outline) along at least
    `min_occluding_fraction` of their shared border: the two sides of a stalk across one fruit join, even on
    a steep rim where they differ in depth; but never two whose median depths differ by more than half of
    `max_fruit_mm` (the radius of the largest fruit: a fruit in front of a fruit-coloured board or of sunlit
    soil is not one body with it, whatever their border looks like). Candidates less compact than
    `min_compactness` (area over the smallest enclosing circle's; a stalk strip) are not fruit. The rest of
    the mask (cut lines, crumbs, stalks) goes to the nearest kept part, unless it lies farther behind that
    part than the largest fruit's radius: background seen around a fruit belongs to no part, and a single
    fruit merged with such background comes back alone. Returns [mask] when there is nothing to cut.
    """
    if np.count_nonzero(mask) < 2 * min_area_px:
        return [mask]
    valid = mask & np.isfinite(depth_mm) & (depth_mm > 0)
    if not valid.any():
        return [mask]
    z = _nearest_filled(depth_mm, valid) if not valid.all() else depth_mm
    threshold = np.maximum(min_jump_mm, noise_sigmas * stereo_sigma_mm(z, focal_px, baseline_mm, subpixel_px))
    steps = _depth_steps(z, mask, threshold)
    if not any(s.any() for pair in steps for s in pair):
        return [mask]
    inside = (mask & ~_cut(steps, mask.shape)).view(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(inside, connectivity=4, ltype=cv2.CV_32S)
    big = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= min_area_px) + 1
    if not big.size:
        return [mask]
    # A fruit's part is big and thick; a stalk in front of a fruit is cut out as a thin strip, which is not.
    min_thickness = 0.5 * np.sqrt(min_area_px / np.pi)
    thickness = cv2.distanceTransform(inside, cv2.DIST_L2, 3)
    # Each part's pixels are taken from its own box: the same pixels, in the same order, as from the whole mask.
    boxes = {int(k): _box(stats, k) for k in big}
    own = {k: labels[b] == k for k, b in boxes.items()}
    cores = [k for k, b in boxes.items() if thickness[b][own[k]].max() >= min_thickness
             and _compactness(own[k], (b[1].start, b[0].start)) >= min_compactness]
    if not cores:
        return [mask]
    lut = np.zeros(n, np.int32)
    lut[cores] = np.arange(1, len(cores) + 1)
    core_z = np.array([0.0] + [finite_median(z[boxes[k]][own[k]]) for k in cores])
    if len(cores) == 1 and np.count_nonzero(mask & (z > core_z[1] + max_fruit_mm / 2)) < min_area_px:
        return [mask]  # one fruit, and no background behind it worth cutting away
    parts = lut[labels]
    nearest = _nearest_labelled(parts > 0)
    parts = _join_across_stalks(parts, len(cores), steps, reach_px=2 * min_thickness,
                                min_fraction=min_occluding_fraction, core_z=core_z, max_gap_mm=max_fruit_mm / 2,
                                nearest=nearest)
    n_parts = int(parts.max())
    owner, away_px = _nearest_owner(parts, nearest)
    part_z = np.zeros(n_parts + 1)
    for k in range(1, n_parts + 1):
        part_z[k] = finite_median(z[parts == k])
    # A leftover pixel far behind its nearest part belongs to the nearest part at about its depth (a cut line
    # between two fruit), if there is one; else it is background seen around the fruit, and no part's.
    # A rim a few pixels wide is the fruit's own edge seen with the depth of what lies behind it (stereo edges
    # are fattened, shadowed and registered to colour within a pixel or two): it stays with the fruit.
    stray = mask & (parts == 0) & (z > part_z[owner] + max_fruit_mm / 2) & (away_px > EDGE_RIM_PX)
    if stray.any():
        reach = np.full((int(stray.sum()), n_parts), np.inf, np.float32)
        for k in range(1, n_parts + 1):
            near_in_depth = np.abs(z[stray] - part_z[k]) <= max_fruit_mm / 2
            if near_in_depth.any():
                away = cv2.distanceTransform((parts != k).view(np.uint8), cv2.DIST_L2, 3)[stray]
                reach[:, k - 1] = np.where(near_in_depth, away, np.inf)
        closest = np.argmin(reach, axis=1)
        owner[stray] = np.where(np.isfinite(reach[np.arange(len(closest)), closest]), closest + 1, 0)
    owner = np.where(mask, owner, 0)
    if n_parts == 1 and owner.sum() > mask.sum() - min_area_px:
        return [mask]  # one fruit, nothing worth trimming behind it
    out = [owner == k for k in range(1, n_parts + 1)]
    return [p for p in out if p.any()]


def _join_across_stalks(parts: np.ndarray, n: int, steps: list[tuple[np.ndarray, np.ndarray]], reach_px: float,
                        min_fraction: float, core_z: np.ndarray | None = None,
                        max_gap_mm: float = np.inf, nearest: tuple[np.ndarray, np.ndarray] | None = None,
                        ) -> np.ndarray:
    """Relabel `parts` (1..n) so that neighbours with no occluding step along most of their border share a label,
    unless their median depths (`core_z`, indexed by label) differ by more than `max_gap_mm`.

    Neighbours are parts whose nearest-part regions touch within `reach_px` of both (`nearest`: see
    `_nearest_owner`).
    """
    if n < 2:
        return parts
    owner, dist = _nearest_owner(parts, nearest)
    border = _borders(owner, dist <= reach_px, n)
    occluding = _occlusion_steps(steps, parts, n)
    occluding = occluding + occluding.T
    group = np.arange(n + 1)
    for i, j in zip(*np.nonzero(np.triu(border))):
        if core_z is not None and abs(core_z[i] - core_z[j]) > max_gap_mm:
            continue
        if occluding[i, j] < min_fraction * border[i, j]:
            group[group == group[j]] = group[i]
    _, compact = np.unique(group[1:], return_inverse=True)
    return np.concatenate([[0], compact + 1]).astype(np.int32)[parts]
