"""Range from an expected fruit size, for RGB-only cameras: Z = f * S / s_px (seed 001's "monocular geometric").

Kong et al. (seed 001, section 4.2 and Table 5) compare their monocular network with this classic ranging:
the detector's box gives the fruit's size in pixels, an average fruit size S is assumed, and the pinhole
relation gives the distance. Its error grows with how far the real fruit is from the average: a fruit
k times smaller than S is placed k times too far (the paper's 1.28 cm MAE at 30-60 cm against 0.56 cm
for the network). The depth image is never read, so the sampler works with all-zero depth.

The distance is that of the fruit's centre (the silhouette's apparent size ranges the whole sphere, not
its front surface), so `center_mm` and `radius_mm` (S / 2) are set too. Sizes measured at this depth are
circular: a thin-lens sizer returns S (exactly S on the axis used) whatever the fruit's real size. Use the
sampler for positioning, not for sizing.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from fieldsize.geometry import deproject
from fieldsize.protocols import PluginConfig
from fieldsize.types import DepthSamples, Detections, Flag, Frame
from fieldsize_builtin._common import box_center_pixel


class KnownSize:
    """Depth from the box's pixel size and an expected fruit diameter; ignores the depth image."""

    needs_depth = False  # RGB-only input is enough

    class Config(PluginConfig):
        expected_size_mm: float = Field(
            70.0,
            gt=0.0,
            le=2000.0,
            description="The fruit's expected diameter in mm (e.g. citrus 70); every fruit is assumed this size.",
        )
        axis: Literal["width", "height", "max", "mean", "diagonal"] = Field(
            "max",
            description="Which box size ranges the fruit: width (Z = fx*S/w), height (Z = fy*S/h), max (the "
            "larger angular size, w/fx or h/fy: robust to a fruit cut by a leaf or the border), mean (of the "
            "two angular sizes), or diagonal (Z = sqrt(2)*S / hypot(w/fx, h/fy): the box corners' Euclidean "
            "distance, one reading of seed 001).",
        )

    def __init__(self, config: Config) -> None:
        self.config = config

    def _angular_size(self, frame: Frame, detections: Detections) -> np.ndarray:
        """Each box's size in the chosen axis as a tangent (pixels / focal length); a fruit of S mm spans S/Z."""
        w = detections.wh[:, 0] / frame.intrinsics.fx
        h = detections.wh[:, 1] / frame.intrinsics.fy
        axis = self.config.axis
        if axis == "width":
            return w
        if axis == "height":
            return h
        if axis == "max":
            return np.maximum(w, h)
        if axis == "mean":
            return (w + h) / 2.0
        return np.hypot(w, h) / np.sqrt(2.0)

    def sample(self, frame: Frame, detections: Detections) -> DepthSamples:
        n = len(detections)
        if n == 0:
            return DepthSamples.empty()
        size = self.config.expected_size_mm
        angular = self._angular_size(frame, detections)
        ok = angular > 0
        depth_mm = np.full(n, np.nan)
        depth_mm[ok] = size / angular[ok]
        pixel = box_center_pixel(detections)
        return DepthSamples(
            depth_mm=depth_mm,
            valid_fraction=ok.astype(np.float64),
            pixel=pixel,
            flags=np.where(ok, 0, int(Flag.NO_DEPTH)).astype(np.int64),
            center_mm=deproject(frame.intrinsics, pixel, depth_mm),
            radius_mm=np.where(ok, size / 2.0, np.nan),
        )
