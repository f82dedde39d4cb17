"""Joining fragments of one fruit's track (the iou-3d tracker's second pass).

A fruit loses its track when, for a while, it is hidden behind a leaf, merged with a neighbour into one
detection or cut by the image edge; the track that takes it over finds the fruit where the first left
it, in the row frame (the camera's motion, fieldsize.camera_motion), at the same size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fieldsize.camera_motion import CameraPath
from fieldsize.tracks import UNRELIABLE_CENTRE, Sighting, Track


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


_Pieces = tuple[np.ndarray, np.ndarray, float]  # concurrent_pieces: a's and b's sightings in frames both saw; size


@dataclass(frozen=True)
class _Located:
    """A track's located sightings as arrays, in the camera frame: all of `_Placed` that does not depend on
    the camera path, so it is built once per track (see `FragmentCache`)."""

    frames: np.ndarray  # (n,)
    centres_mm: np.ndarray  # (n, 3) in the camera frame of each sighting
    reliable: np.ndarray  # (n,) bool: not edge-cut, not shape-rejected
    size_mm: np.ndarray  # (n,) the larger of height and width; NaN where not sized
    xyxy: np.ndarray  # (n, 4)

    @classmethod
    def of(cls, track: Track) -> _Located:
        frames, centres, reliable, sizes, boxes = [], [], [], [], []
        for s in track.sightings:
            if not all(math.isfinite(v) for v in s.center_mm):
                continue
            frames.append(s.frame)
            centres.append(s.center_mm)
            reliable.append(not s.flags & UNRELIABLE_CENTRE)
            sizes.append(max(s.height_mm, s.width_mm))
            boxes.append(s.xyxy)
        return cls(np.array(frames, np.int64), np.array(centres, float).reshape(-1, 3), np.array(reliable, bool),
                   np.array(sizes, float), np.array(boxes, float).reshape(-1, 4))


@dataclass(frozen=True)
class _Placed:
    """A track's located sightings in the row frame, as arrays (placed once per track per merge)."""

    frames: np.ndarray  # (n,)
    row_mm: np.ndarray  # (n, 3)
    reliable: np.ndarray  # (n,) bool: not edge-cut, not shape-rejected
    size_mm: np.ndarray  # (n,) the larger of height and width; NaN where not sized
    xyxy: np.ndarray  # (n, 4)
    located: _Located | None = field(default=None, repr=False, compare=False)  # what was placed
    _states: dict = field(default_factory=dict, repr=False, compare=False)  # reliable_state's, by its arguments

    @classmethod
    def of(cls, track: Track, path: CameraPath, cache: FragmentCache | None = None) -> _Placed:
        located = cache.located(track) if cache is not None else _Located.of(track)
        frames = located.frames
        row = path.to_row(frames, located.centres_mm) if len(frames) else located.centres_mm
        return cls(frames, row, located.reliable, located.size_mm, located.xyxy, located)

    def reliable_state(self, window: int, at_end: bool) -> tuple[np.ndarray, float, int] | None:
        """`state` of the reliable sightings, worked out once per placement (a track meets many others)."""
        key = (window, at_end)
        if key not in self._states:
            self._states[key] = self.state(self.reliable, window, at_end)
        return self._states[key]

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
                      placed: dict[int, _Placed] | None = None, cache: FragmentCache | None = None) -> float:
    """How far apart the fruit of `a` and of the later-starting `b` are in the row frame (mm), each placed
    by its `window` sightings nearest the other; inf when they cannot be one fruit: too far apart in time,
    overlapping too long, of other size, or farther apart than the gate (or than half the fruit: two
    fruit cannot be closer than that). Tracks that share more than `max_overlap` frames are compared by
    `concurrent_distance`."""
    pa, pb = _placement(a, path, placed, cache), _placement(b, path, placed, cache)
    gap = b.first_frame - a.last_frame
    if gap < -rule.max_overlap:
        return concurrent_distance(pa, pb, rule, cache)
    if gap > rule.max_gap or b.last_frame <= a.last_frame:
        return np.inf
    end, start = pa.reliable_state(rule.window, True), pb.reliable_state(rule.window, False)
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


def _placement(track: Track, path: CameraPath, placed: dict[int, _Placed] | None,
               cache: FragmentCache | None = None) -> _Placed:
    if placed is None:
        return _Placed.of(track, path, cache)
    if id(track) not in placed:
        placed[id(track)] = _Placed.of(track, path, cache)
    return placed[id(track)]


