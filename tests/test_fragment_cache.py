"""Joining fragments with a cache kept from table to table (trackers._fragments.FragmentCache) joins the very
tracks that joining afresh does, while tracks grow, join and vanish and the camera path changes."""

from __future__ import annotations

import math

import numpy as np

from fieldsize.camera_motion import CameraPath, estimate_camera_path
from fieldsize.tracks import Sighting, Track
from fieldsize.types import Flag
from fieldsize_builtin.trackers._fragments import FragmentCache, MergeRule, fragment_distance, merge_fragments

RULE = MergeRule(max_gap=10, max_overlap=8, gate_mm=40.0, size_tolerance=0.25, window=10, max_gap_cut=10)
CUT = int(Flag.EDGE_CUT)


def sighting(rng: np.random.Generator, frame: int, x0: float, size: float = 60.0, flags: int = 0) -> Sighting:
    # The camera pans: a fruit's centre moves -8 mm per frame in x; at 600 mm and f = 600 px, 1 px per mm.
    x = x0 - 8.0 * frame + rng.normal(0, 1.5)
    half = size / 2
    return Sighting(frame, "tomato", 0.9, (x, rng.normal(0, 1.5), 600.0 + rng.normal(0, 2)), size, size, math.nan,
                    1.0, flags, 600.0, xyxy=(320 + x - half, 240 - half, 320 + x + half, 240 + half))


# (track id, frames, x0, size, flags): fruit at 400 mm lost behind a leaf (0, 1); fruit at 700 mm split in
# two by the detector for a while (2, 3); fruit at 1000 mm leaving the image, cut by its edge (4, 5);
# a neighbour 60 mm from the first fruit's position (6) and a long track that gives the motion (7).
TRACKS = [
    (0, range(0, 20), 400.0, 60.0, 0), (1, range(25, 50), 400.0, 60.0, 0),
    (2, range(0, 60), 700.0, 60.0, 0), (3, range(10, 30), 715.0, 30.0, 0),
    (4, range(30, 50), 1000.0, 60.0, 0), (5, range(50, 56), 1020.0, 35.0, CUT),
    (6, range(22, 40), 460.0, 60.0, 0), (7, range(0, 80), 1200.0, 60.0, 0),
]


def joins(tracks: list[Track]) -> list[tuple[int, tuple[int, ...], list[int]]]:
    return [(t.track_id, t.merged_ids, [id(s) for s in t.sightings]) for t in tracks]


def test_cached_joins_equal_joining_afresh_at_every_table_of_a_growing_survey():
    rng = np.random.default_rng(11)
    seen = {k: [sighting(rng, f, x0, size, flags) for f in frames] for k, frames, x0, size, flags in TRACKS}
    tracks = {k: Track(k, []) for k in seen}
    cache = FragmentCache()
    paths = []
    for frame in range(80):
        for k, track in tracks.items():  # the tracker appends to each track's own list, as iou-3d does
            track.sightings.extend(s for s in seen[k] if s.frame == frame)
        if frame % 5:
            continue
        table = [t for t in tracks.values() if t.sightings]
        path = estimate_camera_path(table)
        paths.append(path)
        assert joins(merge_fragments(table, RULE, path, cache)) == joins(merge_fragments(table, RULE, path))
    final = merge_fragments(list(tracks.values()), RULE, paths[-1], cache)
    assert {t.track_id: t.merged_ids for t in final} == {0: (1,), 2: (3,), 4: (5,), 6: (), 7: ()}
    assert not np.array_equal(paths[-2].positions_mm, paths[-1].positions_mm[: len(paths[-2].positions_mm)])


def test_a_track_keeps_its_arrays_while_its_sightings_are_the_same_objects():
    rng = np.random.default_rng(2)
    track = Track(0, [sighting(rng, f, 400.0) for f in range(10)])
    cache = FragmentCache()
    arrays = cache.located(track)
    assert cache.located(Track(0, list(track.sightings))) is arrays  # another list, the same sightings
    track.sightings.append(sighting(rng, 10, 400.0))
    grown = cache.located(track)
    assert grown is not arrays and len(grown.frames) == 11
    copied = [Sighting(**s.fields()) for s in track.sightings]  # equal sightings, other objects: built again
    assert cache.located(Track(0, copied)) is not grown
    assert cache.located(Track(0, track.sightings, (3,))) is not grown  # a joined track of the same id
    cache.forget_unused()
    assert cache.located(Track(0, track.sightings, (3,))) is cache.located(Track(0, track.sightings, (3,)))
    cache.forget_unused()
    cache.forget_unused()  # a call that did not use it: forgotten
    assert cache.located(Track(0, track.sightings, (3,))) is not grown


def test_cached_arrays_are_placed_on_each_new_camera_path():
    rng = np.random.default_rng(4)
    first = Track(0, [sighting(rng, f, 400.0) for f in range(0, 20)])
    second = Track(1, [sighting(rng, f, 400.0) for f in range(25, 45)])
    cache = FragmentCache()
    true_path = estimate_camera_path([first, second, Track(2, [sighting(rng, f, 900.0) for f in range(45)])])
    wrong_path = CameraPath(0, np.zeros((45, 3)))  # a still camera: the fruit has moved 200 mm meanwhile
    for path in (true_path, wrong_path, true_path):
        assert fragment_distance(first, second, RULE, path, cache=cache) == fragment_distance(first, second, RULE, path)
    assert fragment_distance(first, second, RULE, true_path, cache=cache) < RULE.gate_mm
    assert fragment_distance(first, second, RULE, wrong_path, cache=cache) == math.inf


def test_each_pair_of_pieces_and_each_end_of_a_track_is_judged_by_its_own_sightings():
    rng = np.random.default_rng(6)

    def track(k: int, frames: range, x0: float, size: float = 60.0) -> Track:
        return Track(k, [sighting(rng, f, x0, size) for f in frames])

    # Two fruit split in two for the same frames, their pieces touching: those of the larger one lie 15 mm
    # apart, within half its size; those of the smaller one 25 mm apart, more than half its size.
    split = [track(0, range(0, 30), 400.0), track(1, range(5, 25), 415.0, 30.0)]
    small = [track(2, range(0, 30), 900.0, 40.0), track(3, range(5, 25), 925.0, 20.0)]
    # a fruit seen at 60 mm, then by a track that ends seeing it at 90 mm, then at 90 mm
    growing = track(5, range(32, 52), 1500.0)
    growing.sightings[10:] = [sighting(rng, s.frame, 1500.0, 90.0) for s in growing.sightings[10:]]
    before, after = track(4, range(10, 30), 1500.0), track(6, range(54, 70), 1500.0, 90.0)
    tracks = split + small + [before, growing, after]
    cache = FragmentCache()
    path = estimate_camera_path(tracks)
    for _ in range(2):
        found = merge_fragments(tracks, RULE, path, cache)
        assert joins(found) == joins(merge_fragments(tracks, RULE, path))
        assert {t.track_id: t.merged_ids for t in found} == {0: (1,), 2: (), 3: (), 4: (5, 6)}
        placed: dict = {}  # one merge's placements, shared by the pairs it judges
        assert fragment_distance(before, growing, RULE, path, placed, cache) < RULE.gate_mm
        assert fragment_distance(growing, after, RULE, path, placed, cache) < RULE.gate_mm
