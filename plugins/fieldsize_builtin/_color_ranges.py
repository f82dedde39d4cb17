"""HSV colour ranges of fruit pixels, shared by the colour detector and the colour-filter samplers."""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np
from pydantic import Field, model_validator
from typing_extensions import Self

from fieldsize.protocols import PluginConfig

Degrees = Annotated[float, Field(ge=0.0, le=360.0)]
Unit = Annotated[float, Field(ge=0.0, le=1.0)]


class ColorRange(PluginConfig):
    """One HSV box. Hue in degrees (red 0, yellow 60, green 120); saturation and value from 0 to 1."""

    hue_deg: tuple[Degrees, Degrees] = Field(
        description="Hue interval [from, to] in degrees; from > to wraps through 0, e.g. [330, 40] for red-orange."
    )
    saturation: tuple[Unit, Unit] = Field((0.4, 1.0), description="Saturation interval [low, high], 0 to 1.")
    value: tuple[Unit, Unit] = Field((0.15, 1.0), description="Value (brightness) interval [low, high], 0 to 1.")

    @model_validator(mode="after")
    def _ordered(self) -> Self:
        for name in ("saturation", "value"):
            low, high = getattr(self, name)
            if low > high:
                raise ValueError(f"{name} low {low} is above high {high}")
        return self

    def bounds(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """cv2.inRange bounds on an HSV_FULL uint8 image (hue 0-255), two boxes when the hue wraps."""
        s = (math.ceil(self.saturation[0] * 255), math.floor(self.saturation[1] * 255))
        v = (math.ceil(self.value[0] * 255), math.floor(self.value[1] * 255))
        h0 = math.ceil(self.hue_deg[0] * 256 / 360)
        h1 = min(255, math.floor(self.hue_deg[1] * 256 / 360))
        hues = [(h0, h1)] if h0 <= h1 else [(h0, 255), (0, h1)]
        boxes = [(a, b) for a, b in hues if a <= b]
        return [(np.array([a, s[0], v[0]], np.uint8), np.array([b, s[1], v[1]], np.uint8)) for a, b in boxes]
