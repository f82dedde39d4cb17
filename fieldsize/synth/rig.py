"""The simulated D435: colour and depth cameras, the extrinsic between them, camera poses and pixel rays.

Lengths in millimetres except the extrinsic's translation, which is in metres as librealsense stores it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from fieldsize.types import CameraIntrinsics, Extrinsics

# Values of a typical D435 at 640x480 (depth = the left IR imager, rectified, so fx == fy).
_COLOR_640 = dict(fx=614.9, fy=615.2, cx=321.3, cy=238.4)
_DEPTH_640 = dict(fx=385.4, fy=385.4, cx=319.6, cy=241.1)
# The depth origin (left imager) sits about 15 mm along +x of the colour camera's frame; the rotation
# is the fraction of a degree an assembled module shows.
_DEPTH_TO_COLOR_ROTVEC = (0.0011, -0.0024, 0.0007)
_DEPTH_TO_COLOR_T_M = (0.0150, 0.0001, -0.0002)


@dataclass(frozen=True)
class Rig:
    color: CameraIntrinsics
    depth: CameraIntrinsics
    depth_to_color: Extrinsics  # p_color = R p_depth + t, t in metres

    def to_dict(self) -> dict[str, Any]:
        return {
            "color_intrinsics": self.color.to_dict(),
            "depth_intrinsics": self.depth.to_dict(),
            "depth_to_color": self.depth_to_color.to_dict(),
        }


def d435_rig(width: int = 640, height: int = 480) -> Rig:
    """Both cameras at width x height; focal lengths scale with the width, principal points with each axis."""
    sx, sy = width / 640.0, height / 480.0

    def scaled(p: dict[str, float]) -> CameraIntrinsics:
        return CameraIntrinsics(width, height, p["fx"] * sx, p["fy"] * sx, p["cx"] * sx, p["cy"] * sy)

    rotation, _ = cv2.Rodrigues(np.array(_DEPTH_TO_COLOR_ROTVEC, dtype=np.float64))
    return Rig(scaled(_COLOR_640), scaled(_DEPTH_640), Extrinsics(rotation, np.array(_DEPTH_TO_COLOR_T_M)))


@dataclass(frozen=True, eq=False)
class Pose:
    """A camera in the world: p_world = rotation @ p_camera + position_mm."""

    rotation: np.ndarray
    position_mm: np.ndarray

    @classmethod
    def identity(cls) -> Pose:
        return cls(np.eye(3), np.zeros(3))

    def world_to_camera(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) with p_camera = R @ p_world + t."""
        r = self.rotation.T
        return r, -r @ self.position_mm

    def compose(self, child_to_self: Extrinsics) -> Pose:
        """The pose of a camera given as a transform into this one (metres, librealsense style)."""
        return Pose(
            self.rotation @ child_to_self.rotation,
            self.rotation @ (child_to_self.translation * 1000.0) + self.position_mm,
        )

    def same_as(self, other: Pose) -> bool:
        same_rotation = np.array_equal(self.rotation, other.rotation)
        return bool(same_rotation and np.array_equal(self.position_mm, other.position_mm))

    def to_dict(self) -> dict[str, Any]:
        return {"rotation": self.rotation.reshape(-1).tolist(), "position_mm": self.position_mm.tolist()}


@dataclass(frozen=True, eq=False)
class Rays:
    """Normalised image coordinates of every pixel centre: the ray through (u, v) is (x[u], y[v], 1)."""

    x: np.ndarray  # (W,)
    y: np.ndarray  # (H,)

    @classmethod
    def of(cls, intr: CameraIntrinsics) -> Rays:
        return cls((np.arange(intr.width) - intr.cx) / intr.fx, (np.arange(intr.height) - intr.cy) / intr.fy)

    def grid(self, rows: slice, cols: slice) -> tuple[np.ndarray, np.ndarray]:
        """(X, Y) broadcastable to the (rows, cols) block."""
        return self.x[cols][None, :], self.y[rows][:, None]


def rays_beyond(intr: CameraIntrinsics, rows: range, cols: range) -> tuple[np.ndarray, np.ndarray]:
    """Like `Rays.grid` for pixel centres that may lie outside the image (a fruit cut by the border)."""
    x = (np.asarray(cols, dtype=np.float64) - intr.cx) / intr.fx
    y = (np.asarray(rows, dtype=np.float64) - intr.cy) / intr.fy
    return x[None, :], y[:, None]
