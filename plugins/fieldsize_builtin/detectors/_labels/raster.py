"""Label shapes as pixel masks: a pixel belongs to a shape when its centre lies inside it.

Coordinates are pixel edges, pixel (r, c) being the square [c, c + 1] x [r, r + 1] with its centre at
(c + 0.5, r + 0.5); a centre on a left or top edge is inside, one on a right or bottom edge outside, so
shapes sharing an edge share no pixel and a box [10, 20] covers columns 10 to 19.
"""

from __future__ import annotations

import numpy as np


def _first_centre_at_or_after(v: np.ndarray | float) -> np.ndarray:
    """Index of the first pixel whose centre is >= v."""
    return np.ceil(np.asarray(v, np.float64) - 0.5)


def polygon_mask(points: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool mask of a closed polygon (K, 2) x, y, even-odd rule, clipped to the image."""
    h, w = shape
    mask = np.zeros((h, w), bool)
    x, y = points[:, 0], points[:, 1]
    x_next, y_next = np.roll(x, -1), np.roll(y, -1)
    r0 = max(0, int(_first_centre_at_or_after(y.min())))
    r1 = min(h, int(_first_centre_at_or_after(y.max())))
    if r1 <= r0:
        return mask
    yc = np.arange(r0, r1, dtype=np.float64)[:, None] + 0.5
    # Each edge crosses the rows whose centre line lies in [its low end, its high end): a vertex shared by
    # two edges counts once, a horizontal edge never.
    crosses = (np.minimum(y, y_next) <= yc) & (yc < np.maximum(y, y_next))
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = x + (yc - y) * (x_next - x) / (y_next - y)
    xc = np.sort(np.where(crosses, xc, np.inf), axis=1)
    # Inside lies between crossings 0 and 1, 2 and 3, ...: +1 at the first column of each span, -1 after it.
    cols = np.clip(_first_centre_at_or_after(xc), 0, w).astype(np.intp)
    signs = np.where(np.arange(xc.shape[1]) % 2 == 0, 1, -1)
    steps = np.zeros((r1 - r0, w + 1), np.int32)
    np.add.at(steps, (np.arange(r1 - r0)[:, None], cols), signs)
    mask[r0:r1] = np.cumsum(steps, axis=1)[:, :w] > 0
    return mask


def box_mask(xyxy: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool mask of a box, at least its nearest pixel where it covers no pixel centre."""
    h, w = shape
    x1, y1, x2, y2 = (float(v) for v in xyxy)
    c0 = min(max(int(_first_centre_at_or_after(x1)), 0), w - 1)
    r0 = min(max(int(_first_centre_at_or_after(y1)), 0), h - 1)
    c1 = min(max(int(_first_centre_at_or_after(x2)), c0 + 1), w)
    r1 = min(max(int(_first_centre_at_or_after(y2)), r0 + 1), h)
    mask = np.zeros((h, w), bool)
    mask[r0:r1, c0:c1] = True
    return mask


def union_mask(polygons: tuple[np.ndarray, ...], shape: tuple[int, int]) -> np.ndarray:
    mask = polygon_mask(polygons[0], shape)
    for points in polygons[1:]:
        mask |= polygon_mask(points, shape)
    return mask


