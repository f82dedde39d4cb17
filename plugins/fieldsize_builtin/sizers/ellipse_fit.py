"""Size from the moment ellipse of the detection's mask (seed 002 sections 2.8-2.9).

The ellipse is the one with the mask's area, centroid and second moments (`_common.moment_ellipse`,
the paper's moment-based fit, not cv2.fitEllipse on a contour). Size in pixels comes either from its
axes or from its axis-aligned bounding box; the paper found the box more accurate for mango, which are
not perfect ellipses, so `bbox` is the default. The thin-lens relation at the sampled depth turns
pixels into mm. With `axes`, height is the axis nearer to vertical (a hanging mango's length is its
major axis) and each axis is converted along its own direction, so fx != fy is handled exactly.
Without a mask, or with too few mask pixels, the box is used and the row is flagged size_fallback.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Literal

import numpy as np
from pydantic import Field

from fieldsize.protocols import PluginConfig
from fieldsize.types import DepthSamples, Detections, Flag, Frame, Measurements
from fieldsize_builtin._common import (
    MomentEllipse,
    moment_ellipse,
    thin_lens_measurements,
)


def _axis_mm(ellipse: MomentEllipse, z_mm: float, fx: float, fy: float) -> tuple[float, float]:
    """Lengths in mm of the major and minor axes at depth z, each along its own image direction."""
    c, s = math.cos(ellipse.angle_rad), math.sin(ellipse.angle_rad)
    major = z_mm * math.hypot(2 * ellipse.semi_major * c / fx, 2 * ellipse.semi_major * s / fy)
    minor = z_mm * math.hypot(2 * ellipse.semi_minor * s / fx, 2 * ellipse.semi_minor * c / fy)
    return major, minor


class EllipseFit:
    """Height and width of the mask's moment ellipse: its bounding box (default) or its axes."""

    class Config(PluginConfig):
        size_from: Literal["bbox", "axes"] = Field(
            "bbox",
            description="'bbox': width and height of the ellipse's axis-aligned bounding box (seed 002 found "
            "the box more accurate); 'axes': major and minor axes, height the one nearer to vertical.",
        )
        min_pixels: int = Field(
            20,
            ge=1,
            le=1_000_000,
            description="Fewest mask pixels the ellipse needs; otherwise the box is used and the row is "
            "flagged size_fallback.",
        )

    def __init__(self, config: Config) -> None:
        self.config = config

    def _ellipse(self, detections: Detections, i: int, shape: tuple[int, int]) -> MomentEllipse | None:
        if detections.mask is None:
            return None
        ellipse = moment_ellipse(detections.mask[i][detections.box_slices(i, shape)])
        return ellipse if ellipse is not None and ellipse.area_px >= self.config.min_pixels else None

    def size(self, frame: Frame, detections: Detections, samples: DepthSamples) -> Measurements:
        n = len(detections)
        if n == 0:
            return Measurements.empty()
        ellipses = [self._ellipse(detections, i, frame.shape) for i in range(n)]
        flags = np.array([0 if e else int(Flag.SIZE_FALLBACK) for e in ellipses], np.int64)
        box_px = detections.wh
        if self.config.size_from == "bbox":
            size_px = np.array([e.box_size if e else box_px[i] for i, e in enumerate(ellipses)], np.float64)
            return thin_lens_measurements(frame, samples.depth_mm, samples.pixel, size_px, flags)

        measured = thin_lens_measurements(frame, samples.depth_mm, samples.pixel, box_px, flags)
        height, width = measured.height_mm.copy(), measured.width_mm.copy()
        intr = frame.intrinsics
        for i, e in enumerate(ellipses):
            if e is None:
                continue
            major, minor = _axis_mm(e, float(samples.depth_mm[i]), intr.fx, intr.fy)
            hangs = abs(math.sin(e.angle_rad)) >= abs(math.cos(e.angle_rad))
            height[i], width[i] = (major, minor) if hangs else (minor, major)
        return replace(measured, height_mm=height, width_mm=width)
