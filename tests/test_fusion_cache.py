"""The fruit stage's incremental fusion (fusion.FusionCache) gives the very numbers of fusing afresh."""

from __future__ import annotations

import math

import numpy as np
from scipy import stats as scipy_stats

from fieldsize.camera_motion import CameraPath, estimate_camera_path
from fieldsize.fusion import FusionCache, fuse_all, t_quantile_975
from fieldsize.fusion_options import FusionOptions
from fieldsize.tracks import Sighting, Track
from fieldsize.types import Flag


def noisy_sighting(rng: np.random.Generator, track_id: int, frame: int) -> Sighting:
    flags = int(Flag.OCCLUDED) if rng.random() < 0.2 else 0
    return Sighting(
        frame, "tomato", 0.9, (100.0 * track_id - 8.0 * frame + rng.normal(0, 2), rng.normal(0, 2), 600.0 + rng.normal(0, 5)),
        60.0 + rng.normal(0, 3), 55.0 + rng.normal(0, 3), 100.0 + rng.normal(0, 5), float(rng.uniform(0.5, 1.0)),
        flags, 600.0, outline_visible=float(rng.uniform(0.5, 1.0)),
    )


def same(a, b) -> bool:
    return repr(a) == repr(b)  # floats repr exactly, and NaN equals NaN here


def test_cached_fusion_equals_fusing_every_track_again_as_tracks_grow_join_and_vanish():
    rng = np.random.default_rng(3)
    options = FusionOptions()
    tracks = [Track(k, []) for k in range(4)]
    cache = FusionCache()
    reused = 0
    for frame in range(40):
        for track in tracks[: 2 + frame // 10]:
            if rng.random() < 0.6:
                track.sightings.append(noisy_sighting(rng, track.track_id, frame))
        table = [t for t in tracks if t.sightings]
        if frame == 25:  # a joined track: the same id, other sightings
            joined = Track(0, sorted(tracks[0].sightings + tracks[1].sightings, key=lambda s: s.frame), (1,))
            table = [joined] + [t for t in table if t.track_id not in (0, 1)]
        path = estimate_camera_path(table)
        before = {t.track_id: len(t.sightings) for t in table}
        fresh, cached = fuse_all(table, options, path), cache.fuse_all(table, options, path)
        assert len(fresh) == len(cached)
        for a, b in zip(fresh, cached):
            assert same(a, b)
        reused += sum(1 for t in table if before[t.track_id] == len(t.sightings))
    assert reused  # the cache had tracks to reuse (unchanged since the table before)


def test_a_cached_fruit_is_placed_on_each_new_camera_path():
    rng = np.random.default_rng(5)
    track = Track(0, [noisy_sighting(rng, 0, f) for f in range(10)])
    cache, options = FusionCache(), FusionOptions()
    still = cache.fuse_all([track], options, CameraPath.still())[0]
    moved = cache.fuse_all([track], options, CameraPath(0, np.arange(30.0).reshape(10, 3)))[0]
    assert still.center_mm == moved.center_mm
    assert not math.isclose(still.row_center_mm[0], moved.row_center_mm[0])
    assert same(moved, fuse_all([track], options, CameraPath(0, np.arange(30.0).reshape(10, 3)))[0])


def test_other_options_fuse_again():
    rng = np.random.default_rng(7)
    track = Track(0, [noisy_sighting(rng, 0, f) for f in range(3)])
    cache = FusionCache()
    assert not cache.fuse_all([track], FusionOptions(min_sightings=5), CameraPath.still())[0].sized
    assert cache.fuse_all([track], FusionOptions(min_sightings=1), CameraPath.still())[0].sized


def test_the_t_quantile_is_scipy_stats_one_bit_for_bit():
    for df in [2.0, 2.5, 3.0, 7.3, 19.99, 40.0, 123.4, 1e4]:
        assert t_quantile_975(df) == scipy_stats.t.ppf(0.975, df)
