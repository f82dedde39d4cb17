"""The camera's path along a row, estimated from the fruit it tracked: every fruit stands still, so
when all of them shift by the same amount in the image the camera moved the other way.

Model (translation only, the camera keeps its orientation): a sighting of fruit t in frame f is at
c = W_t - P_f in the camera frame, where W_t is the fruit's position in the row frame and P_f the
camera's position. The row frame is the camera frame of the first frame with a tracked fruit (P = 0
there). All W and P are solved together by least squares over every reliable sighting (not cut by the
image edge, passing the shape test), a Huber reweighting keeping the odd wrong sighting or swinging
fruit from bending the path, and a small constant-velocity prior carrying the path through frames
without a fruit. Camera yaw and pitch are taken up as translation; on a row survey (fruit at much the
same distance, small rotations) that costs a few millimetres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.linalg import splu

from fieldsize.tracks import UNRELIABLE_CENTRE, Track

HUBER_MM = 5.0  # residuals beyond this are down-weighted; a sighting's centre is good to a few mm
SMOOTHNESS = 0.05  # weight of the constant-velocity prior relative to one sighting
STILLNESS = 1e-3
EXTRAPOLATE_FRAMES = 30


@dataclass(frozen=True)
class CameraPath:
    first_frame: int
    positions_mm: np.ndarray  # (n, 3): the camera's position in the row frame, frames first_frame...

    @classmethod
    def still(cls) -> CameraPath:
        return cls(0, np.zeros((1, 3)))

    def position(self, frames: np.ndarray | int) -> np.ndarray:
        """Camera positions at `frames`; beyond the frames known, at the velocity of the nearest end for
        up to EXTRAPOLATE_FRAMES frames (fragments seen only there), then held."""
        p, n = self.positions_mm, len(self.positions_mm)
        k = np.asarray(frames) - self.first_frame
        inside = p[np.clip(k, 0, n - 1)]
        if n < 2:
            return inside
        before = np.clip(k, -EXTRAPOLATE_FRAMES, 0)[..., None] * (p[1] - p[0])
        after = np.clip(k - (n - 1), 0, EXTRAPOLATE_FRAMES)[..., None] * (p[-1] - p[-2])
        return inside + before + after

    def to_row(self, frames: np.ndarray | int, centers_mm: np.ndarray) -> np.ndarray:
        """Camera-frame centres seen in `frames`, in the row frame."""
        return np.asarray(centers_mm, float) + self.position(frames)


def reliable_centres(track: Track) -> tuple[np.ndarray, np.ndarray]:
    """Frames and camera-frame centres of the sightings whose centre can be trusted."""
    kept = [s for s in track.sightings
            if not s.flags & UNRELIABLE_CENTRE and all(math.isfinite(v) for v in s.center_mm)]
    return np.array([s.frame for s in kept], np.int64), np.array([s.center_mm for s in kept], float).reshape(-1, 3)


def estimate_camera_path(tracks: list[Track], iterations: int = 4) -> CameraPath:
    """The camera path that best explains the reliable sightings of `tracks` (see the module docstring)."""
    observed = [reliable_centres(t) for t in tracks]
    observed = [(k, frames, centres) for k, (frames, centres) in enumerate(o for o in observed if len(o[0]))]
    if not observed:
        return CameraPath.still()
    first = int(min(frames.min() for _, frames, _ in observed))
    last = int(max(frames.max() for _, frames, _ in observed))
    n_frames, n_tracks = last - first + 1, len(observed)
    track_index = np.concatenate([np.full(len(f), k) for k, f, _ in observed])
    frame_index = np.concatenate([f for _, f, _ in observed]) - first
    centres = np.concatenate([c for _, _, c in observed])
    rows = len(centres)
    # unknowns: P_1..P_{n-1} (P_0 = 0 fixes the origin), then W_0..W_{n_tracks-1}; c = W_t - P_f
    moving = frame_index > 0
    data = coo_matrix(
        (np.concatenate([np.ones(rows), -np.ones(moving.sum())]),
         (np.concatenate([np.arange(rows), np.flatnonzero(moving)]),
          np.concatenate([n_frames - 1 + track_index, frame_index[moving] - 1]))),
        shape=(rows, n_frames - 1 + n_tracks),
    ).tocsr()
    prior = _second_differences(n_frames, n_tracks) * SMOOTHNESS
    # a whisper of "the camera stands still" keeps frames that nothing connects determined
    still = _first_differences(n_frames, n_tracks) * STILLNESS
    regularised = (prior.T @ prior + still.T @ still).tocsc()
    weights = np.ones(rows)
    entries_per_row = np.diff(data.indptr)
    for _ in range(iterations):
        # normal equations, solved directly: stretches that no track spans hang on the weak prior
        # alone, which iterative solvers are slow to get right
        weighted = data.copy()  # data.multiply(weights[:, None]), the same matrix without a detour through COO
        weighted.data = data.data * np.repeat(weights, entries_per_row)
        solution = splu((data.T @ weighted + regularised).tocsc()).solve(np.asarray(weighted.T @ centres))
        residuals = np.linalg.norm(data @ solution - centres, axis=1)
        weights = np.minimum(1.0, HUBER_MM / np.maximum(residuals, 1e-9))
    positions = np.vstack([np.zeros((1, 3)), solution[: n_frames - 1]])
    return CameraPath(first, positions)


def _second_differences(n_frames: int, n_tracks: int):
    """Rows P_{f-1} - 2 P_f + P_{f+1} (= 0 for a camera at constant velocity), with P_0 = 0 left out."""
    if n_frames < 3:
        return coo_matrix((0, n_frames - 1 + n_tracks))
    f = np.arange(1, n_frames - 1)
    cols = np.stack([f - 1, f, f + 1], axis=1) - 1  # column of P_k is k - 1
    vals = np.tile([1.0, -2.0, 1.0], (len(f), 1))
    row = np.repeat(np.arange(len(f)), 3)
    keep = cols.ravel() >= 0
    return coo_matrix((vals.ravel()[keep], (row[keep], cols.ravel()[keep])), shape=(len(f), n_frames - 1 + n_tracks))


def _first_differences(n_frames: int, n_tracks: int):
    """Rows P_f - P_{f-1}, with P_0 = 0 left out (none for a single frame: P_0 is the whole path)."""
    if n_frames < 2:
        return coo_matrix((0, n_frames - 1 + n_tracks))
    f = np.arange(1, n_frames)
    rows = np.concatenate([f - 1, f[1:] - 1])
    cols = np.concatenate([f - 1, f[1:] - 2])
    vals = np.concatenate([np.ones(len(f)), -np.ones(len(f) - 1)])
    return coo_matrix((vals, (rows, cols)), shape=(n_frames - 1, n_frames - 1 + n_tracks))
