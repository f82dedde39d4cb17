"""Size from the fruit's outline in the depth image (seed 000, 'Fruit Position and Size Estimation').

k-means (k = 2) of the box's depth separates fruit from background; the nearer cluster is a binary
mask whose largest contour (cv2.findContours, Suzuki-Abe) gives the fruit's pixel width and height
through its bounding rectangle; the thin-lens relation at the sampled depth turns them into mm.
"""

from __future__ import annotations

import cv2
import numpy as np
from pydantic import Field

from fieldsize.protocols import PluginConfig
from fieldsize.types import DepthSamples, Detections, Flag, Frame, Measurements
from fieldsize_builtin._common import kmeans_1d, thin_lens_measurements


class DepthContour:
    """Pixel size from the bounding rectangle of the nearest depth cluster's largest contour, else the box."""

    class Config(PluginConfig):
        k: int = Field(
            2, ge=2, le=8, description="k-means clusters of the box's depth; the nearest is the fruit (paper: 2)."
        )
        min_pixels: int = Field(
            20,
            ge=1,
            le=100_000,
            description="Fewest pixels (contour area) the fruit outline needs; otherwise the box is used "
            "and the row is flagged size_fallback.",
        )
        max_iter: int = Field(30, ge=1, le=1000, description="Most k-means iterations.")

    def __init__(self, config: Config) -> None:
        self.config = config

    def _outline_size(self, roi: np.ndarray) -> tuple[int, int] | None:
        """(w_px, h_px) of the nearer depth cluster's largest contour in one box, or None."""
        valid = roi > 0
        if np.count_nonzero(valid) < self.config.min_pixels:
            return None
        clusters = kmeans_1d(roi[valid], self.config.k, max_iter=self.config.max_iter)
        assert clusters is not None
        near = (valid & clusters.members(roi, 0)).astype(np.uint8)
        contours, _ = cv2.findContours(near, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        if not contours:
            return None
        largest = max(contours, key=cv2.contourArea)
        if cv2.contourArea(largest) < self.config.min_pixels:
            return None
        _, _, w, h = cv2.boundingRect(largest)
        return w, h

    def size(self, frame: Frame, detections: Detections, samples: DepthSamples) -> Measurements:
        n = len(detections)
        if n == 0:
            return Measurements.empty()
        size_px = detections.wh.copy()
        flags = np.zeros(n, np.int64)
        for i in range(n):
            if not np.isfinite(samples.depth_mm[i]):
                continue  # sizes come out NaN; the sampler has flagged the row
            outline = self._outline_size(frame.depth[detections.box_slices(i, frame.shape)])
            if outline is None:
                flags[i] = Flag.SIZE_FALLBACK
            else:
                size_px[i] = outline
        return thin_lens_measurements(frame, samples.depth_mm, samples.pixel, size_px, flags)
