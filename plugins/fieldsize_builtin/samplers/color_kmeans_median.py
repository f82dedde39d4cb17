"""Colour filter, then 1-D k-means of the kept depths, then the median of one cluster (seed 003, method 3).

The paper clusters the colour-filtered depth values V_d,f with a one-dimensional k-means "to filter any
possible noise in the depth values" and takes the median of the clustered values V_d,fc. It does not say
which cluster is kept; as noise removal, we read it as the largest (the berry's pixels outnumber what
passed the colour test by mistake), with the nearest cluster as an option.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from fieldsize_builtin._common import kmeans_1d
from fieldsize_builtin.samplers.color_median import ColorMedian


class ColorKMeansMedian(ColorMedian):
    """The median depth of the largest (or nearest) k-means depth cluster of the fruit-coloured pixels."""

    class Config(ColorMedian.Config):
        k: int = Field(2, ge=2, le=8, description="Number of k-means clusters of the kept depths (default 2).")
        cluster: Literal["largest", "nearest"] = Field(
            "largest",
            description="Which cluster is the fruit: the one with the most pixels (our reading of the paper: "
            "clustering removes noise) or the one nearest the camera.",
        )
        max_iter: int = Field(30, ge=1, le=1000, description="Most k-means iterations.")

    def __init__(self, config: Config) -> None:
        super().__init__(config)
        self.config: ColorKMeansMedian.Config = config

    def _depth_pixels(self, roi: np.ndarray, kept: np.ndarray) -> np.ndarray:
        clusters = kmeans_1d(roi[kept], self.config.k, max_iter=self.config.max_iter)
        if clusters is None:
            return kept
        chosen = int(np.argmax(clusters.counts)) if self.config.cluster == "largest" else 0
        return kept & clusters.members(roi, chosen)
