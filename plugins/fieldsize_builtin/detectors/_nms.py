"""Greedy suppression shared by the ONNX detectors' NMS and the tile merge."""

from __future__ import annotations

import numpy as np


def greedy_keep(order: np.ndarray, drops: np.ndarray, max_detections: int | None = None) -> np.ndarray:
    """`order` (candidate indices, best first) filtered greedily: each kept candidate suppresses the later
    ones its row of `drops` (a square boolean matrix over `order`) marks; at most `max_detections`."""
    suppressed = np.zeros(order.size, bool)
    keep = []
    for i in range(order.size):
        if suppressed[i]:
            continue
        keep.append(i)
        if max_detections is not None and len(keep) == max_detections:
            break
        suppressed |= drops[i]
    return order[np.asarray(keep, np.intp)]
