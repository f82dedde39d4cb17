"""Size from the 3D box of the sampler's points (seed 003, methods 6 and 7).

Every pixel of the sampler's region (the DBSCAN cluster of `dbscan-median` gives methods 6 and 7, with
and without its colour filter) is deprojected at its own depth; the camera-frame axis-aligned box of
those points gives the width (x extent) and height (y extent), and its centre the fruit's position.
A single view sees only the front of a fruit, so the box spans the full width and height but only
about half the depth (the paper's Table 1: M_z 17.6-20.8 mm against 42.6 mm for the 2D-box methods);
the box's z centre therefore sits about a quarter of the diameter in front of the fruit's centre, and
`center_z` offers the sampled depth or the front plus the radius instead.

The paper's box is the plain extent (`percentile: 0`), between pixel centres, so about a pixel short of
the silhouette. Trimming makes it robust to stray points but shrinks it: on a disc's evenly spread
points, trimming 1% at each end loses about 6.5% of the diameter. Pair it with a clustered region
(`dbscan-median`): a colour-only region keeps stray red pixels at other depths, which blow the box up.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from fieldsize.geometry import deproject
from fieldsize.protocols import PluginConfig
from fieldsize.types import DepthSamples, Detections, Flag, Frame, Measurements
from fieldsize_builtin._common import thin_lens_measurements


class PointsBox:
    """Width and height from the x and y extent of the region's 3D points; centre from their 3D box."""

    class Config(PluginConfig):
        percentile: float = Field(
            0.0,
            ge=0.0,
            lt=50.0,
            description="Take the extent between this percentile and 100 minus it on each axis (0 = the "
            "paper's plain box; 1 resists a few stray points but shrinks a round fruit by about 6%).",
        )
        center_z: Literal["box", "sampled", "front-plus-radius"] = Field(
            "box",
            description="Centre depth: the middle of the points' z extent (the paper's 3D box, about a quarter "
            "of the diameter in front of the fruit's centre), the sampler's depth, or the nearest point plus "
            "half the mean of width and height (a sphere's centre).",
        )
        min_points: int = Field(
            10,
            ge=2,
            le=100_000,
            description="Fewest region points a box needs; with fewer the detector's box and the sampled depth "
            "size the fruit (thin lens) and the row is flagged size_fallback.",
        )

    def __init__(self, config: Config) -> None:
        self.config = config

    def _points_box(
        self, frame: Frame, points_px: np.ndarray, sampled_mm: float
    ) -> tuple[np.ndarray, float, float] | None:
        """(centre, width, height) in mm of one region's pixels with depth, or None with too few."""
        rows, cols = np.nonzero(points_px)
        if rows.size < self.config.min_points:
            return None
        uv = np.stack([cols, rows], axis=1).astype(np.float64)
        points = deproject(frame.intrinsics, uv, frame.depth[rows, cols] * frame.depth_mm_per_unit)
        p = self.config.percentile
        low, high = np.percentile(points, [p, 100.0 - p], axis=0)
        width, height = high[:2] - low[:2]
        center = (low + high) / 2
        if self.config.center_z == "sampled":
            center[2] = sampled_mm
        elif self.config.center_z == "front-plus-radius":
            center[2] = low[2] + (width + height) / 4
        return center, float(width), float(height)

    def size(self, frame: Frame, detections: Detections, samples: DepthSamples) -> Measurements:
        n = len(detections)
        if n == 0:
            return Measurements.empty()
        fallback = thin_lens_measurements(frame, samples.depth_mm, samples.pixel, detections.wh)
        center, height, width = fallback.center_mm.copy(), fallback.height_mm.copy(), fallback.width_mm.copy()
        flags = np.zeros(n, np.int64)
        has_depth = frame.depth > 0
        for i in range(n):
            fit = None
            if samples.region is not None:
                fit = self._points_box(frame, samples.region[i] & has_depth, samples.depth_mm[i])
            if fit is not None:
                center[i], width[i], height[i] = fit
            elif np.isfinite(samples.depth_mm[i]):
                flags[i] = Flag.SIZE_FALLBACK
        return Measurements(center_mm=center, height_mm=height, width_mm=width, flags=flags)
