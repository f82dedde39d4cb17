"""fieldsize's own sizer: sizes and centre at the fruit's centre distance, not at its front surface.

Any sampler reports the depth of the surface it saw, which for a round fruit is about a radius nearer
than the centre; thin lens at that depth makes the fruit small by about r / Z and puts its centre on
its skin (seeds 000 and 002 both do this). Here the centre's distance D is the front depth plus the
horizontal semi-axis, solved together with the semi-axis it implies (fieldsize_builtin._spheroid), or
taken from the sampler when it fitted the centre itself (`spheroid-cap`). Height and width are then
2 * D * sin(half-angle) of the box's angular extent, which also removes the off-axis perspective
growth of thin-lens sizes; the centre is D along the ray to the box centre.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from fieldsize.protocols import PluginConfig
from fieldsize.types import DepthSamples, Detections, Flag, Frame, Measurements
from fieldsize_builtin._spheroid import centre_from_front, complete_silhouettes, silhouette


class SurfaceCorrected:
    """Centre = front surface + radius; size from the silhouette's angles at the centre's distance."""

    class Config(PluginConfig):
        use_sampler_centre: bool = Field(
            True, description="Use the centre a sampler fitted (center_mm) when it gives one."
        )
        size_rejected: bool = Field(
            False,
            description="Also size fruit the detector or sampler flagged shape_rejected (merged fruit, a "
            "mask that is not one fruit); by default they keep their position but get no size.",
        )
        complete_occluded: bool = Field(
            True,
            description="Where a nearer object or the image border hides part of a masked fruit's outline, "
            "size the ellipse through its visible true edges (flagged occluded).",
        )

    def __init__(self, config: Config) -> None:
        self.config = config

    def size(self, frame: Frame, detections: Detections, samples: DepthSamples) -> Measurements:
        n = len(detections)
        if n == 0:
            return Measurements.empty()
        flags = np.zeros(n, np.int64)
        xyxy = detections.xyxy
        if self.config.complete_occluded:
            if samples.silhouette_xyxy is not None:
                xyxy = samples.silhouette_xyxy  # the sampler completed the outlines (and flagged them)
            else:
                whole = complete_silhouettes(frame, detections)
                xyxy = whole.xyxy
                flags[whole.occluded] |= Flag.OCCLUDED
                flags[whole.partial] |= Flag.PARTIAL
        sil = silhouette(frame.intrinsics, xyxy)
        distance = centre_from_front(samples.depth_mm, sil)
        if self.config.use_sampler_centre and samples.center_mm is not None:
            fitted = np.linalg.norm(samples.center_mm, axis=1)
            distance = np.where(np.isfinite(fitted), fitted, distance)
        semi_w, semi_h = sil.semi_axes(distance)
        if not self.config.size_rejected:
            rejected = ((detections.flags | samples.flags) & Flag.SHAPE_REJECTED) != 0
            semi_w = np.where(rejected, np.nan, semi_w)
            semi_h = np.where(rejected, np.nan, semi_h)
        return Measurements(
            center_mm=sil.direction * distance[:, None],
            height_mm=2 * semi_h,
            width_mm=2 * semi_w,
            flags=flags,
        )
