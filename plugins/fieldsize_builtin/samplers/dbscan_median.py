"""DBSCAN of the box's 3D points, then the median depth of the fruit cluster (seed 003, methods 4 and 5).

The box's valid depth pixels (method 4), or only its fruit-coloured ones (method 5, `color_filter`), are
deprojected to 3D points in mm and clustered with DBSCAN (Ester et al. 1996). The paper uses clustering
to remove noise and does not name the kept cluster; by default it is the largest, as the paper's
examples suggest (Fig. 5c: clustering drops stray points but keeps leaves touching the berry). The
median z of the cluster (z equals the pixel's depth) is the fruit's depth, reported at the box centre
pixel as the paper builds its 3D box from the 2D box and that depth.

DBSCAN costs far more than a median (the paper's Table 1: 140-230 ms against 0.2 ms), so large boxes
are thinned to at most `max_points` on a regular pixel grid (every r-th row and c-th column), which
keeps the point density even. `region` holds the clustered points' pixels: with thinning, the grid's
share of the fruit. Thinning also matters for which cluster wins: a grid step spreads points in
proportion to their distance, so background well behind the fruit falls below DBSCAN's density and
becomes noise; unthinned, dense foliage behind the fruit can outnumber it (synthetic `field` scenes).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field
from sklearn.cluster import DBSCAN

from fieldsize.geometry import deproject
from fieldsize.types import DepthSamples, Detections, Flag, Frame
from fieldsize_builtin._common import box_center_pixel, valid_fraction
from fieldsize_builtin.samplers.color_median import ColorFilterConfig, FruitPixels


def thin_to_grid(candidates: np.ndarray, max_points: int) -> np.ndarray:
    """The candidates on the finest grid of every r-th row and c-th column that leaves at most `max_points`.

    Strides grow alternately (1x1, 1x2, 2x2, 2x3, ...), so thinning never drops more than about half
    the points it must keep.
    """
    step = 0
    while True:
        grid = (slice(None, None, 1 + step // 2), slice(None, None, 1 + (step + 1) // 2))
        if np.count_nonzero(candidates[grid]) <= max_points:
            break
        step += 1
    kept = np.zeros_like(candidates)
    kept[grid] = candidates[grid]
    return kept


class DbscanMedian:
    """The median depth of the largest (or nearest, or most central) DBSCAN cluster of the box's 3D points."""

    class Config(ColorFilterConfig):
        color_filter: bool = Field(
            False,
            description="Keep only fruit-coloured pixels (or the detector's mask) before clustering: the "
            "paper's method 5; off is method 4.",
        )
        eps_mm: float = Field(
            8.0,
            gt=0.0,
            le=100.0,
            description="DBSCAN neighbourhood radius in mm: points closer than this are neighbours. Thinned "
            "points lie about 1.5-3 mm apart; 8 mm keeps a round fruit's steep rim in its cluster while a leaf "
            "more than 8 mm in front stays apart.",
        )
        min_samples: int = Field(
            5,
            ge=1,
            le=10_000,
            description="DBSCAN: points within eps_mm (itself included) that make a point a core point "
            "(scikit-learn's default 5).",
        )
        max_points: int = Field(
            2000,
            ge=10,
            le=1_000_000,
            description="Thin a box's points to at most this many on a regular pixel grid before clustering "
            "(DBSCAN's cost grows with the point count and density).",
        )
        cluster: Literal["largest", "nearest", "center"] = Field(
            "largest",
            description="Which cluster is the fruit: the one with the most points (default), the one with the "
            "smallest median depth, or the one reaching nearest the box centre in the image.",
        )

    def __init__(self, config: Config) -> None:
        self.config = config
        self._fruit = FruitPixels(config) if config.color_filter else None
        self._dbscan = DBSCAN(eps=config.eps_mm, min_samples=config.min_samples)

    def _choose(self, labels: np.ndarray, z: np.ndarray, uv: np.ndarray, center: np.ndarray) -> np.ndarray:
        """Boolean mask of the points in the fruit cluster (labels >= 0 exist)."""
        ids, counts = np.unique(labels[labels >= 0], return_counts=True)
        rule = self.config.cluster
        if rule == "largest":
            pick = ids[int(np.argmax(counts))]
        elif rule == "nearest":
            pick = min(ids, key=lambda c: float(np.median(z[labels == c])))
        else:
            reach = np.hypot(*(uv - center).T)
            pick = min(ids, key=lambda c: float(reach[labels == c].min()))
        return labels == pick

    def sample(self, frame: Frame, detections: Detections) -> DepthSamples:
        n = len(detections)
        if n == 0:
            return DepthSamples.empty()
        depth_mm = np.full(n, np.nan)
        fill = np.zeros(n)
        flags = np.zeros(n, np.int64)
        region = np.zeros((n, *frame.shape), bool)
        centers = box_center_pixel(detections)
        for i in range(n):
            box = detections.box_slices(i, frame.shape)
            roi = frame.depth[box]
            fill[i] = valid_fraction(roi)
            candidates = roi > 0
            if self._fruit is not None:
                candidates &= self._fruit(frame, detections, i, box)
            rows, cols = np.nonzero(thin_to_grid(candidates, self.config.max_points))
            if rows.size < self.config.min_samples:
                flags[i] = Flag.NO_DEPTH
                continue
            rows += box[0].start
            cols += box[1].start
            uv = np.stack([cols, rows], axis=1).astype(np.float64)
            z = frame.depth[rows, cols] * frame.depth_mm_per_unit
            labels = self._dbscan.fit_predict(deproject(frame.intrinsics, uv, z))
            if not (labels >= 0).any():
                flags[i] = Flag.NO_DEPTH
                continue
            fruit = self._choose(labels, z, uv, centers[i])
            depth_mm[i] = float(np.median(z[fruit]))
            region[i][rows[fruit], cols[fruit]] = True
        return DepthSamples(depth_mm=depth_mm, valid_fraction=fill, pixel=centers, flags=flags, region=region)
