"""Geometry of a fruit modelled as a spheroid with a vertical axis, seen by a pinhole camera.

Two facts the seed methods leave out, and which this module gets right:

* A depth camera sees the fruit's front surface, about one horizontal radius nearer than its centre,
  so a size computed at the sampled depth is short by about r / Z, and so is the reported Z.
* The silhouette of a round object off the optical axis is wider in pixels than w * f / Z (the
  perspective of the tangent cone), so the thin-lens width w_px * Z / f grows towards the image edge.
  Measured as the angle between the rays through the silhouette's edges, the size is
  2 * D * sin(angle / 2) at the distance D to the centre, wherever the fruit is in the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fieldsize.types import CameraIntrinsics


def pixel_rays(intr: CameraIntrinsics, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unit rays (N, 3) through pixels (intrinsics coordinates; lens distortion ignored)."""
    r = np.stack([(np.asarray(u, float) - intr.cx) / intr.fx, (np.asarray(v, float) - intr.cy) / intr.fy,
                  np.ones(np.shape(u))], axis=-1)
    return r / np.linalg.norm(r, axis=-1, keepdims=True)


@dataclass(frozen=True)
class Silhouette:
    """Angular extent of each box: the ray to its centre and the half-angles it spans across and down."""

    direction: np.ndarray  # (N, 3) unit ray to the box centre
    half_angle_w: np.ndarray  # (N,) radians
    half_angle_h: np.ndarray  # (N,)

    def semi_axes(self, distance_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Horizontal and vertical semi-axes (mm) of a fruit whose centre is `distance_mm` away."""
        d = np.asarray(distance_mm, float)
        return d * np.sin(self.half_angle_w), d * np.sin(self.half_angle_h)


def silhouette(intr: CameraIntrinsics, xyxy: np.ndarray) -> Silhouette:
    """Angular extent of boxes given in pixel-edge coordinates (x2 - x1 is the width in pixels)."""
    xyxy = np.asarray(xyxy, float).reshape(-1, 4)
    # Edge coordinate e is intrinsics coordinate e - 0.5; the box's outer edges bound the silhouette.
    x1, y1, x2, y2 = (xyxy[:, i] - 0.5 for i in range(4))
    uc, vc = (x1 + x2) / 2, (y1 + y2) / 2
    left, right = pixel_rays(intr, x1, vc), pixel_rays(intr, x2, vc)
    top, bottom = pixel_rays(intr, uc, y1), pixel_rays(intr, uc, y2)
    centre = pixel_rays(intr, uc, vc)

    def half_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0)) / 2

    return Silhouette(centre, half_angle(left, right), half_angle(top, bottom))


def centre_from_front(front_z_mm: np.ndarray, sil: Silhouette) -> np.ndarray:
    """Distance to the centre of a spheroid whose front surface is at depth `front_z_mm` (along z).

    The centre lies one horizontal semi-axis behind the front point on the ray to the box centre; the
    semi-axis itself depends on the distance, so the fixed point D = z_front / dir_z + D sin(a_w) is
    solved in closed form: D = (z_front / dir_z) / (1 - sin(a_w)).
    """
    along = np.asarray(front_z_mm, float) / sil.direction[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return along / (1.0 - np.sin(sil.half_angle_w))


def lateral_frame(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors across (horizontal, nearest to the camera's x) and down, perpendicular to a ray."""
    ex = np.array([1.0, 0.0, 0.0]) - direction[0] * direction
    ex /= np.linalg.norm(ex)
    ey = np.cross(direction, ex)
    return ex, ey
