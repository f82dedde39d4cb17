"""Size from the detector's box and the sampled depth by the thin-lens relation (seeds 000 eq. 11, 002 eq. 2)."""

from __future__ import annotations

from fieldsize.protocols import PluginConfig
from fieldsize.types import DepthSamples, Detections, Frame, Measurements
from fieldsize_builtin._common import thin_lens_measurements


class BBoxThinLens:
    """w = z * w_px / fx and h = z * h_px / fy with the box's pixel size; centre deprojected at z."""

    class Config(PluginConfig):
        pass

    def __init__(self, config: Config) -> None:
        self.config = config

    def size(self, frame: Frame, detections: Detections, samples: DepthSamples) -> Measurements:
        if len(detections) == 0:
            return Measurements.empty()
        return thin_lens_measurements(frame, samples.depth_mm, samples.pixel, detections.wh)
