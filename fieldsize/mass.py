"""Fruit mass from lineal dimensions, the allometric relation of seed 002: M = k * L * W^2.

L and W are in centimetres and M in grams, as in the paper (mango: k = 0.42 with L the length and W
the width). `length` says which measured axis is L: fruit that hang (mango) have L vertical.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from fieldsize.types import Measurements


class MassModel(BaseModel):
    model_config = ConfigDict(extra="forbid")
    k: float = Field(gt=0, le=10, description="k in M = k * L * W^2 (g, cm); seed 002 uses 0.42 for mango.")
    length: Literal["height", "width"] = Field(
        "height", description="Which measured size is L (the other is W)."
    )

    def mass_g(self, height_mm: np.ndarray, width_mm: np.ndarray) -> np.ndarray:
        length, width = (height_mm, width_mm) if self.length == "height" else (width_mm, height_mm)
        return self.k * (np.asarray(length) / 10.0) * (np.asarray(width) / 10.0) ** 2

    def apply(self, measurements: Measurements) -> Measurements:
        return replace(measurements, mass_g=self.mass_g(measurements.height_mm, measurements.width_mm))