class FragmentCache:
    """What `merge_fragments` keeps from one call to the next (the fruit stage joins every track so far at
    every table): a track whose sightings are the very objects they were at the last call (same id, same
    joined fragments) keeps its arrays, and only their row-frame positions, which depend on the call's
    camera path, are worked out again. The same joins as without it (tests/test_fragment_cache.py)."""

    def __init__(self) -> None:
        self._located: dict[tuple[int, tuple[int, ...]], tuple[tuple[Sighting, ...], _Located]] = {}
        self._used: dict[tuple[int, tuple[int, ...]], tuple[tuple[Sighting, ...], _Located]] = {}
        # concurrent_pieces by the ids of the two _Located, which the entry keeps alive (no id is reused)
        self._pieces: dict[tuple[int, int], tuple[_Located, _Located, MergeRule, _Pieces | None]] = {}
        self._pieces_used: dict[tuple[int, int], tuple[_Located, _Located, MergeRule, _Pieces | None]] = {}

    def located(self, track: Track) -> _Located:
        key = (track.track_id, track.merged_ids)
        entry = self._used.get(key) or self._located.get(key)
        if entry is None or not _unchanged(entry[0], track.sightings):
            entry = (tuple(track.sightings), _Located.of(track))
        self._used[key] = entry
        return entry[1]

    def pieces(self, a: _Located, b: _Located, rule: MergeRule) -> _Pieces | None:
        """`concurrent_pieces` of `a` and `b`, worked out once while both stay unchanged."""
        key = (id(a), id(b))
        entry = self._pieces_used.get(key) or self._pieces.get(key)
        if entry is None or entry[0] is not a or entry[1] is not b or entry[2] != rule:
            entry = (a, b, rule, concurrent_pieces(a, b, rule))
        self._pieces_used[key] = entry
        return entry[3]

    def forget_unused(self) -> None:
        """Keep only what the call now ending used (tracks joined into others, or gone, are forgotten)."""
        self._located, self._used = self._used, {}
        self._pieces, self._pieces_used = self._pieces_used, {}


def _unchanged(before: tuple[Sighting, ...], now: list[Sighting]) -> bool:
    # identity, not equality: the cache holds the sightings it kept, so no id can be reused meanwhile
    return len(before) == len(now) and all(a is b for a, b in zip(before, now))


def concurrent_distance(a: _Placed, b: _Placed, rule: MergeRule, cache: FragmentCache | None = None) -> float:
    """How far apart two tracks seen in the same frames place their fruit in the row frame (mm); inf
    unless they are pieces of one fruit: the detector split it in two for a while, or found two colour
    patches of one fruit. In at least `min_concurrent` frames both were seen, their boxes touch in most
    of them, and their positions lie within `concurrent_gate` of the fruit's size (the centres of two
    fruit are at least a size apart; those of two pieces of one fruit about half of it)."""
    if cache is not None and a.located is not None and b.located is not None:
        pieces = cache.pieces(a.located, b.located, rule)
    else:
        pieces = concurrent_pieces(a, b, rule)
    if pieces is None:
        return np.inf
    ia, ib, size = pieces
    distance = float(np.median(np.linalg.norm(a.row_mm[ia] - b.row_mm[ib], axis=1)))
    return distance if distance <= rule.concurrent_gate * size else np.inf


def concurrent_pieces(a: _Placed | _Located, b: _Placed | _Located, rule: MergeRule) -> _Pieces | None:
    """The part of `concurrent_distance` that does not depend on the camera path: the sightings of `a`
    and of `b` in the frames both were seen in, and the fruit's size; None where they cannot be pieces of
    one fruit whatever the path."""
    common, ia, ib = np.intersect1d(a.frames, b.frames, assume_unique=True, return_indices=True)
    if common.size < rule.min_concurrent:
        return None
    boxes_a, boxes_b = a.xyxy[ia], b.xyxy[ib]
    extent = np.maximum(boxes_a[:, 2:] - boxes_a[:, :2], boxes_b[:, 2:] - boxes_b[:, :2]).max(axis=1)
    gaps = np.maximum(boxes_a[:, :2], boxes_b[:, :2]) - np.minimum(boxes_a[:, 2:], boxes_b[:, 2:])
    touch = (gaps <= 0.1 * extent[:, None]).all(axis=1)
    if touch.mean() < 0.8:
        return None
    size = np.nanmedian(np.concatenate([a.size_mm[a.reliable], b.size_mm[b.reliable]])) if (
        np.isfinite(a.size_mm[a.reliable]).any() or np.isfinite(b.size_mm[b.reliable]).any()) else np.nan
    if not np.isfinite(size):
        return None
    return ia, ib, size


def _join(a: Track, b: Track) -> Track:
    frames = {s.frame: s for s in a.sightings}
    for s in b.sightings:  # in a frame both saw, a centre the detector trusted wins
        if s.frame not in frames or (frames[s.frame].flags & UNRELIABLE_CENTRE and not s.flags & UNRELIABLE_CENTRE):
            frames[s.frame] = s
    return Track(a.track_id, [frames[f] for f in sorted(frames)], (*a.merged_ids, b.track_id, *b.merged_ids))


def merge_fragments(tracks: list[Track], rule: MergeRule, path: CameraPath,
                    cache: FragmentCache | None = None) -> list[Track]:
    """Join tracks that are pieces of one fruit's track, closest pair first.

    A fruit loses its track when, for a while, it is hidden behind a leaf, merged with a neighbour into
    one detection or cut by the image edge; the track that takes it over finds the fruit where the first
    left it, in the row frame (`path`: the camera's motion, fieldsize.camera_motion), at the same size.
    Two tracks are joined when the later one starts at most `max_gap` frames after the earlier ends (or
    overlaps it by at most `max_overlap`), their row-frame positions lie within `gate_mm` and their sizes
    differ by at most `size_tolerance`. A `cache` kept from one call to the next (`FragmentCache`) spares
    building again the arrays of the tracks that did not change.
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
                    distances[key] = fragment_distance(a, b, rule, path, placed, cache)
                if distances[key] < best:
                    best, pair = distances[key], (i, j)
        if pair is None:
            break
        i, j = pair
        joined = _join(merged[i], merged[j])
        alive.append(joined)
        merged = sorted([t for k, t in enumerate(merged) if k not in pair] + [joined], key=lambda t: t.first_frame)
    if cache is not None:
        cache.forget_unused()
    return sorted(merged, key=lambda t: t.track_id)
