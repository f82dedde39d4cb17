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

    `objects` are the scene's objects in this camera's frame, indexed like the scene's list; `rois` holds
    the pixel block cast for every object that won at least one pixel.
    """

    intrinsics: CameraIntrinsics
    rays: Rays
    z: np.ndarray
    ids: np.ndarray
    objects: list[SceneObject]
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


def render(objects: Sequence[SceneObject], pose: Pose, intr: CameraIntrinsics, rays: Rays) -> View:
    r, t = pose.world_to_camera()
    in_camera = [o.in_camera(r, t) for o in objects]
    z = np.full((intr.height, intr.width), np.inf)
    ids = np.full((intr.height, intr.width), -1, np.int32)
    rois: dict[int, Roi] = {}
    for i, obj in enumerate(in_camera):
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
