"""How a track's sightings become one fruit: the options of fusion, apart from its numerics so that
profiles validate them without importing scipy."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class FusionOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")
    min_sightings: int = Field(3, ge=1, description="Usable sightings a fruit needs to be sized.")
    occluded_weight: float = Field(
        0.3, ge=0, le=1,
        description="Weight of an occluded sighting relative to a clear one; times the square of the share of "
        "its outline seen, where the sampler reports it.",
    )
    baseline_mm: float = Field(50.0, gt=0, description="Stereo baseline of the depth camera (D435: 50 mm).")
    subpixel: float = Field(0.08, gt=0, description="Disparity noise of the depth camera, pixels.")
    systematic_fraction: float = Field(
        0.03, ge=0, le=1,
        description="95% half-width of the sizing error that more sightings do not shrink (the fruit's shape, "
        "the depth calibration), as a fraction of the size; set it from a sample measured by hand.",
    )
    rewrite_every: int = Field(30, ge=1, description="Frames between rewrites of fruits.csv during a survey.")
