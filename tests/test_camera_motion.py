"""The camera's path from the fruit it tracked, and fruit positions in the row frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fieldsize.camera_motion import CameraPath, estimate_camera_path
from fieldsize.fusion import FusionOptions, fuse_all
from fieldsize.tracks import Sighting, Track
from fieldsize.types import Flag


def camera_positions(frames: int) -> np.ndarray:
    """A camera that speeds up from 6 to 14 mm per frame along x, bobbing 5 mm in y."""
    f = np.arange(frames)
    x = 6.0 * f + 4.0 * f**2 / frames
    return np.stack([x, 5.0 * np.sin(2 * np.pi * f / 40), np.zeros(frames)], axis=1)


def sighted(track_id: int, fruit_mm: np.ndarray, frames: range | list[int], camera: np.ndarray, rng, noise_mm: float = 1.5,
            flags: int = 0) -> Track:
    return Track(track_id, [
        Sighting(f, "tomato", 0.9, tuple(fruit_mm - camera[f] + rng.normal(0, noise_mm, 3)), 60.0, 60.0, math.nan,
                 1.0, flags, 600.0)
        for f in frames
    ])


def test_the_path_follows_a_camera_that_speeds_up_and_crosses_a_stretch_without_fruit():
    rng = np.random.default_rng(3)
    camera = camera_positions(200)
    fruit = [np.array([x, rng.uniform(-200, 200), rng.uniform(600, 750)]) for x in np.arange(0, 2200, 180)]
    tracks = []
    for k, w in enumerate(fruit):
        seen = [f for f in range(200) if abs(w[0] - camera[f, 0]) < 300 and not 90 <= f < 110]  # none in 90-109
        if len(seen) >= 3:
            tracks.append(sighted(k, w, seen, camera, rng))
    path = estimate_camera_path(tracks)
    first = path.first_frame
    truth = camera - camera[first]
    error = np.linalg.norm(path.position(np.arange(200)) - truth, axis=1)[first:]
    seen = np.r_[first:90, 110:200] - first
    assert np.sqrt(np.mean(error[seen] ** 2)) < 2.5 and error[seen].max() < 6.0
    assert error.max() < 15.0  # across the 20 frames without fruit the bob of the camera is interpolated away
    # a swinging fruit and fruit cut by the edge do not bend it
    swinging = Track(99, [
        Sighting(f, "tomato", 0.9, tuple(np.array([500.0 + 80 * np.sin(f / 3), 0, 700]) - camera[f]), 60.0, 60.0,
                 math.nan, 1.0, 0, 600.0) for f in range(20, 60)
    ])
    cut = sighted(98, np.array([300.0, 0, 700]), range(0, 40), camera + 40.0, rng, flags=int(Flag.EDGE_CUT))
    disturbed = estimate_camera_path([*tracks, swinging, cut])
    assert np.abs(disturbed.position(np.arange(first, 200)) - path.position(np.arange(first, 200))).max() < 3.0


def test_fused_fruit_have_row_positions_where_they_hang():
    rng = np.random.default_rng(5)
    camera = camera_positions(120)
    fruit = {k: np.array([150.0 * k, 40.0 * (-1) ** k, 700.0]) for k in range(8)}
    tracks = [sighted(k, w, range(max(0, 10 * k - 10), min(120, 10 * k + 30)), camera, rng) for k, w in fruit.items()]
    fruits = fuse_all(tracks, FusionOptions(), estimate_camera_path(tracks))
    origin = camera[min(t.first_frame for t in tracks)]
    for f in fruits:
        assert np.asarray(f.row_center_mm) == pytest.approx(fruit[f.fruit_id] - origin, abs=3.0)


def test_nothing_tracked_is_a_camera_standing_still():
    path = estimate_camera_path([])
    assert np.all(path.position(np.array([0, 50])) == 0)
    only_cut = Track(0, [Sighting(f, "tomato", 0.9, (0.0, 0.0, 700.0), 60.0, 60.0, math.nan, 1.0, int(Flag.EDGE_CUT),
                                  600.0) for f in range(5)])
    assert np.all(estimate_camera_path([only_cut]).positions_mm == 0)


def test_the_path_is_extrapolated_a_little_beyond_the_frames_it_knows():
    path = CameraPath(10, np.array([[0.0, 0, 0], [5.0, 0, 0], [10.0, 0, 0]]))
    assert path.position(np.array([10, 12, 14, 8]))[:, 0] == pytest.approx([0.0, 10.0, 20.0, -10.0])
    assert path.position(1000)[0] == pytest.approx(10.0 + 5.0 * 30)  # held after EXTRAPOLATE_FRAMES
