"""Median of the valid depth inside the box (seed 003, method 1)."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from fieldsize.protocols import PluginConfig
from fieldsize.types import DepthSamples, Detections, Flag, Frame
from fieldsize_builtin._common import box_center_pixel, inner_slices, valid_fraction


class BBoxMedian:
    """The median depth of every valid pixel in the box (or its central part); fast, pulled back by background."""

    class Config(PluginConfig):
        inner_fraction: float = Field(
            1.0,
            gt=0.0,
            le=1.0,
            description="Use only the central part of the box: this fraction of its width and height "
            "(1 = the whole box).",
        )

    def __init__(self, config: Config) -> None:
        self.config = config

    def sample(self, frame: Frame, detections: Detections) -> DepthSamples:
        n = len(detections)
        if n == 0:
            return DepthSamples.empty()
        depth_mm = np.full(n, np.nan)
        fill = np.zeros(n)
        flags = np.zeros(n, np.int64)
        region = np.zeros((n, *frame.shape), bool)
        for i in range(n):
            box = detections.box_slices(i, frame.shape)
            fill[i] = valid_fraction(frame.depth[box])
            inner = inner_slices(box, self.config.inner_fraction)
            roi = frame.depth[inner]
            used = roi > 0
            if not used.any():
                flags[i] = Flag.NO_DEPTH
                continue
            depth_mm[i] = float(np.median(roi[used])) * frame.depth_mm_per_unit
            region[i][inner] = used
        return DepthSamples(
            depth_mm=depth_mm, valid_fraction=fill, pixel=box_center_pixel(detections), flags=flags, region=region
        )
