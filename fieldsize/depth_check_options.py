"""The depth check's options (a profile's `depth_check:` section), apart from its numerics so that
profiles validate without importing OpenCV."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator


class DepthCheckOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")
    enabled: bool = Field(
        False, description="Check every detection against depth. Off unless a profile turns it on: it needs depth "
        "registered to colour within a few pixels (a misregistered ToF frame fails real spheres).",
    )
    distance_mm: tuple[float, float] = Field(
        (100.0, 10000.0), description="Working distance [near, far] in mm: a front surface outside it is not a fruit."
    )
    size_mm: tuple[float, float] | None = Field(
        None, description="Plausible fruit size [smallest, largest] in mm (the larger of height and width), "
        "e.g. [18, 120] for tomatoes; none: not checked.",
    )
    min_behind_share: float = Field(
        0.2, gt=0, le=1,
        description="Share of the outline ring (pixels with depth) that must lie behind the fruit's front.",
    )
    noise_sigmas: float = Field(3.0, gt=0, description="The step must exceed this many depth-noise sigmas.")
    baseline_mm: float = Field(50.0, gt=0, description="Stereo baseline of the depth camera (D435: 50 mm).")
    subpixel: float = Field(0.08, gt=0, description="Disparity noise of the depth camera, pixels.")

    @model_validator(mode="after")
    def _ordered(self) -> DepthCheckOptions:
        for name in ("distance_mm", "size_mm"):
            bounds = getattr(self, name)
            if bounds is not None and not 0 <= bounds[0] < bounds[1]:
                raise ValueError(f"{name} must be [low, high] with 0 <= low < high, got {list(bounds)}")
        return self
