"""What a tracker remembers of each fruit: one small Sighting per detection it assigned, per Track.

A sighting keeps only the numbers fusion needs (no images, masks or boxes), so a long survey's tracks
stay small.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import numpy as np

from fieldsize.types import Flag, FrameResult

UNRELIABLE_CENTRE = int(Flag.EDGE_CUT | Flag.SHAPE_REJECTED)


@dataclass(frozen=True)
class Sighting:
    frame: int
    class_name: str
    confidence: float
    center_mm: tuple[float, float, float]  # colour camera frame of that frame; NaN where not located
    height_mm: float
    width_mm: float
    mass_g: float
    depth_valid_fraction: float
    flags: int  # fieldsize.types.Flag bits of the detection, its depth sample and its measurement
    focal_px: float  # depth camera focal length, for the depth noise model
    xyxy: tuple[float, float, float, float] = (np.nan, np.nan, np.nan, np.nan)  # the detection's box
    outline_visible: float = np.nan  # share of the outline where the fruit really ends (NaN: not known)
    world_mm: tuple[float, float, float] | None = None  # centre in the world frame, when the survey has a mount
    depth_rel_sigma: float = np.nan  # the sampler's own relative depth uncertainty (reference ranging); NaN: stereo model


@dataclass
class Track:
    track_id: int
    sightings: list[Sighting] = field(default_factory=list)
    merged_ids: tuple[int, ...] = ()  # ids of fragments joined into this track (their detections carry them)

    @property
    def first_frame(self) -> int:
        return self.sightings[0].frame

    @property
    def last_frame(self) -> int:
        return self.sightings[-1].frame


def sightings(result: FrameResult) -> list[Sighting]:
    """One Sighting per detection of a frame, row for row."""
    frame, det, samples, meas = result.frame, result.detections, result.samples, result.measurements
    focal = (frame.depth_intrinsics or frame.intrinsics).fx
    flags = result.flags
    mass = meas.mass_g if meas.mass_g is not None else np.full(len(result), np.nan)
    visible = samples.outline_visible if samples.outline_visible is not None else np.full(len(result), np.nan)
    world = meas.world_mm
    if samples.depth_sigma_mm is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            rel_sigma = samples.depth_sigma_mm / samples.depth_mm
    else:
        rel_sigma = np.full(len(result), np.nan)
    return [
        Sighting(
            frame=frame.index,
            class_name=str(det.class_name[i]),
            confidence=float(det.confidence[i]),
            center_mm=(float(meas.center_mm[i, 0]), float(meas.center_mm[i, 1]), float(meas.center_mm[i, 2])),
            height_mm=float(meas.height_mm[i]),
            width_mm=float(meas.width_mm[i]),
            mass_g=float(mass[i]),
            depth_valid_fraction=float(samples.valid_fraction[i]),
            flags=int(flags[i]),
            focal_px=float(focal),
            xyxy=tuple(float(v) for v in det.xyxy[i]),  # type: ignore[arg-type]
            outline_visible=float(visible[i]),
            world_mm=None if world is None else (float(world[i, 0]), float(world[i, 1]), float(world[i, 2])),
            depth_rel_sigma=float(rel_sigma[i]),
        )
        for i in range(len(result))
    ]
