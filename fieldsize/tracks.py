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
        )
        for i in range(len(result))
    ]


@dataclass(frozen=True)
class MergeRule:
    """When two tracks are fragments of one fruit (see `merge_fragments`)."""

    max_gap: int  # frames from the end of the earlier track to the start of the later one
    max_overlap: int  # frames both may share (a fruit split into two detections for a moment)
    gate_mm: float  # largest distance of their centres, extrapolated to the junction
    size_tolerance: float  # largest relative difference of their sizes
    window: int  # sightings at each end that give the extrapolation and the size


def _reliable(sightings: list[Sighting]) -> list[Sighting]:
    return [s for s in sightings if not s.flags & UNRELIABLE_CENTRE and np.all(np.isfinite(s.center_mm))]


def _end_state(sightings: list[Sighting], frame: float) -> tuple[np.ndarray, float] | None:
    """A line fit of the centres of `sightings`, evaluated at `frame`, and their median size."""
    if not sightings:
        return None
    t = np.array([s.frame for s in sightings], float)
    c = np.array([s.center_mm for s in sightings])
    if np.ptp(t) > 0:
        slope, intercept = np.polyfit(t, c, 1)
        centre = slope * frame + intercept
    else:
        centre = c.mean(axis=0)
    sizes = [max(s.height_mm, s.width_mm) for s in sightings if np.isfinite([s.height_mm, s.width_mm]).all()]
    return centre, float(np.median(sizes)) if sizes else np.nan


def fragment_distance(a: Track, b: Track, rule: MergeRule) -> float:
    """How far apart the centres of `a` and the later-starting `b` are where one hands over to the other
    (mm); inf when they cannot be one fruit: too far apart in time, overlapping too long, or of other size."""
    gap = b.first_frame - a.last_frame
    if not -rule.max_overlap <= gap <= rule.max_gap or b.last_frame <= a.last_frame:
        return np.inf
    junction = (a.last_frame + b.first_frame) / 2
    end = _end_state(_reliable(a.sightings)[-rule.window :], junction)
    start = _end_state(_reliable(b.sightings)[: rule.window], junction)
    if end is None or start is None:
        return np.inf
    (ca, sa), (cb, sb) = end, start
    distance = float(np.linalg.norm(ca - cb))
    if distance > rule.gate_mm or not abs(sa - sb) <= rule.size_tolerance * max(sa, sb):
        return np.inf
    return distance


def _join(a: Track, b: Track) -> Track:
    frames = {s.frame: s for s in a.sightings}
    for s in b.sightings:  # in a frame both saw, a centre the detector trusted wins
        if s.frame not in frames or (frames[s.frame].flags & UNRELIABLE_CENTRE and not s.flags & UNRELIABLE_CENTRE):
            frames[s.frame] = s
    return Track(a.track_id, [frames[f] for f in sorted(frames)], (*a.merged_ids, b.track_id, *b.merged_ids))


def merge_fragments(tracks: list[Track], rule: MergeRule) -> list[Track]:
    """Join tracks that are pieces of one fruit's track, closest pair first.

    A fruit loses its track when, for a few frames, it is merged with a neighbour into one detection or
    cut by the image edge; the track that takes it over starts near where the first one ended, at the
    same size. Two tracks are joined when the later one starts at most `max_gap` frames after the
    earlier ends (or overlaps it by at most `max_overlap`), their centres, each extrapolated linearly
    from its `window` sightings nearest the junction, lie within `gate_mm`, and their sizes differ by
    at most `size_tolerance`.
    """
    merged = sorted(tracks, key=lambda t: t.first_frame)
    while len(merged) > 1:
        best, pair = np.inf, None
        for i, a in enumerate(merged):
            for j in range(i + 1, len(merged)):
                d = fragment_distance(a, merged[j], rule)
                if d < best:
                    best, pair = d, (i, j)
        if pair is None:
            break
        i, j = pair
        joined = _join(merged[i], merged[j])
        merged = sorted([t for k, t in enumerate(merged) if k not in pair] + [joined], key=lambda t: t.first_frame)
    return sorted(merged, key=lambda t: t.track_id)
