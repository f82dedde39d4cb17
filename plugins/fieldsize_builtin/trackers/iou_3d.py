"""`iou-3d`: ByteTrack-style association of boxes, gated by the fruit's 3D position.

Each track predicts its box centre (and its 3D centre) with a constant-velocity model. Confident
detections are matched first (Hungarian assignment on box IoU), the remaining tracks then take the
less confident ones. A match is refused when the measured 3D centre lies farther from the track's
predicted one than max(gate_min_mm, gate_radius_factor * the track's radius), so a fruit behind
another whose box overlaps is not swapped in. Centres of detections cut by the image edge or failing
the shape test (often two fruit in one box) are biased, so they neither move a track's 3D state nor
face the gate. A track is confirmed (reported) after `min_hits`
sightings and ends after `max_misses` frames in a row without one; a track that is still unconfirmed
ends at its first miss (noise seldom comes back to the same place), unless the detector merged it with a
neighbour in that frame: its box then lies inside a larger detection that another track took, one the
depth check judged to be fruit, and it may stay hidden so for `tentative_max_misses` frames. The fruit stage then has the reported tracks joined where two are fragments of
one fruit (`join`, with fieldsize_builtin.trackers._fragments: the later finds the fruit where the
earlier left it, in the row frame of the camera path the fruit stage estimated, soon after, at its size).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dataclasses import dataclass, field

import numpy as np
from pydantic import Field
from scipy.optimize import linear_sum_assignment

from fieldsize.geometry import box_iou
from fieldsize.protocols import PluginConfig
from fieldsize.tracks import UNRELIABLE_CENTRE, Sighting, Track, sightings
from fieldsize.types import Flag, FrameResult
from fieldsize_builtin.trackers._fragments import FragmentCache, MergeRule, merge_fragments

if TYPE_CHECKING:
    from fieldsize.camera_motion import CameraPath

_REFUSED = 1e6
UNJUDGED_OR_NOT_FRUIT = int(Flag.NOT_FRUIT | Flag.DEPTH_UNCHECKED)


@dataclass
class _State:
    track: Track
    box: np.ndarray  # (4,) xyxy of the last sighting
    velocity_px: np.ndarray = field(default_factory=lambda: np.zeros(2))  # box centre, px per frame
    center_mm: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))  # last located 3D centre
    center_frame: int = -1  # frame of center_mm
    velocity_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))  # mm per frame
    radius_mm: float = np.nan
    hits: int = 1
    misses: int = 0

    @property
    def last_frame(self) -> int:
        return self.track.last_frame

    def predicted_box(self, frame: int) -> np.ndarray:
        shift = self.velocity_px * (frame - self.last_frame)
        return self.box + np.concatenate([shift, shift])

    def predicted_center(self, frame: int) -> np.ndarray:
        return self.center_mm + self.velocity_mm * (frame - self.center_frame)


MERGED_COVER = 0.7  # share of a track's box that a detection covers for the track to be hidden in it
MERGED_GROWTH = 1.5  # how much larger than the track's box that detection is: it holds more than this fruit
MERGED_APART = 0.5  # the track that took it was expected over at most this share of the track's box: a neighbour


def _covered(box: np.ndarray, by: np.ndarray) -> float:
    """The share of `box` that `by` covers."""
    area = max(float((box[2] - box[0]) * (box[3] - box[1])), 1e-9)
    inside = max(min(box[2], by[2]) - max(box[0], by[0]), 0.0) * max(min(box[3], by[3]) - max(box[1], by[1]), 0.0)
    return inside / area


def _hidden_in_merged(box: np.ndarray, xyxy: np.ndarray, ids: np.ndarray, seen: list[Sighting],
                      before: dict[int, np.ndarray]) -> bool:
    """Whether `box` lies inside a larger detection that a track took this frame, one the depth check (where
    the profile has one) judged to be fruit, and that track was expected beside `box`, not over it: the
    fruit there was merged with its neighbour, not lost. (A piece of a fruit inside its own fruit's box is
    a fragment that joined its whole again: it ends, as any other miss.)"""
    area = max(float((box[2] - box[0]) * (box[3] - box[1])), 1e-9)
    for d in np.flatnonzero(ids >= 0):
        if seen[d].flags & UNJUDGED_OR_NOT_FRUIT:
            continue
        x1, y1, x2, y2 = xyxy[d]
        taker = before.get(int(ids[d]))
        if taker is not None and _covered(box, taker) >= MERGED_APART:
            continue
        if _covered(box, xyxy[d]) >= MERGED_COVER and (x2 - x1) * (y2 - y1) >= MERGED_GROWTH * area:
            return True
    return False


class Iou3dTracker:
    class Config(PluginConfig):
        high_confidence: float = Field(
            0.5, ge=0, le=1, description="Detections at least this confident are matched first and may start tracks."
        )
        low_confidence: float = Field(
            0.1, ge=0, le=1, description="Less confident detections are ignored; those between the two only extend tracks."
        )
        min_iou: float = Field(0.2, gt=0, le=1, description="Smallest IoU of a predicted and a detected box to match them.")
        gate_min_mm: float = Field(30.0, gt=0, description="3D gate: the smallest allowed distance of measured to predicted centre.")
        gate_radius_factor: float = Field(
            1.0, ge=0, description="3D gate: the allowed distance in fruit radii, when larger than gate_min_mm."
        )
        min_hits: int = Field(5, ge=1, description="Sightings before a track is confirmed (counted as a fruit).")
        max_misses: int = Field(5, ge=0, description="Frames in a row without a sighting after which a track ends.")
        tentative_max_misses: int = Field(
            1, ge=0, description="Frames in a row a track not yet confirmed may stay hidden in a larger detection "
            "that another track took (the detector merged two touching fruit) before it ends; otherwise it ends "
            "at its first miss.",
        )
        smoothing: float = Field(
            0.5, gt=0, le=1, description="Weight of the newest motion in the velocity estimate (1: last step only)."
        )
        merge_fragments: bool = Field(True, description="Join tracks that are fragments of one fruit's track.")
        merge_max_gap: int = Field(
            60, ge=0, description="Fragments: most frames between the end of one and the start of the next (a fruit hidden "
            "behind a leaf for a while)."
        )
        merge_max_gap_cut: int = Field(
            10, ge=0, description="Fragments: most frames between a fragment cut by the image edge in every frame and "
            "the track it belongs to."
        )
        merge_max_overlap: int = Field(8, ge=0, description="Fragments: most frames both may share.")
        merge_gate_mm: float = Field(
            40.0, gt=0, description="Fragments: largest distance of their positions in the row frame (the camera's "
            "motion estimated from the tracked fruit); never more than half the fruit's size."
        )
        merge_size_tolerance: float = Field(0.25, ge=0, description="Fragments: largest relative difference of their sizes.")
        merge_window: int = Field(10, ge=2, description="Fragments: sightings at each end that give position and size.")
        merge_concurrent_gate: float = Field(
            0.5, ge=0, le=1,
            description="Pieces of one fruit seen in the same frames (the detector split it): largest distance "
            "of their row-frame positions, as a fraction of the fruit's size; 0 never joins them.",
        )

    def __init__(self, config: Config) -> None:
        self.config = config
        self._active: list[_State] = []
        self._ended: list[Track] = []
        self._next_id = 0
        self._frames = 0  # frames seen: a single frame (a photo) confirms every track it started
        self._fragments = FragmentCache()  # arrays of the tracks unchanged since the last join

    def update(self, result: FrameResult) -> np.ndarray:
        frame = result.frame.index
        self._frames += 1
        det = result.detections
        seen = sightings(result)
        ids = np.full(len(det), -1, dtype=np.int64)
        confidence = det.confidence
        high = np.flatnonzero(confidence >= self.config.high_confidence)
        low = np.flatnonzero((confidence < self.config.high_confidence) & (confidence >= self.config.low_confidence))
        matched_tracks: set[int] = set()
        before = {s.track.track_id: s.predicted_box(frame) for s in self._active}  # where each track was expected
        for candidates in (high, low):
            free = [t for t in range(len(self._active)) if t not in matched_tracks]
            for t, d in self._associate(free, candidates, det.xyxy, seen, frame):
                self._extend(self._active[t], det.xyxy[d], seen[d])
                ids[d] = self._active[t].track.track_id
                matched_tracks.add(t)
        survivors = []
        for t, state in enumerate(self._active):
            if t not in matched_tracks:
                state.misses += 1
                if state.hits < self.config.min_hits:
                    hidden = _hidden_in_merged(state.predicted_box(frame), det.xyxy, ids, seen, before)
                    if not hidden or state.misses > self.config.tentative_max_misses:
                        continue
                elif state.misses > self.config.max_misses:
                    self._ended.append(state.track)
                    continue
            survivors.append(state)
        self._active = survivors
        for d in high:
            if ids[d] < 0:
                self._active.append(self._start(det.xyxy[d], seen[d]))
                ids[d] = self._active[-1].track.track_id
        return ids

    def _associate(
        self, tracks: list[int], dets: np.ndarray, xyxy: np.ndarray, seen: list[Sighting], frame: int
    ) -> list[tuple[int, int]]:
        if not tracks or not len(dets):
            return []
        states = [self._active[t] for t in tracks]
        predicted = np.stack([s.predicted_box(frame) for s in states])
        iou = box_iou(predicted, xyxy[dets])
        cost = 1.0 - iou
        cost[iou < self.config.min_iou] = _REFUSED
        measured = np.array(
            [seen[d].center_mm if not seen[d].flags & UNRELIABLE_CENTRE else (np.nan,) * 3 for d in dets]
        )
        for row, state in enumerate(states):
            if state.center_frame < 0:
                continue
            distance = np.linalg.norm(measured - state.predicted_center(frame), axis=1)
            gate = max(self.config.gate_min_mm, self.config.gate_radius_factor * state.radius_mm) if np.isfinite(
                state.radius_mm
            ) else self.config.gate_min_mm
            cost[row, np.isfinite(distance) & (distance > gate)] = _REFUSED
        rows, cols = linear_sum_assignment(cost)
        return [(tracks[r], int(dets[c])) for r, c in zip(rows, cols) if cost[r, c] < _REFUSED]

    def _start(self, box: np.ndarray, sighting: Sighting) -> _State:
        state = _State(Track(self._next_id, [sighting]), box.copy())
        self._next_id += 1
        self._locate(state, sighting)
        return state

    def _extend(self, state: _State, box: np.ndarray, sighting: Sighting) -> None:
        a = self.config.smoothing
        step = max(sighting.frame - state.last_frame, 1)
        centre = (box[:2] + box[2:]) / 2
        previous = (state.box[:2] + state.box[2:]) / 2
        motion = (centre - previous) / step
        state.velocity_px = motion if state.hits == 1 else a * motion + (1 - a) * state.velocity_px
        state.box = box.copy()
        state.track.sightings.append(sighting)
        state.hits += 1
        state.misses = 0
        self._locate(state, sighting)

    def _locate(self, state: _State, sighting: Sighting) -> None:
        centre = np.asarray(sighting.center_mm)
        if not np.all(np.isfinite(centre)) or sighting.flags & UNRELIABLE_CENTRE:
            return
        if state.center_frame >= 0:
            a = self.config.smoothing
            motion = (centre - state.center_mm) / max(sighting.frame - state.center_frame, 1)
            state.velocity_mm = a * motion + (1 - a) * state.velocity_mm
        state.center_mm, state.center_frame = centre, sighting.frame
        size = np.nanmax([sighting.height_mm, sighting.width_mm]) if np.isfinite(
            [sighting.height_mm, sighting.width_mm]
        ).any() else np.nan
        if np.isfinite(size):
            radius = size / 2
            state.radius_mm = radius if not np.isfinite(state.radius_mm) else 0.8 * state.radius_mm + 0.2 * radius

    def tracks(self) -> list[Track]:
        return self._confirmed(self.config.min_hits)

    def _confirmed(self, min_hits: int) -> list[Track]:
        confirmed = [s.track for s in self._active if s.hits >= min_hits]
        return sorted(self._ended + confirmed, key=lambda t: t.track_id)

    def join(self, tracks: list[Track], path: CameraPath) -> list[Track]:
        if not self.config.merge_fragments:
            return tracks
        c = self.config
        rule = MergeRule(c.merge_max_gap, c.merge_max_overlap, c.merge_gate_mm, c.merge_size_tolerance, c.merge_window,
                         c.merge_max_gap_cut, c.merge_concurrent_gate)
        return merge_fragments(tracks, rule, path, self._fragments)

    def finish(self) -> list[Track]:
        # a single frame (a photo) could never confirm a track: there every detection started one is a fruit
        found = self._confirmed(1 if self._frames == 1 else self.config.min_hits)
        self._ended, self._active = found, []
        return found
