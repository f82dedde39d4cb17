"""k-means foreground cluster of the box's depth, then a depth-gradient planar filter (seed 000, eqs. 1-6).

The box's valid depth values are clustered (k = 5); the cluster with the smallest mean is the fruit's
front. The front-glass offset (4.2 mm for the D435) is added (eq. 2). The gradient magnitude of the
box's depth, G = sqrt(gx^2 + gy^2) (eqs. 3-5), is thresholded over that cluster at T = mu(G) + A sigma(G)
(eq. 6) and the depth is the mean of the pixels with G < T (eq. 1 again).
"""

from __future__ import annotations

import cv2
import numpy as np
from pydantic import Field

from fieldsize.protocols import PluginConfig
from fieldsize.types import Detections, Frame
from fieldsize_builtin._common import BoxSampler, kmeans_1d


class KMeansPlanar(BoxSampler):
    """Mean depth of the planar part of the nearest depth cluster in the box, plus the front-glass offset."""

    class Config(PluginConfig):
        k: int = Field(5, ge=1, le=16, description="Number of k-means clusters of the box's depth (paper: 5).")
        gradient_a: float = Field(
            0.01,
            ge=0.0,
            le=10.0,
            description="A in T = mu(G) + A*sigma(G): smaller keeps only flatter pixels (paper: 0.01).",
        )
        front_glass_offset_mm: float = Field(
            4.2,
            ge=-50.0,
            le=50.0,
            description="Added to every depth: the camera's depth origin to front glass distance (D435: 4.2 mm).",
        )
        min_pixels: int = Field(
            10,
            ge=1,
            le=100_000,
            description="Fewest valid pixels a box needs for a depth; a nearest cluster smaller than this is "
            "treated as noise and the next cluster is used.",
        )
        min_valid_fraction: float = Field(
            0.3,
            ge=0.0,
            le=1.0,
            description="Flag low_depth_fill when less than this fraction of the box has depth.",
        )
        max_iter: int = Field(30, ge=1, le=1000, description="Most k-means iterations per attempt.")
        attempts: int = Field(
            1,
            ge=1,
            le=20,
            description="k-means starts (the first a bisecting split, then seeded k-means++); the best is kept.",
        )
        seed: int = Field(0, ge=0, le=2**32 - 1, description="Seed of the k-means++ starts, for reproducibility.")

    def __init__(self, config: Config) -> None:
        self.config = config

    def _sample_roi(self, roi: np.ndarray, mm_per_unit: float) -> tuple[float, np.ndarray | None]:
        """Depth in mm (without offset) and the kept pixels of one box's raw depth, or (NaN, None)."""
        cfg = self.config
        valid = roi > 0
        if np.count_nonzero(valid) < cfg.min_pixels:
            return np.nan, None
        clusters = kmeans_1d(roi[valid], cfg.k, max_iter=cfg.max_iter, attempts=cfg.attempts, seed=cfg.seed)
        assert clusters is not None
        nearest = int(np.argmax(clusters.counts >= cfg.min_pixels))
        cluster = valid & clusters.members(roi, nearest)

        d = roi.astype(np.float32) * np.float32(mm_per_unit)
        # ksize=1 with scale 0.5 is the central difference of np.gradient, several times faster.
        gx = cv2.Sobel(d, cv2.CV_32F, 1, 0, ksize=1, scale=0.5, borderType=cv2.BORDER_REPLICATE)
        gy = cv2.Sobel(d, cv2.CV_32F, 0, 1, ksize=1, scale=0.5, borderType=cv2.BORDER_REPLICATE)
        g = cv2.magnitude(gx, gy)
        mean, std = cv2.meanStdDev(g, mask=cluster.view(np.uint8))
        kept = cluster & (g < mean[0, 0] + cfg.gradient_a * std[0, 0])
        if not kept.any():  # every pixel has the same gradient: all are equally planar
            kept = cluster
        return cv2.mean(d, mask=kept.view(np.uint8))[0], kept

    def _sample_box(
        self, frame: Frame, detections: Detections, i: int, box: tuple[slice, slice]
    ) -> tuple[float, np.ndarray | None, tuple[slice, slice]]:
        depth, kept = self._sample_roi(frame.depth[box], frame.depth_mm_per_unit)
        return depth + self.config.front_glass_offset_mm, kept, box
