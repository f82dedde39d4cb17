"""Z-buffered ray casting of scene objects for one camera, each object only inside its projected box."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fieldsize.synth.objects import Box, SceneObject
from fieldsize.synth.rig import Pose, Rays
from fieldsize.types import CameraIntrinsics

Roi = tuple[slice, slice]


@dataclass(frozen=True, eq=False)
class View:
    """What one camera sees: z of the nearest surface (inf where nothing) and which object is there (-1).

    `objects` holds the scene's objects that may be in view, in this camera's frame, by their index in the
    scene's list; `rois` the pixel block cast for every object that won at least one pixel.
    """

    intrinsics: CameraIntrinsics
    rays: Rays
    z: np.ndarray
    ids: np.ndarray
    objects: dict[int, SceneObject]
    rois: dict[int, Roi]

    def hits(self, index: int) -> tuple[Roi, np.ndarray, np.ndarray] | None:
        """(roi, mask within roi, (N, 3) camera-frame points) of the pixels object `index` won."""
        roi = self.rois.get(index)
        if roi is None:
            return None
        mask = self.ids[roi] == index
        if not mask.any():
            return None
        x, y = self.rays.grid(*roi)
        z = self.z[roi][mask]
        xs = np.broadcast_to(x, mask.shape)[mask]
        ys = np.broadcast_to(y, mask.shape)[mask]
        return roi, mask, np.stack([xs * z, ys * z, z], axis=1)


def pixel_block(box: Box, width: int, height: int) -> Roi | None:
    """Rows and columns of the pixel centres inside a box, clipped to the image; None when empty."""
    x1, y1, x2, y2 = box
    c0, c1 = max(int(np.ceil(x1)), 0), min(int(np.floor(x2)) + 1, width)
    r0, r1 = max(int(np.ceil(y1)), 0), min(int(np.floor(y2)) + 1, height)
    if c0 >= c1 or r0 >= r1:
        return None
    return slice(r0, r1), slice(c0, c1)


def bounding_spheres(objects: Sequence[SceneObject]) -> np.ndarray:
    """(N, 4): centre and radius of a sphere around each object, for culling."""
    return np.array([[*centre, radius] for centre, radius in (o.bounding_sphere() for o in objects)])


def _in_frustum(spheres: np.ndarray, r: np.ndarray, t: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Which spheres may reach the image: not wholly behind the camera or beyond a side of the view."""
    centres = spheres[:, :3] @ r.T + t
    radius = spheres[:, 3]
    left, right = (-0.5 - intr.cx) / intr.fx, (intr.width - 0.5 - intr.cx) / intr.fx
    top, bottom = (-0.5 - intr.cy) / intr.fy, (intr.height - 0.5 - intr.cy) / intr.fy
    planes = np.array([[1.0, 0.0, -left], [-1.0, 0.0, right], [0.0, 1.0, -top], [0.0, -1.0, bottom]])
    planes /= np.linalg.norm(planes, axis=1, keepdims=True)
    inside = np.all(centres @ planes.T >= -radius[:, None], axis=1)
    return inside & (centres[:, 2] + radius > 0)


def render(objects: Sequence[SceneObject], pose: Pose, intr: CameraIntrinsics, rays: Rays,
           spheres: np.ndarray | None = None) -> View:
    """Cast every pixel's ray; `spheres` (from `bounding_spheres`) skips objects that cannot be in view."""
    r, t = pose.world_to_camera()
    candidates = range(len(objects)) if spheres is None else np.flatnonzero(_in_frustum(spheres, r, t, intr))
    in_camera = {int(i): objects[i].in_camera(r, t) for i in candidates}
    z = np.full((intr.height, intr.width), np.inf)
    ids = np.full((intr.height, intr.width), -1, np.int32)
    rois: dict[int, Roi] = {}
    for i, obj in in_camera.items():
        box = obj.image_box(intr)
        roi = None if box is None else pixel_block(box, intr.width, intr.height)
        if roi is None:
            continue
        zi = obj.intersect(*rays.grid(*roi))
        zr = z[roi]
        nearer = zi < zr  # NaN (a miss) compares False
        if nearer.any():
            zr[nearer] = zi[nearer]
            ids[roi][nearer] = i
            rois[i] = roi
    return View(intr, rays, z, ids, in_camera, rois)
