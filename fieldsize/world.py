"""The world stage: each fruit's centre in the world frame of the calibration's mount (origin on the
ground below the camera, Y up, Z forward), added to the measurements so that every sink sees it."""

from __future__ import annotations

from dataclasses import replace
from typing import Protocol

import numpy as np

from fieldsize.types import Measurements


class Mount(Protocol):
    """Camera-to-world transform (fieldsize.calibrate.calibration_file.MountTransform)."""

    def apply(self, points_mm: np.ndarray) -> np.ndarray: ...


class WorldFrame:
    def __init__(self, mount: Mount) -> None:
        self.mount = mount

    def apply(self, measurements: Measurements) -> Measurements:
        world = self.mount.apply(measurements.center_mm) if len(measurements) else np.zeros((0, 3))
        return replace(measurements, world_mm=world)
