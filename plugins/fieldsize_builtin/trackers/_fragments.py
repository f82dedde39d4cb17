"""Joining fragments of one fruit's track (the iou-3d tracker's second pass).

A fruit loses its track when, for a while, it is hidden behind a leaf, merged with a neighbour into one
detection or cut by the image edge; the track that takes it over finds the fruit where the first left
it, in the row frame (the camera's motion, fieldsize.camera_motion), at the same size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fieldsize.camera_motion import CameraPath
from fieldsize.tracks import UNRELIABLE_CENTRE, Track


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


@dataclass(frozen=True)
class _Placed:
    """A track's located sightings in the row frame, as arrays (built once per track per merge)."""

    frames: np.ndarray  # (n,)
    row_mm: np.ndarray  # (n, 3)
    reliable: np.ndarray  # (n,) bool: not edge-cut, not shape-rejected
    size_mm: np.ndarray  # (n,) the larger of height and width; NaN where not sized
    xyxy: np.ndarray  # (n, 4)

    @classmethod
    def of(cls, track: Track, path: CameraPath) -> _Placed:
        located = [s for s in track.sightings if np.all(np.isfinite(s.center_mm))]
        frames = np.array([s.frame for s in located], np.int64)
        centres = np.array([s.center_mm for s in located], float).reshape(-1, 3)
        sizes = np.array([max(s.height_mm, s.width_mm) for s in located], float)
        return cls(
            frames, path.to_row(frames, centres) if len(frames) else centres,
            np.array([not s.flags & UNRELIABLE_CENTRE for s in located], bool), sizes,
            np.array([s.xyxy for s in located], float).reshape(-1, 4),
        )

    def state(self, keep: np.ndarray, window: int, at_end: bool) -> tuple[np.ndarray, float, int] | None:
        """Median row position and size of the `window` kept sightings nearest one end, and their number."""
        index = np.flatnonzero(keep)
        index = index[-window:] if at_end else index[:window]
        if not index.size:
            return None
        sizes = self.size_mm[index]
        sizes = sizes[np.isfinite(sizes)]
        return np.median(self.row_mm[index], axis=0), float(np.median(sizes)) if sizes.size else np.nan, index.size

    def median_size(self) -> float:
        sizes = self.size_mm[self.reliable & np.isfinite(self.size_mm)]
        return float(np.median(sizes)) if sizes.size else np.nan


def fragment_distance(a: Track, b: Track, rule: MergeRule, path: CameraPath,
                      placed: dict[int, _Placed] | None = None) -> float:
    """How far apart the fruit of `a` and of the later-starting `b` are in the row frame (mm), each placed
    by its `window` sightings nearest the other; inf when they cannot be one fruit: too far apart in time,
    overlapping too long, of other size, or farther apart than the gate (or than half the fruit: two
    fruit cannot be closer than that). Tracks that share more than `max_overlap` frames are compared by
    `concurrent_distance`."""
    pa, pb = _placement(a, path, placed), _placement(b, path, placed)
    gap = b.first_frame - a.last_frame
    if gap < -rule.max_overlap:
        return concurrent_distance(pa, pb, rule)
    if gap > rule.max_gap or b.last_frame <= a.last_frame:
        return np.inf
    end, start = pa.state(pa.reliable, rule.window, True), pb.state(pb.reliable, rule.window, False)
    # one or two trusted centres are too little to place a fruit by (a sliver before the fruit enters)
    end = end if end is not None and end[2] >= rule.min_concurrent else None
    start = start if start is not None and start[2] >= rule.min_concurrent else None
    if end is not None and start is not None:
        (ca, sa, _), (cb, sb, _) = end, start
        if not abs(sa - sb) <= rule.size_tolerance * max(sa, sb):
            return np.inf
        gate = min(rule.gate_mm, 0.5 * max(sa, sb))
    else:
        # A fragment cut by the image edge in every frame has a centre biased towards the image, by up
        # to a radius, and no size to compare: join it only to a track right beside it in time.
        if end is None and start is None or gap > rule.max_gap_cut:
            return np.inf
        everything_a, everything_b = np.ones(len(pa.frames), bool), np.ones(len(pb.frames), bool)
        end = end or pa.state(everything_a, rule.window, True)
        start = start or pb.state(everything_b, rule.window, False)
        if end is None or start is None:
            return np.inf
        (ca, sa, _), (cb, sb, _) = end, start
        size = np.nanmax([sa, sb]) if np.isfinite([sa, sb]).any() else 0.0
        gate = rule.gate_mm + 0.5 * size
    distance = float(np.linalg.norm(ca - cb))
    return distance if distance <= gate else np.inf


def _placement(track: Track, path: CameraPath, placed: dict[int, _Placed] | None) -> _Placed:
    if placed is None:
        return _Placed.of(track, path)
    if id(track) not in placed:
        placed[id(track)] = _Placed.of(track, path)
    return placed[id(track)]


def concurrent_distance(a: _Placed, b: _Placed, rule: MergeRule) -> float:
    """How far apart two tracks seen in the same frames place their fruit in the row frame (mm); inf
    unless they are pieces of one fruit: the detector split it in two for a while, or found two colour
    patches of one fruit. In at least `min_concurrent` frames both were seen, their boxes touch in most
    of them, and their positions lie within `concurrent_gate` of the fruit's size (the centres of two
    fruit are at least a size apart; those of two pieces of one fruit about half of it)."""
    common, ia, ib = np.intersect1d(a.frames, b.frames, assume_unique=True, return_indices=True)
    if common.size < rule.min_concurrent:
        return np.inf
    boxes_a, boxes_b = a.xyxy[ia], b.xyxy[ib]
    extent = np.maximum(boxes_a[:, 2:] - boxes_a[:, :2], boxes_b[:, 2:] - boxes_b[:, :2]).max(axis=1)
    gaps = np.maximum(boxes_a[:, :2], boxes_b[:, :2]) - np.minimum(boxes_a[:, 2:], boxes_b[:, 2:])
    touch = (gaps <= 0.1 * extent[:, None]).all(axis=1)
    if touch.mean() < 0.8:
        return np.inf
    size = np.nanmedian(np.concatenate([a.size_mm[a.reliable], b.size_mm[b.reliable]])) if (
        np.isfinite(a.size_mm[a.reliable]).any() or np.isfinite(b.size_mm[b.reliable]).any()) else np.nan
    if not np.isfinite(size):
        return np.inf
    distance = float(np.median(np.linalg.norm(a.row_mm[ia] - b.row_mm[ib], axis=1)))
    return distance if distance <= rule.concurrent_gate * size else np.inf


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
    placed: dict[int, _Placed] = {}
    alive: list[Track] = list(merged)  # keeps every track object alive, so that id() keys stay unique
    distances: dict[tuple[int, int], float] = {}
    while len(merged) > 1:
        best, pair = np.inf, None
        for i, a in enumerate(merged):
            for j in range(i + 1, len(merged)):
                b = merged[j]
                if b.first_frame > a.last_frame + rule.max_gap:
                    break
                key = (id(a), id(b))
                if key not in distances:
                    distances[key] = fragment_distance(a, b, rule, path, placed)
                if distances[key] < best:
                    best, pair = distances[key], (i, j)
        if pair is None:
            break
        i, j = pair
        joined = _join(merged[i], merged[j])
        alive.append(joined)
        merged = sorted([t for k, t in enumerate(merged) if k not in pair] + [joined], key=lambda t: t.first_frame)
    return sorted(merged, key=lambda t: t.track_id)
