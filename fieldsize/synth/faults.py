"""Cameras made wrong on purpose: the recording states calibration that differs from what rendered it.

Rendering always uses the true rig; `focal_scale` and `extrinsic_error_mm` change only the intrinsics and
the depth-to-colour extrinsic WRITTEN to the recording, while `depth_scale` multiplies every depth value the
camera reports (after the depth model: a depth unit / baseline error). The checks must catch each one.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from fieldsize.errors import ConfigError
from fieldsize.synth.rig import Rig
from fieldsize.types import Extrinsics


@dataclass(frozen=True)
class CameraFaults:
    focal_scale: float = 1.0  # written colour fx, fy = true * this
    depth_scale: float = 1.0  # reported depth = depth model's output * this
    extrinsic_error_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)  # added to the written depth-to-colour t

    def __post_init__(self) -> None:
        if not (0.5 <= self.focal_scale <= 2.0 and 0.5 <= self.depth_scale <= 2.0):
            raise ConfigError(f"faults: focal and depth scales must be within 0.5..2, got "
                              f"{self.focal_scale}, {self.depth_scale}")
        if len(self.extrinsic_error_mm) != 3:
            raise ConfigError(f"faults: the registration error needs x, y, z in mm, got {self.extrinsic_error_mm}")
        object.__setattr__(self, "focal_scale", float(self.focal_scale))
        object.__setattr__(self, "depth_scale", float(self.depth_scale))
        object.__setattr__(self, "extrinsic_error_mm", tuple(float(v) for v in self.extrinsic_error_mm))

    def written_rig(self, rig: Rig) -> Rig:
        """The calibration the faulty camera reports: what goes into the recording."""
        color = dataclasses.replace(rig.color, fx=rig.color.fx * self.focal_scale, fy=rig.color.fy * self.focal_scale)
        extrinsic = Extrinsics(rig.depth_to_color.rotation,
                               rig.depth_to_color.translation + np.array(self.extrinsic_error_mm) / 1000.0)
        return Rig(color, rig.depth, extrinsic)

    def to_dict(self) -> dict[str, Any]:
        return {"focal_scale": self.focal_scale, "depth_scale": self.depth_scale,
                "extrinsic_error_mm": list(self.extrinsic_error_mm)}
