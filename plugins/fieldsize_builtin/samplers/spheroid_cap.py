"""fieldsize's own sampler: the fruit's centre from every visible surface point of a spheroid cap.

The detector's mask (or, without one, the ellipse inscribed in the box) is eroded to drop mixed edge
pixels, and its valid depth points are deprojected. The box gives the silhouette's angular extent and
so the fruit's horizontal and vertical semi-axes a and c at any distance (fieldsize_builtin._spheroid).
Each point at lateral offsets (x, y) from the ray through the box centre then implies where the
centre is: t + a * sqrt(1 - (x/a)^2 - (y/c)^2), t being the point's distance along that ray. The
median of these over the inner part of the cap is the centre's distance; a few iterations settle a and
c, which depend on it. Unlike a mean or median of depth, this uses the curvature instead of being
biased by it, and unlike the single centre pixel it does not depend on one noisy or missing value.

Reported: depth_mm, the front surface (the centre less a along the ray, in z); center_mm and radius_mm
(a, the depth semi-axis) for sizers that use them. When the implied centres disagree (their spread is
over a tenth of the radius, or the camera's noise), the region is not the cap of one fruit (two fruit
merged into one detection, a leaf or stem inside the mask) and the detection is flagged shape_rejected.
"""

from __future__ import annotations

import cv2
import numpy as np
from pydantic import Field

from fieldsize.geometry import deproject
from fieldsize.protocols import PluginConfig
from fieldsize.types import DepthSamples, Detections, Flag, Frame
from fieldsize_builtin._common import box_center_pixel
from fieldsize_builtin._spheroid import complete_silhouettes, lateral_frame, silhouette


def _median(values: np.ndarray) -> float:
    """np.median without its overhead, which dominates on the few hundred points of one fruit."""
    k = values.size // 2
    part = np.partition(values, k - 1 if values.size % 2 == 0 else k)
    if values.size % 2:
        return float(part[k])
    return float((part[k - 1] + part[k:].min()) / 2)


