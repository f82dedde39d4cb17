"""Mean depth of a small window at the box centre (seed 002 section 2.9: a 2x2 window, fruit under 0.8 m out).

The window is centred on the box centre (for an even side it straddles it). Its pixels without depth,
or with a depth outside [min_depth_mm, max_depth_mm], are left out of the mean; when none is left, the
window grows by a pixel a side at a time, up to `fallback_radius_px`. A row with no depth at all is
flagged no_depth; one whose depths all lie outside the range is flagged out_of_range and gets no depth,
so no position or size (seed 002 excluded fruit nearer than 0.8 m from sizing).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field, model_validator
from typing_extensions import Self

from fieldsize.protocols import PluginConfig
from fieldsize.types import DepthSamples, Detections, Flag, Frame
from fieldsize_builtin._common import box_center_pixel, valid_fraction


class CenterWindow:
    """Mean of the valid depths in a window_px x window_px window at the box centre, grown over holes."""

    class Config(PluginConfig):
        window_px: int = Field(
            2, ge=1, le=64, description="Side of the square window whose valid depths are averaged (paper: 2)."
        )
        min_depth_mm: float = Field(
            0.0,
            ge=0.0,
            le=100_000.0,
            description="Depths nearer than this, in mm, are not used; a fruit with no other depth is flagged "
            "out_of_range (0 = no limit; seed 002 uses 800 for a Kinect v2 imaging fruit at about 2 m).",
        )
        max_depth_mm: float | None = Field(
            None,
            gt=0.0,
            le=100_000.0,
            description="Depths farther than this, in mm, are not used, as min_depth_mm (None = no limit; a "
            "Kinect v2 is specified to 4500).",
        )
        fallback_radius_px: int = Field(
            0,
            ge=0,
            le=20,
            description="When no pixel of the window has a depth in range, grow it by one pixel a side at a "
            "time, up to this many (0 = the paper's window only).",
        )

        @model_validator(mode="after")
        def _range_ordered(self) -> Self:
            if self.max_depth_mm is not None and self.min_depth_mm >= self.max_depth_mm:
                raise ValueError(f"min_depth_mm {self.min_depth_mm} is not below max_depth_mm {self.max_depth_mm}")
            return self

    def __init__(self, config: Config) -> None:
        self.config = config

    def _window(self, center: np.ndarray, grow: int, shape: tuple[int, int]) -> tuple[slice, slice]:
        """Rows and columns of the window at an edge-coordinate centre (x, y), grown by `grow` a side."""
        n = self.config.window_px
        starts = [math.floor(c - n / 2 + 0.5) - grow for c in (center[1], center[0])]
        rows, cols = (slice(max(0, s), min(size, s + n + 2 * grow)) for s, size in zip(starts, shape))
        return rows, cols

    def sample(self, frame: Frame, detections: Detections) -> DepthSamples:
        n = len(detections)
        if n == 0:
            return DepthSamples.empty()
        low = self.config.min_depth_mm
        high = np.inf if self.config.max_depth_mm is None else self.config.max_depth_mm
        depth_mm = np.full(n, np.nan)
        fill = np.zeros(n)
        flags = np.zeros(n, np.int64)
        region = np.zeros((n, *frame.shape), bool)
        centers = detections.center
        for i in range(n):
            fill[i] = valid_fraction(frame.depth[detections.box_slices(i, frame.shape)])
            any_depth = False
            for grow in range(self.config.fallback_radius_px + 1):
                window = self._window(centers[i], grow, frame.shape)
                d = frame.depth_mm(window)
                used = (d > 0) & (d >= low) & (d <= high)
                if used.any():
                    depth_mm[i] = float(d[used].mean(dtype=np.float64))
                    region[i][window] = used
                    break
                any_depth = any_depth or bool(d.any())
            else:
                flags[i] = Flag.OUT_OF_RANGE if any_depth else Flag.NO_DEPTH
        return DepthSamples(
            depth_mm=depth_mm, valid_fraction=fill, pixel=box_center_pixel(detections), flags=flags, region=region
        )
