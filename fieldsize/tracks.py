"""What a tracker remembers of each fruit: one small Sighting per detection it assigned, per Track.

A sighting keeps only the numbers fusion needs (no images, masks or boxes), so a long survey's tracks
stay small.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from fieldsize.types import Flag, FrameResult

if TYPE_CHECKING:
    from fieldsize.camera_motion import CameraPath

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
        )
        for i in range(len(result))
    ]


@dataclass(frozen=True)
class MergeRule:
    """When two tracks are fragments of one fruit (see `merge_fragments`)."""

    max_gap: int  # frames from the end of the earlier track to the start of the later one
    max_overlap: int  # frames both may share (a fruit split into two detections for a moment)
    gate_mm: float  # largest distance of their row-frame positions
    size_tolerance: float  # largest relative difference of their sizes
    window: int  # sightings at each end that give the position and the size
    max_gap_cut: int = 10  # max_gap for a fragment with no reliable centre (cut by the edge in every frame)
    concurrent_gate: float = 0.5  # pieces seen together: largest distance, as a fraction of the fruit's size
    min_concurrent: int = 3  # fewest frames both pieces were seen in; fewest trusted centres that place a piece


def _reliable(sightings: list[Sighting]) -> list[Sighting]:
    return [s for s in sightings if not s.flags & UNRELIABLE_CENTRE and np.all(np.isfinite(s.center_mm))]


def _located(sightings: list[Sighting]) -> list[Sighting]:
    return [s for s in sightings if np.all(np.isfinite(s.center_mm))]


def _end_state(sightings: list[Sighting], path: CameraPath) -> tuple[np.ndarray, float] | None:
    """The median row-frame position of `sightings` and their median size."""
    if not sightings:
        return None
    centres = path.to_row(np.array([s.frame for s in sightings]), np.array([s.center_mm for s in sightings]))
    sizes = [max(s.height_mm, s.width_mm) for s in sightings if np.isfinite([s.height_mm, s.width_mm]).all()]
    return np.median(centres, axis=0), float(np.median(sizes)) if sizes else np.nan


def fragment_distance(a: Track, b: Track, rule: MergeRule, path: CameraPath) -> float:
    """How far apart the fruit of `a` and of the later-starting `b` are in the row frame (mm), each placed
    by its `window` sightings nearest the other; inf when they cannot be one fruit: too far apart in time,
    overlapping too long, of other size, or farther apart than the gate (or than half the fruit: two
    fruit cannot be closer than that)."""
    gap = b.first_frame - a.last_frame
    if gap < -rule.max_overlap:
        return concurrent_distance(a, b, rule, path)
    if gap > rule.max_gap or b.last_frame <= a.last_frame:
        return np.inf
    # one or two trusted centres are too little to place a fruit by (a sliver before the fruit enters)
    ends, starts = _reliable(a.sightings)[-rule.window :], _reliable(b.sightings)[: rule.window]
    end = _end_state(ends, path) if len(ends) >= rule.min_concurrent else None
    start = _end_state(starts, path) if len(starts) >= rule.min_concurrent else None
    if end is not None and start is not None:
        (ca, sa), (cb, sb) = end, start
        if not abs(sa - sb) <= rule.size_tolerance * max(sa, sb):
            return np.inf
        gate = min(rule.gate_mm, 0.5 * max(sa, sb))
    else:
        # A fragment cut by the image edge in every frame has a centre biased towards the image, by up
        # to a radius, and no size to compare: join it only to a track right beside it in time.
        if end is None and start is None or gap > rule.max_gap_cut:
            return np.inf
        end = end or _end_state(_located(a.sightings)[-rule.window :], path)
        start = start or _end_state(_located(b.sightings)[: rule.window], path)
        if end is None or start is None:
            return np.inf
        (ca, sa), (cb, sb) = end, start
        size = np.nanmax([sa, sb]) if np.isfinite([sa, sb]).any() else 0.0
        gate = rule.gate_mm + 0.5 * size
    distance = float(np.linalg.norm(ca - cb))
    return distance if distance <= gate else np.inf


def _boxes_touch(a: Sighting, b: Sighting) -> bool:
    ax1, ay1, ax2, ay2 = a.xyxy
    bx1, by1, bx2, by2 = b.xyxy
    tolerance = 0.1 * max(ax2 - ax1, ay2 - ay1, bx2 - bx1, by2 - by1)
    return max(ax1, bx1) - min(ax2, bx2) <= tolerance and max(ay1, by1) - min(ay2, by2) <= tolerance


def concurrent_distance(a: Track, b: Track, rule: MergeRule, path: CameraPath) -> float:
    """How far apart two tracks seen in the same frames place their fruit in the row frame (mm); inf
    unless they are pieces of one fruit: the detector split it in two for a while, or found two colour
    patches of one fruit. In at least `min_concurrent` frames both were seen, their boxes touch in most
    of them, and their positions lie within `concurrent_gate` of the fruit's size (the centres of two
    fruit are at least a size apart; those of two pieces of one fruit about half of it)."""
    by_frame = {s.frame: s for s in _located(a.sightings)}
    pairs = [(by_frame[s.frame], s) for s in _located(b.sightings) if s.frame in by_frame]
    if len(pairs) < rule.min_concurrent or np.mean([_boxes_touch(x, y) for x, y in pairs]) < 0.8:
        return np.inf
    frames = np.array([x.frame for x, _ in pairs])
    ca = path.to_row(frames, np.array([x.center_mm for x, _ in pairs]))
    cb = path.to_row(frames, np.array([y.center_mm for _, y in pairs]))
    distance = float(np.median(np.linalg.norm(ca - cb, axis=1)))
    sizes = [max(s.height_mm, s.width_mm) for s in _reliable(a.sightings) + _reliable(b.sightings)
             if np.isfinite([s.height_mm, s.width_mm]).all()]
    if not sizes:
        return np.inf
    return distance if distance <= rule.concurrent_gate * float(np.median(sizes)) else np.inf


def _join(a: Track, b: Track) -> Track:
    frames = {s.frame: s for s in a.sightings}
    for s in b.sightings:  # in a frame both saw, a centre the detector trusted wins
        if s.frame not in frames or (frames[s.frame].flags & UNRELIABLE_CENTRE and not s.flags & UNRELIABLE_CENTRE):
            frames[s.frame] = s
    return Track(a.track_id, [frames[f] for f in sorted(frames)], (*a.merged_ids, b.track_id, *b.merged_ids))


def merge_fragments(tracks: list[Track], rule: MergeRule, path: CameraPath) -> list[Track]:
    """Join tracks that are pieces of one fruit's track, closest pair first.

    A fruit loses its track when, for a while, it is hidden behind a leaf, merged with a neighbour into
    one detection or cut by the image edge; the track that takes it over finds the fruit where the first
    left it, in the row frame (`path`: the camera's motion, fieldsize.camera_motion), at the same size.
    Two tracks are joined when the later one starts at most `max_gap` frames after the earlier ends (or
    overlaps it by at most `max_overlap`), their row-frame positions lie within `gate_mm` and their sizes
    differ by at most `size_tolerance`.
    """
    merged = sorted(tracks, key=lambda t: t.first_frame)
    while len(merged) > 1:
        best, pair = np.inf, None
        for i, a in enumerate(merged):
            for j in range(i + 1, len(merged)):
                if merged[j].first_frame > a.last_frame + rule.max_gap:
                    break
                d = fragment_distance(a, merged[j], rule, path)
                if d < best:
                    best, pair = d, (i, j)
        if pair is None:
            break
        i, j = pair
        joined = _join(merged[i], merged[j])
        merged = sorted([t for k, t in enumerate(merged) if k not in pair] + [joined], key=lambda t: t.first_frame)
    return sorted(merged, key=lambda t: t.track_id)