class SpheroidCap:
    """Centre of a spheroid fitted to the visible cap of the fruit (fieldsize's method)."""

    class Config(PluginConfig):
        depth_offset_mm: float = Field(
            4.2, ge=-50.0, le=50.0,
            description="Added to every depth: the depth origin's offset (D4xx: 4.2 mm as in seed 000; 0 for others).",
        )
        erode_px: int = Field(2, ge=0, le=20, description="Erode the fruit mask by this many pixels (mixed edge pixels).")
        inner_fraction: float = Field(
            0.75, gt=0.0, le=1.0,
            description="Use points whose normalised offset from the centre ray is below this (the steep rim is noisy).",
        )
        min_points: int = Field(12, ge=3, le=100_000, description="Fewest usable points for a centre.")
        max_points: int = Field(600, ge=10, le=1_000_000, description="Subsample a cap to at most this many points.")
        iterations: int = Field(3, ge=1, le=20, description="Updates of the semi-axes from the centre distance.")
        max_spread_fraction: float = Field(
            0.1, gt=0.0, le=10.0,
            description="Flag shape_rejected when the centres the points imply spread (median absolute "
            "deviation) more than this fraction of the radius: touching fruit, a leaf or a stem in the mask.",
        )
        noise_floor_mm_at_1m: float = Field(
            4.0, ge=0.0, le=100.0,
            description="Spread always allowed, at 1 m (grows with distance squared, as stereo noise does; "
            "about a D435's noise at 1 m).",
        )
        min_valid_fraction: float = Field(
            0.3, ge=0.0, le=1.0, description="Flag low_depth_fill when less of the mask than this has depth."
        )

    def __init__(self, config: Config) -> None:
        self.config = config
        size = 2 * config.erode_px + 1
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)) if config.erode_px else None

    def _region(self, detections: Detections, i: int, box: tuple[slice, slice]) -> np.ndarray:
        """The fruit's pixels inside its box (the mask, or the inscribed ellipse), eroded."""
        rows, cols = box
        if detections.mask is not None:
            region = detections.mask[i][box].astype(np.uint8)
        else:
            h, w = rows.stop - rows.start, cols.stop - cols.start
            v, u = np.ogrid[:h, :w]
            inside = ((u - (w - 1) / 2) / (w / 2)) ** 2 + ((v - (h - 1) / 2) / (h / 2)) ** 2 <= 1.0
            region = inside.astype(np.uint8)
        if self._kernel is not None:
            eroded = cv2.erode(region, self._kernel)
            if eroded.any():
                region = eroded
        return region.astype(bool)

    def sample(self, frame: Frame, detections: Detections) -> DepthSamples:
        n = len(detections)
        if n == 0:
            return DepthSamples.empty()
        cfg = self.config
        whole = complete_silhouettes(frame, detections)
        sil = silhouette(frame.intrinsics, whole.xyxy)
        depth_mm = np.full(n, np.nan)
        center = np.full((n, 3), np.nan)
        radius = np.full(n, np.nan)
        fill = np.zeros(n)
        flags = np.where(whole.occluded, int(Flag.OCCLUDED), 0).astype(np.int64)
        flags[whole.partial] |= Flag.PARTIAL
        region_out = np.zeros((n, *frame.shape), bool)
        for i in range(n):
            box = detections.box_slices(i, frame.shape)
            region = self._region(detections, i, box)
            raw = frame.depth[box]
            valid = region & (raw > 0)
            fill[i] = np.count_nonzero(valid) / max(np.count_nonzero(region), 1)
            if fill[i] < cfg.min_valid_fraction:
                flags[i] |= Flag.LOW_DEPTH_FILL
            vs, us = np.nonzero(valid)
            if vs.size < cfg.min_points:
                flags[i] |= Flag.NO_DEPTH
                continue
            if vs.size > cfg.max_points:
                step = int(np.ceil(vs.size / cfg.max_points))
                vs, us = vs[::step], us[::step]
            z = raw[vs, us].astype(np.float64) * frame.depth_mm_per_unit + cfg.depth_offset_mm
            points = deproject(frame.intrinsics, np.stack([us + box[1].start, vs + box[0].start], 1), z)
            d = sil.direction[i]
            ex, ey = lateral_frame(d)
            along, x, y = points @ d, points @ ex, points @ ey
            distance = _median(along)
            sin_w, sin_h = np.sin(sil.half_angle_w[i]), np.sin(sil.half_angle_h[i])
            implied = None
            for _ in range(cfg.iterations):
                a, c = distance * sin_w, distance * sin_h
                s2 = (x / a) ** 2 + (y / c) ** 2
                inner = s2 < cfg.inner_fraction**2
                if np.count_nonzero(inner) < cfg.min_points:
                    inner = s2 < 1.0
                if np.count_nonzero(inner) < cfg.min_points:
                    break
                implied = along[inner] + a * np.sqrt(1.0 - s2[inner])
                distance = _median(implied)
            spread = _median(np.abs(implied - distance)) if implied is not None else np.inf
            a = distance * np.sin(sil.half_angle_w[i])
            noise = cfg.noise_floor_mm_at_1m * (distance / 1000.0) ** 2
            if not spread <= max(cfg.max_spread_fraction * a, noise):
                flags[i] |= Flag.SHAPE_REJECTED  # the points are not the surface of one fruit
            center[i] = distance * d
            radius[i] = a
            depth_mm[i] = (distance - a) * d[2]
            region_out[i][box] = valid
        return DepthSamples(
            depth_mm=depth_mm, valid_fraction=fill, pixel=box_center_pixel(detections), flags=flags,
            region=region_out, center_mm=center, radius_mm=radius, silhouette_xyxy=whole.xyxy,
            outline_visible=whole.visible_fraction,
        )
