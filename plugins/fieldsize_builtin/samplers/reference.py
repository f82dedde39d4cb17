"""Range fruit in RGB-only photos by a reference object of known size in view (a tennis ball, a coin).

A reference of diameter D that spans d_px pixels lies at Z = f * D / d_px (on the axis; exactly, its centre
is at rho = (D / 2) / sin(a) along the ray to its silhouette's centre, a the half-angle its box spans,
which holds off the axis too, where perspective stretches the silhouette). d_px is the mean of the box's
width and height, or the mask's equivalent-circle diameter when the detector segments; for a flat disc
such as a coin, `shape: disc`, the larger of width and height or the mask's major axis, which
foreshortening does not shorten (its z = f D / d_px, exact for a disc facing the camera). Each fruit is
then ranged by the references:

- `nearest`: the fruit is at the distance of the reference nearest to it in the image (the same-distance
  assumption: fruit and reference at one distance from the camera);
- `plane`: with 3 or more references, a plane is fitted through their 3D centres (the ground, a table, a
  row face) and the fruit's distance is where its pixel's ray meets the plane; with fewer references, or
  references in a line, it falls back to `nearest`.

With `resting: true` fruit and references lie on one surface (coins on a table, balls on the ground), so
a fruit's centre stands its own radius off the surface and a reference's its radius (a ball) or nothing
(a coin): the fruit is put that much nearer (with `nearest`, the surface taken to face the camera).

The sampler returns the fruit centre's distance as `depth_mm` (as `known-size` does) and its centre as
`center_mm`, so `bbox-thin-lens` sizes it (size = d_px * Z / f), or `surface-corrected`, which takes the
centre's distance and sizes from the box's angles (no off-axis growth). With `nearest`, size_fruit /
size_ref = d_px,fruit / d_px,ref (the focal length all but cancels): the hand ratio to a reference, the
method that gave apple diameters within 3.7 mm RMSE of calipers on orchard photos with tennis balls. The
depth image is never read (all-zero depth is fine).

Uncertainty (`depth_sigma_mm`, used by the fruit table's 95% interval in place of the stereo model), as a
relative 1-sigma, in quadrature:
- the reference's pixel diameter: `edge_px` (default 1 px) on d_px, the mask's or box's edge: edge_px / d_px;
- the same-distance assumption: `distance_spread` (default 0.05), the stated assumption that a fruit lies
  within that fraction of the reference's distance (1 sigma). A relative distance difference is the same
  relative size error, so a fruit 5% nearer than its reference comes out 5% too large. Nothing in one
  photo measures it; keep references beside the fruit, at their distance;
- with `plane`, the RMS of the plane fit's residuals (relative to the distance) where there are more than
  3 references.

Flags: detections of `class_name` are `reference` (never fruit: left out of the fruit table, the summary's
sizes and the export, kept in detections.csv with their own distance); fruit ranged by them
`ranged_by_reference`; fruit of a frame with no usable reference (none seen, or all cut by the border or
smaller than `min_reference_px`, or none within `max_reference_distance_px`) `no_reference`, with no depth
and so no size.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field

from fieldsize.protocols import PluginConfig
from fieldsize.types import DepthSamples, Detections, Flag, Frame
from fieldsize_builtin._common import box_center_pixel
from fieldsize_builtin._spheroid import silhouette

# a plane through the references' centres is used only when they span it: the smallest singular value of
# their centred 3D positions over the largest at least this (references in a line do not fix a plane)
MIN_PLANE_SPREAD = 0.05


class Reference:
    """Distance from a reference object of known diameter in view; ignores the depth image."""

    needs_depth = False  # RGB-only input is enough

    class Config(PluginConfig):
        class_name: str = Field(
            "sports ball",
            min_length=1,
            description="Detections of this class are the reference objects (COCO 'sports ball' for a tennis "
            "ball); every other detection is a fruit to range.",
        )
        diameter_mm: float = Field(
            gt=0.0,
            le=2000.0,
            description="The reference's true diameter in mm, required: there is no safe default (a tennis ball "
            "65.4-68.6, ITF mean 65.46; a 1 euro coin 23.25).",
        )
        shape: Literal["sphere", "disc"] = Field(
            "sphere",
            description="sphere (a ball): its apparent diameter is the mean of the box's width and height, or "
            "the mask's equivalent-circle diameter; disc (a coin, a round marker lying flat): the larger of "
            "width and height, or the mask's major axis, since a tilted disc is foreshortened across its tilt.",
        )
        ranging: Literal["nearest", "plane"] = Field(
            "nearest",
            description="nearest: a fruit is at the distance of the reference nearest it in the image; plane: "
            "at the plane through the references' 3D centres (>= 3 references, else nearest).",
        )
        edge_px: float = Field(
            1.0,
            ge=0.0,
            le=50.0,
            description="1-sigma error of the reference's pixel diameter (its box's or mask's edge), px.",
        )
        distance_spread: float = Field(
            0.05,
            ge=0.0,
            le=1.0,
            description="Stated assumption: a fruit lies within this fraction of its reference's distance "
            "(1 sigma); the same relative error in its size.",
        )
        min_reference_px: float = Field(
            8.0,
            gt=0.0,
            description="References smaller than this (px, apparent diameter) do not range anything.",
        )
        max_reference_distance_px: float | None = Field(
            None,
            gt=0.0,
            description="With nearest ranging, a fruit farther than this in the image from every reference "
            "is not ranged (no_reference); none: any distance.",
        )
        resting: bool = Field(
            False,
            description="Fruit and references rest on one surface (a table, the ground): a fruit's centre is "
            "its own radius off the surface, towards the camera, a reference's its radius (a ball) or nothing "
            "(a disc lying flat). With nearest ranging the surface is taken to face the camera (a photo from "
            "above); with plane, the references' plane.",
        )

    def __init__(self, config: Config) -> None:
        self.config = config

    def _apparent_size(self, frame: Frame, detections: Detections) -> tuple[np.ndarray, np.ndarray]:
        """Each detection's sine of its angular radius (a sphere of radius R at centre distance rho spans
        sin(a) = R / rho, off the axis too), its pixel diameter d_px, the ray to its centre, and its
        widest axis over the focal length (a flat disc's D / z)."""
        sil = silhouette(frame.intrinsics, detections.xyxy)
        sin_w, sin_h = np.sin(sil.half_angle_w), np.sin(sil.half_angle_h)
        wh = detections.wh
        disc = self.config.shape == "disc"
        sin_half = np.maximum(sin_w, sin_h) if disc else (sin_w + sin_h) / 2.0
        d_px = wh.max(axis=1) if disc else wh.mean(axis=1)
        fx, fy = frame.intrinsics.fx, frame.intrinsics.fy
        tangent = np.maximum(wh[:, 0] / fx, wh[:, 1] / fy)  # a disc's diameter over its depth z (a flat one)
        if detections.mask is not None:  # the mask's diameter, in the box's angular scale
            for i in range(len(detections)):
                rows, cols = np.nonzero(detections.mask[i])
                if rows.size < 5 or d_px[i] <= 0:
                    continue
                if disc:  # the moment ellipse's major axis: 4 sqrt(largest eigenvalue of the covariance)
                    cov = np.cov(np.stack([cols, rows]).astype(np.float64))
                    diameter = 4.0 * math.sqrt(max(float(np.linalg.eigvalsh(cov)[-1]), 0.0))
                else:
                    diameter = 2.0 * math.sqrt(rows.size / math.pi)  # the equivalent circle's
                sin_half[i] *= diameter / d_px[i]
                tangent[i] = diameter / math.sqrt(fx * fy)
                d_px[i] = diameter
        return sin_half, d_px, sil.direction, tangent

    def sample(self, frame: Frame, detections: Detections) -> DepthSamples:
        n = len(detections)
        if n == 0:
            return DepthSamples.empty()
        cfg = self.config
        pixel = box_center_pixel(detections)
        is_ref = np.array([str(c) == cfg.class_name for c in detections.class_name], dtype=bool)
        sin_half, d_px, direction, tangent = self._apparent_size(frame, detections)
        depth = np.full(n, np.nan)
        rel_sigma = np.full(n, np.nan)
        flags = np.zeros(n, np.int64)
        flags[is_ref] |= int(Flag.REFERENCE)

        # the references' own centres: rho = R / sin(a) along the ray to the silhouette's centre; each
        # ranges fruit only when whole (not cut by the border) and big enough
        ok_ref = is_ref & (sin_half > 0) & (d_px >= cfg.min_reference_px)
        ok_ref &= (detections.flags & int(Flag.EDGE_CUT)) == 0
        with np.errstate(divide="ignore", invalid="ignore"):
            if cfg.shape == "disc":  # a flat disc: z = f D / d_px by its widest axis (exact facing the camera)
                rho = np.where(is_ref & (tangent > 0), cfg.diameter_mm / tangent / direction[:, 2], np.nan)
            else:  # a sphere: rho = R / sin(a), wherever it is in the image
                rho = np.where(is_ref & (sin_half > 0), cfg.diameter_mm / 2.0 / sin_half, np.nan)
            ref_rel = cfg.edge_px / d_px
        ref_center = direction * rho[:, None]
        ref_z = ref_center[:, 2]
        depth[is_ref] = ref_z[is_ref]
        rel_sigma[is_ref] = ref_rel[is_ref]

        fruit = np.flatnonzero(~is_ref)
        refs = np.flatnonzero(ok_ref)
        if fruit.size and not refs.size:
            flags[fruit] |= int(Flag.NO_REFERENCE)
        elif fruit.size:
            plane = self._plane(ref_center[refs]) if cfg.ranging == "plane" else None
            if plane is not None:
                normal, residual_rel = plane
                # the plane n^ . P = d0 through the references' centres; a fruit's centre rho * dir lies on
                # it, or (resting) on n^ . P = d0 + h_ref - rho sin(a), its radius off the surface
                unit, d0 = normal / np.linalg.norm(normal), 1.0 / np.linalg.norm(normal)
                along = direction[fruit] @ unit
                lift = self._lift(sin_half[fruit])
                with np.errstate(divide="ignore", invalid="ignore"):
                    rho_f = (d0 + self._ref_height()) / (along + lift)
                    z = np.where(along > 0, rho_f * direction[fruit, 2], np.nan)
                edge_rel = float(np.sqrt(np.mean(ref_rel[refs] ** 2)))
                good = np.isfinite(z) & (z > 0)
                depth[fruit[good]] = z[good]
                rel_sigma[fruit[good]] = np.sqrt(edge_rel**2 + cfg.distance_spread**2 + residual_rel**2)
                flags[fruit[good]] |= int(Flag.RANGED_BY_REFERENCE)
                flags[fruit[~good]] |= int(Flag.NO_REFERENCE)  # the ray does not meet the plane in front
            else:  # the same distance (along z, a plane facing the camera) as the nearest reference
                gap = np.linalg.norm(pixel[fruit, None, :] - pixel[None, refs, :], axis=2)
                nearest = np.argmin(gap, axis=1)
                near = gap[np.arange(fruit.size), nearest]
                good = np.ones(fruit.size, bool)
                if cfg.max_reference_distance_px is not None:
                    good = near <= cfg.max_reference_distance_px
                chosen = refs[nearest]
                # the surface faces the camera: z_f = z_ref + h_ref - r_f with r_f = (z_f / dir_z) sin(a)
                lift = self._lift(sin_half[fruit]) / direction[fruit, 2]
                z = (ref_z[chosen] + self._ref_height()) / (1.0 + lift)
                depth[fruit[good]] = z[good]
                rel_sigma[fruit[good]] = np.sqrt(ref_rel[chosen[good]] ** 2 + cfg.distance_spread**2)
                flags[fruit[good]] |= int(Flag.RANGED_BY_REFERENCE)
                flags[fruit[~good]] |= int(Flag.NO_REFERENCE)

        ranged = np.isfinite(depth)
        with np.errstate(divide="ignore", invalid="ignore"):
            distance = depth / direction[:, 2]  # along each centre ray
        return DepthSamples(
            depth_mm=depth,
            valid_fraction=ranged.astype(np.float64),
            pixel=pixel,
            flags=flags,
            center_mm=direction * distance[:, None],
            radius_mm=np.where(ranged, distance * sin_half, np.nan),
            depth_sigma_mm=depth * rel_sigma,
        )

    def _ref_height(self) -> float:
        """How far a reference's centre stands off the surface (resting): a ball its radius, a disc 0."""
        if not self.config.resting:
            return 0.0
        return self.config.diameter_mm / 2.0 if self.config.shape == "sphere" else 0.0

    def _lift(self, sin_half: np.ndarray) -> np.ndarray:
        """A fruit's radius over its centre distance (sin of its angular radius) where it rests; else 0."""
        return sin_half if self.config.resting else np.zeros_like(sin_half)

    @staticmethod
    def _plane(points: np.ndarray) -> tuple[np.ndarray, float] | None:
        """The plane n . P = 1 through the references' 3D centres (least squares) and the RMS of their
        relative distance residuals along their rays; None with fewer than 3 references, in a line, or
        a plane through the camera."""
        if points.shape[0] < 3:
            return None
        sv = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
        if sv[0] <= 0 or sv[1] / sv[0] < MIN_PLANE_SPREAD:
            return None
        normal, *_ = np.linalg.lstsq(points, np.ones(points.shape[0]), rcond=None)
        if not np.all(np.isfinite(normal)) or np.linalg.norm(normal) == 0:
            return None
        along = points @ normal  # a reference on the plane has 1
        if np.any(along <= 0):
            return None
        residual_rel = float(np.sqrt(np.mean((1.0 / along - 1.0) ** 2))) if points.shape[0] > 3 else 0.0
        return normal, residual_rel
