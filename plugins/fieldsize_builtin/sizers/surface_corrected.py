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
from fieldsize.types import DepthSamples, Detections, Frame, Measurements
from fieldsize_builtin._spheroid import centre_from_front, silhouette


class SurfaceCorrected:
    """Centre = front surface + radius; size from the silhouette's angles at the centre's distance."""

    class Config(PluginConfig):
        use_sampler_centre: bool = Field(
            True, description="Use the centre a sampler fitted (center_mm) when it gives one."
        )

    def __init__(self, config: Config) -> None:
        self.config = config

    def size(self, frame: Frame, detections: Detections, samples: DepthSamples) -> Measurements:
        n = len(detections)
        if n == 0:
            return Measurements.empty()
        sil = silhouette(frame.intrinsics, detections.xyxy)
        distance = centre_from_front(samples.depth_mm, sil)
        if self.config.use_sampler_centre and samples.center_mm is not None:
            fitted = np.linalg.norm(samples.center_mm, axis=1)
            distance = np.where(np.isfinite(fitted), fitted, distance)
        semi_w, semi_h = sil.semi_axes(distance)
        return Measurements(
            center_mm=sil.direction * distance[:, None],
            height_mm=2 * semi_h,
            width_mm=2 * semi_w,
        )
