"""Median of the valid depth inside the box (seed 003, method 1)."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from fieldsize.protocols import PluginConfig
from fieldsize.types import Detections, Frame
from fieldsize_builtin._common import BoxSampler, inner_slices


class BBoxMedian(BoxSampler):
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

    def _sample_box(
        self, frame: Frame, detections: Detections, i: int, box: tuple[slice, slice]
    ) -> tuple[float, np.ndarray | None, tuple[slice, slice]]:
        inner = inner_slices(box, self.config.inner_fraction)
        roi = frame.depth[inner]
        used = roi > 0
        if not used.any():
            return np.nan, None, inner
        return float(np.median(roi[used])) * frame.depth_mm_per_unit, used, inner
