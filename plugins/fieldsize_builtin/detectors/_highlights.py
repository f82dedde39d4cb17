"""Blown-out highlights inside a fruit: pixels the sensor clipped carry no colour, so a colour rule cannot
call them fruit or not. A clipped region mostly bordered by fruit colour is the fruit's own highlight (a
flash at night, the sun's reflection) and joins the fruit's mask; one that is not stays out (white sky,
a plate, a glare on a leaf). Without this a highlight at the fruit's rim leaves an open ring that no
hole filling closes, and the fruit is lost or measured as a crescent.
"""

from __future__ import annotations

import cv2
import numpy as np

CLIPPED_LEVEL = 250  # 8-bit: a channel at or above it was (nearly) saturated by the sensor
FRUIT_BORDER_SHARE = 0.5  # least share of a clipped region's border that must be fruit colour
_RING = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))


def clipped(rgb: np.ndarray, level: int = CLIPPED_LEVEL) -> np.ndarray:
    """uint8 mask (255) of the pixels whose brightest channel is clipped."""
    brightest = cv2.max(cv2.max(rgb[..., 0], rgb[..., 1]), rgb[..., 2])
    return cv2.threshold(brightest, level - 1, 255, cv2.THRESH_BINARY)[1]


def fill_clipped_highlights(mask: np.ndarray, rgb: np.ndarray, level: int = CLIPPED_LEVEL,
                            share: float = FRUIT_BORDER_SHARE) -> np.ndarray:
    """`mask` (uint8, 0/255) with the clipped regions of `rgb` whose border is at least `share` fruit colour
    (in `mask`) added to it."""
    candidates = cv2.subtract(clipped(rgb, level), mask)
    if not cv2.countNonZero(candidates) or not cv2.countNonZero(mask):
        return mask
    n, labels = cv2.connectedComponents(candidates, connectivity=8, ltype=cv2.CV_32S)
    # Each pixel just outside a region takes that region's label (the largest label nearby where two meet).
    grown = cv2.dilate(labels.astype(np.float32), _RING)
    ring = (grown > 0) & (labels == 0)
    ring_labels = grown[ring].astype(np.intp)
    border = np.bincount(ring_labels, minlength=n)
    fruit_border = np.bincount(ring_labels[mask[ring] > 0], minlength=n)
    highlight = (border > 0) & (fruit_border >= share * border)
    highlight[0] = False
    if not highlight.any():
        return mask
    return cv2.bitwise_or(mask, highlight[labels].view(np.uint8) * np.uint8(255))
