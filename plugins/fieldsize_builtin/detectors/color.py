"""Colour-threshold fruit detector (seeds 002 section 2.6, 003 method 2).

Pixels whose HSV colour falls in a ripe-fruit range (red/orange for tomatoes by default) are candidates;
optionally Otsu's threshold on L* over the candidates and their surroundings keeps the brighter,
fruit-like class (seed 002). Opening removes specks, closing bridges small gaps, connected components
within an area window become detections. Each detection's mask is its component with holes filled (a
specular highlight is unsaturated and would otherwise be a hole). Confidence is the solidity of that
mask (area / convex hull area): about 1 for a whole round fruit, lower for merged or ragged blobs.
Touching fruit are not split.

Each step is one method so that later shape tests (seed 002's stalk filter and ellipse criteria) can be
added between `_components` and the detections.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import cv2
import numpy as np
from pydantic import Field, model_validator
from typing_extensions import Self

from fieldsize.protocols import PluginConfig
from fieldsize.types import Detections, Flag, Frame

Degrees = Annotated[float, Field(ge=0.0, le=360.0)]
Unit = Annotated[float, Field(ge=0.0, le=1.0)]
_OTSU_CONTEXT_PX = 31  # how far around the candidates Otsu looks for background, in full-frame pixels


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


@dataclass(frozen=True)
class _Component:
    box: tuple[int, int, int, int]  # x1, y1, x2, y2 in full-frame pixel-edge coordinates
    mask: np.ndarray  # bool, the box's size: the component's pixels with holes filled
    solidity: float


def _ellipse_kernel(diameter_px: float) -> np.ndarray:
    size = 2 * int(diameter_px / 2) + 1  # odd, so the kernel is centred and the mask does not shift
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))


class ColorDetector:
    """Fruit as connected regions of ripe-fruit colour."""

    class Config(PluginConfig):
        ranges: list[ColorRange] = Field(
            default_factory=lambda: [ColorRange(hue_deg=(330.0, 40.0))],
            min_length=1,
            description="HSV ranges of ripe and half-ripe fruit (red, orange, yellow); a pixel in any range is "
            "a candidate. Default: tomato red to orange with saturation >= 0.4.",
        )
        green_range: ColorRange | None = Field(
            None,
            description="Also accept green-stage fruit in this HSV range, e.g. {hue_deg: [70, 100]}; off by "
            "default because green fruit and foliage overlap.",
        )
        otsu_lightness: bool = Field(
            False,
            description="Keep only candidates brighter than Otsu's threshold on L* over the candidates and "
            "their surroundings (seed 002; for lit fruit on a darker background).",
        )
        open_px: int = Field(3, ge=0, le=31, description="Opening kernel diameter in pixels (0 = no opening).")
        close_px: int = Field(7, ge=0, le=51, description="Closing kernel diameter in pixels (0 = no closing).")
        min_area_px: int = Field(150, ge=1, le=1_000_000, description="Smallest component area kept, in pixels.")
        max_area_px: int = Field(
            150_000, ge=1, le=10_000_000, description="Largest component area kept, in pixels."
        )
        downscale: int = Field(
            1,
            ge=1,
            le=4,
            description="Threshold and clean an image this many times smaller (faster, boxes and masks coarser).",
        )
        edge_margin_px: int = Field(
            0, ge=0, le=100, description="Flag edge_cut when a box comes within this many pixels of the border."
        )
        class_name: str = Field("tomato", min_length=1, description="Class name given to every detection.")
        class_id: int = Field(0, ge=0, le=10_000, description="Class id given to every detection.")

        @model_validator(mode="after")
        def _area_window(self) -> Self:
            if self.min_area_px > self.max_area_px:
                raise ValueError(f"min_area_px {self.min_area_px} is above max_area_px {self.max_area_px}")
            return self

    def __init__(self, config: Config) -> None:
        self.config = config
        ranges = [*config.ranges, *([config.green_range] if config.green_range else [])]
        self._bounds = [b for r in ranges for b in r.bounds()]
        s = config.downscale
        self._open = _ellipse_kernel(config.open_px / s) if config.open_px else None
        self._close = _ellipse_kernel(config.close_px / s) if config.close_px else None
        self._otsu_context = _ellipse_kernel(_OTSU_CONTEXT_PX / s)

    def _colour_mask(self, rgb: np.ndarray) -> np.ndarray:
        hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV_FULL)
        mask = cv2.inRange(hsv, *self._bounds[0])
        for low, high in self._bounds[1:]:
            mask |= cv2.inRange(hsv, low, high)
        if self.config.otsu_lightness and mask.any():
            # Otsu over the candidates and their surroundings separates bright fruit from the darker
            # background around it (seed 002 thresholds L* in a box twice the fruit's size).
            lightness = cv2.cvtColor(rgb, cv2.COLOR_RGB2Lab)[..., 0]
            context = cv2.dilate(mask, self._otsu_context)
            around = lightness[context > 0].reshape(-1, 1)
            t, _ = cv2.threshold(around, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
            mask[lightness <= t] = 0
        return mask

    def _clean(self, mask: np.ndarray) -> np.ndarray:
        if self._open is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._open)
        if self._close is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self._close)
        return mask

    def _components(self, mask: np.ndarray, full_shape: tuple[int, int]) -> list[_Component]:
        n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=cv2.CV_32S)
        h, w = full_shape
        sy, sx = h / mask.shape[0], w / mask.shape[1]
        area = stats[1:, cv2.CC_STAT_AREA] * (sx * sy)
        keep = np.flatnonzero((area >= self.config.min_area_px) & (area <= self.config.max_area_px)) + 1
        out = []
        for label in keep:
            x, y, bw, bh = (int(v) for v in stats[label, :4])
            roi = (labels[y : y + bh, x : x + bw] == label).astype(np.uint8)
            contours, _ = cv2.findContours(roi, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            outline = max(contours, key=len)
            cv2.drawContours(roi, [outline], -1, 1, thickness=cv2.FILLED)  # fills holes (highlights)
            hull_area = cv2.contourArea(cv2.convexHull(outline))
            solidity = min(1.0, cv2.contourArea(outline) / hull_area) if hull_area > 0 else 0.0
            x1, y1 = round(x * sx), round(y * sy)
            x2, y2 = min(w, round((x + bw) * sx)), min(h, round((y + bh) * sy))
            if (x2 - x1, y2 - y1) != (bw, bh):
                roi = cv2.resize(roi, (x2 - x1, y2 - y1), interpolation=cv2.INTER_NEAREST)
            out.append(_Component((x1, y1, x2, y2), roi.astype(bool), solidity))
        return out

    def detect(self, frame: Frame) -> Detections:
        rgb = frame.color
        h, w = frame.shape
        s = self.config.downscale
        if s > 1:
            rgb = cv2.resize(rgb, (w // s, h // s), interpolation=cv2.INTER_AREA)
        components = self._components(self._clean(self._colour_mask(rgb)), (h, w))
        n = len(components)
        if n == 0:
            return Detections.empty()
        xyxy = np.array([c.box for c in components], np.float64)
        masks = np.zeros((n, h, w), bool)
        for i, c in enumerate(components):
            x1, y1, x2, y2 = c.box
            masks[i, y1:y2, x1:x2] = c.mask
        m = self.config.edge_margin_px
        edge = (xyxy[:, 0] <= m) | (xyxy[:, 1] <= m) | (xyxy[:, 2] >= w - m) | (xyxy[:, 3] >= h - m)
        return Detections(
            xyxy=xyxy,
            confidence=np.array([c.solidity for c in components]),
            class_id=np.full(n, self.config.class_id, np.int64),
            class_name=np.full(n, self.config.class_name, dtype=object),
            mask=masks,
            flags=np.where(edge, int(Flag.EDGE_CUT), 0).astype(np.int64),
        )
