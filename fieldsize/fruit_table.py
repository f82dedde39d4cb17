"""What the fruit stage hands to the sinks: one record per fruit (a fused track), and the table of them."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Fruit:
    fruit_id: int
    class_name: str
    sightings: int
    sized: bool
    first_frame: int
    last_frame: int
    center_mm: tuple[float, float, float]
    height_mm: float  # NaN when not sized
    width_mm: float
    height_ci95_mm: float  # half-width of the 95% interval
    width_ci95_mm: float
    mass_g: float
    flags: tuple[str, ...]  # of: occluded, edge_cut, partial, few_sightings, no_reference
    track_ids: tuple[int, ...] = ()  # every track id its detections carry (fruit_id first)
    row_center_mm: tuple[float, float, float] = (math.nan, math.nan, math.nan)  # in the row frame
    world_center_mm: tuple[float, float, float] | None = None  # in the world frame, when the survey has a mount


@dataclass(frozen=True)
class FruitTable:
    """Every fruit found up to `frames` frames into the survey; `final` once the survey has ended and every
    track with it. A table of a survey without a mount has no world positions (`world` False)."""

    fruits: tuple[Fruit, ...]
    frames: int
    final: bool
    world: bool = False
    not_fruit: int = 0  # tracks left out: the depth check found their sightings not to be fruit
    unverified: int = 0  # tracks left out: never judged by the depth check, never measured (fusion.unverifiable)

    def __len__(self) -> int:
        return len(self.fruits)

    @property
    def sized(self) -> int:
        return sum(f.sized for f in self.fruits)
