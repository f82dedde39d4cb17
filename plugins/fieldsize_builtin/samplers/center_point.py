"""Depth at the box centre pixel (seeds 004 and 001): the simplest sampler, and the papers' baseline."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from fieldsize.protocols import PluginConfig
from fieldsize.types import DepthSamples, Detections, Flag, Frame
from fieldsize_builtin._common import box_center_pixel, center_index, valid_fraction


class CenterPoint:
    """The depth of the one pixel at the box centre; optionally the nearest valid pixel around it."""

    class Config(PluginConfig):
        fallback_radius_px: int = Field(
            0,
            ge=0,
            le=20,
            description="When the centre pixel has no depth, use the nearest valid pixel within this many pixels "
            "(0 = the papers' single pixel, no fallback).",
        )

    def __init__(self, config: Config) -> None:
        self.config = config
        r = config.fallback_radius_px
        dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
        dist = np.hypot(dy, dx).ravel()
        inside = dist <= r
        order = np.argsort(dist[inside], kind="stable")
        self._offsets = np.stack([dy.ravel()[inside][order], dx.ravel()[inside][order]], axis=1)

    def _depth_at(self, depth: np.ndarray, row: int, col: int) -> int:
        h, w = depth.shape
        for dy, dx in self._offsets:
            r, c = row + dy, col + dx
            if 0 <= r < h and 0 <= c < w and depth[r, c]:
                return int(depth[r, c])
        return 0

    def sample(self, frame: Frame, detections: Detections) -> DepthSamples:
        n = len(detections)
        if n == 0:
            return DepthSamples.empty()
        pixel = box_center_pixel(detections)
        rows, cols = center_index(pixel, frame.shape)
        raw = frame.depth[rows, cols].astype(np.int64)
        if self.config.fallback_radius_px:
            raw = np.array([v or self._depth_at(frame.depth, r, c) for v, r, c in zip(raw, rows, cols)])
        depth_mm = np.where(raw > 0, raw * frame.depth_mm_per_unit, np.nan)
        fill = np.array([valid_fraction(frame.depth[detections.box_slices(i, frame.shape)]) for i in range(n)])
        flags = np.where(raw > 0, 0, int(Flag.NO_DEPTH)).astype(np.int64)
        return DepthSamples(depth_mm=depth_mm, valid_fraction=fill, pixel=pixel, flags=flags)
