"""Median depth of the fruit-coloured pixels in the box (seed 003, method 2).

A box also holds leaves, stems and background at other depths; method 1 (`bbox-median`) takes their
depth too. Method 2 keeps the box's pixels whose HSV colour is in a wide ripe-fruit range (the paper's
"colour-threshold processing step") and takes the median of their valid depth. A segmenting detector's
mask can stand in for the colour test. Methods 3 and 5 (`color-kmeans-median`, `dbscan-median`) reuse
the filter defined here.
"""

from __future__ import annotations

import cv2
import numpy as np
from pydantic import Field

from fieldsize.errors import ConfigError
from fieldsize.protocols import PluginConfig
from fieldsize.types import Detections, Frame
from fieldsize_builtin._common import BoxSampler
from fieldsize_builtin._color_ranges import ColorRange


class ColorFilterConfig(PluginConfig):
    """Options of method 2's colour filter, shared by the samplers that use it."""

    ranges: list[ColorRange] = Field(
        default_factory=lambda: [ColorRange(hue_deg=(330.0, 40.0))],
        min_length=1,
        description="HSV ranges of fruit pixels; a pixel in any range is kept. Default: the colour detector's "
        "strawberry/tomato red to orange, saturation >= 0.4, value >= 0.15 (the paper uses a wide range).",
    )
    use_detector_mask: bool = Field(
        False,
        description="Keep the pixels of the detector's mask instead of testing colour (detectors that segment, "
        "e.g. `color`); an error when the detector gives no masks.",
    )


class FruitPixels:
    """Method 2's filter: which pixels of a box are fruit, by colour or by the detector's mask."""

    def __init__(self, config: ColorFilterConfig) -> None:
        self._bounds = [b for r in config.ranges for b in r.bounds()]
        self._use_mask = config.use_detector_mask

    def __call__(self, frame: Frame, detections: Detections, i: int, box: tuple[slice, slice]) -> np.ndarray:
        """Boolean mask of the box's fruit pixels (the box's shape)."""
        if self._use_mask:
            if detections.mask is None:
                raise ConfigError(
                    "sampler.options.use_detector_mask: the detector gives no masks; use a segmenting "
                    "detector or set it to false to filter by colour"
                )
            return detections.mask[i][box]
        hsv = cv2.cvtColor(np.ascontiguousarray(frame.color[box]), cv2.COLOR_RGB2HSV_FULL)
        mask = cv2.inRange(hsv, *self._bounds[0])
        for low, high in self._bounds[1:]:
            mask |= cv2.inRange(hsv, low, high)
        return mask > 0


class ColorMedian(BoxSampler):
    """The median valid depth of the box's fruit-coloured pixels (or the detector's mask)."""

    class Config(ColorFilterConfig):
        pass

    def __init__(self, config: Config) -> None:
        self.config = config
        self._fruit = FruitPixels(config)

    def _depth_pixels(self, roi: np.ndarray, kept: np.ndarray) -> np.ndarray:
        """The kept pixels whose depth makes the median; method 3 clusters them first."""
        return kept

    def _sample_box(
        self, frame: Frame, detections: Detections, i: int, box: tuple[slice, slice]
    ) -> tuple[float, np.ndarray | None, tuple[slice, slice]]:
        roi = frame.depth[box]
        used = self._depth_pixels(roi, self._fruit(frame, detections, i, box) & (roi > 0))
        if not used.any():
            return np.nan, None, box
        return float(np.median(roi[used])) * frame.depth_mm_per_unit, used, box
