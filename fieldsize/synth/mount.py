"""A camera mounted above flat ground: its height, pitch and roll, and the camera-to-world transform.

The mount's world frame (right-handed, mm): origin on the ground directly below the colour camera's optical
centre, Z up, Y forward (the optical axis projected on the ground), X = Y x Z (the camera's right projected
on the ground). pitch_deg > 0 raises the optical axis above the horizon (a camera looking down has
pitch < 0); roll_deg is a right-handed turn about the optical axis, > 0 lowers the camera's right side.
camera_to_world = [[R, (0, 0, height)], [0, 0, 0, 1]] with R = Rx(pitch) @ Ry(roll) @ C0, C0 taking camera
axes (x right, y down, z forward) to world (X, -Z, Y). The ground normal seen from the camera is
up_camera = R.T @ (0, 0, 1) = (-sin(roll) cos(pitch), -cos(roll) cos(pitch), sin(pitch)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fieldsize.errors import ConfigError

# Camera axes in the mount's world: x right -> X, y down -> -Z, z forward -> Y.
_CAMERA_TO_LEVEL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
# The mount's world (Z up) in the renderer's world (x right, y down, z forward): X -> x, Y -> z, Z -> -y.
MOUNT_TO_SCENE = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
WORLD_FRAME = ("mm, right-handed: origin on the ground below the colour camera, Z up, Y forward (the optical axis "
               "projected on the ground), X right; pitch > 0 looks up, roll > 0 lowers the camera's right side")


@dataclass(frozen=True)
class MountPose:
    height_mm: float = 800.0
    pitch_deg: float = -15.0
    roll_deg: float = 0.0

    def __post_init__(self) -> None:
        if not self.height_mm > 0:
            raise ConfigError(f"mount: height must be above the ground, got {self.height_mm} mm")
        if not (abs(self.pitch_deg) < 80 and abs(self.roll_deg) < 80):
            raise ConfigError(f"mount: pitch and roll must be within +-80 deg, got {self.pitch_deg}, {self.roll_deg}")
        for name in ("height_mm", "pitch_deg", "roll_deg"):
            object.__setattr__(self, name, float(getattr(self, name)))

    def rotation(self) -> np.ndarray:
        """Camera-to-world rotation in the mount's world frame."""
        p, r = math.radians(self.pitch_deg), math.radians(self.roll_deg)
        pitch = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(p), -math.sin(p)], [0.0, math.sin(p), math.cos(p)]])
        roll = np.array([[math.cos(r), 0.0, math.sin(r)], [0.0, 1.0, 0.0], [-math.sin(r), 0.0, math.cos(r)]])
        return pitch @ roll @ _CAMERA_TO_LEVEL

    def camera_to_world(self) -> np.ndarray:
        """4x4, mm: p_world = T @ (p_camera, 1)."""
        transform = np.eye(4)
        transform[:3, :3] = self.rotation()
        transform[:3, 3] = (0.0, 0.0, self.height_mm)
        return transform

    def scene_rotation(self) -> np.ndarray:
        """Camera-to-world rotation in the renderer's world (y down); the identity for a level camera."""
        return MOUNT_TO_SCENE @ self.rotation()

    def to_dict(self) -> dict[str, Any]:
        return {"height_mm": self.height_mm, "pitch_deg": self.pitch_deg, "roll_deg": self.roll_deg,
                "camera_to_world": self.camera_to_world().tolist(), "world": WORLD_FRAME}
