"""Tracking (iou-3d association), fusion of sightings into one fruit, and fruits.csv from a synth row."""

from __future__ import annotations

import csv
import math
from collections import Counter
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats as scipy_stats

from fieldsize import registry
from fieldsize.fusion import (
    FusionOptions,
    fuse,
    huber_mean,
    quality_weights,
    t_interval,
)
from fieldsize.camera_motion import estimate_camera_path
from fieldsize.fruit_stage import FruitStage
from fieldsize.tracks import Sighting, Track
from fieldsize_builtin.trackers._fragments import MergeRule, fragment_distance, merge_fragments
from fieldsize.types import (
    CameraIntrinsics,
    DepthSamples,
    Detections,
    Flag,
    Frame,
    FrameResult,
    Measurements,
)

INTR = CameraIntrinsics(640, 480, 600.0, 600.0, 320.0, 240.0)


def frame_result(index: int, boxes: list[tuple[float, float, float, float]], centers_mm: list[tuple[float, float, float]]):
    n = len(boxes)
    frame = Frame(index, index / 30, np.zeros((480, 640, 3), np.uint8), np.ones((480, 640), np.uint16), 0.001, INTR)
    det = Detections(np.array(boxes, float).reshape(-1, 4), np.ones(n), np.zeros(n, np.int64), np.array(["tomato"] * n, object))
    samples = DepthSamples(np.array([c[2] for c in centers_mm], float), np.ones(n), np.zeros((n, 2)))
    meas = Measurements(np.array(centers_mm, float).reshape(-1, 3), np.full(n, 60.0), np.full(n, 60.0))
    return FrameResult(frame, det, samples, meas)


def box_at(cx: float, cy: float = 240.0, half: float = 30.0):
    return (cx - half, cy - half, cx + half, cy + half)


def tracker(**options):
    return registry.load("trackers", "iou-3d", options)


def test_two_fruit_crossing_keep_their_ids():
    # Two fruit at different depths move towards each other and cross in the image; their 3D centres stay apart.
    t = tracker(min_hits=1)
    ids = []
    for k in range(20):
        a, b = 100 + 20 * k, 500 - 20 * k
        ids.append(t.update(frame_result(k, [box_at(a), box_at(b)], [(a - 320, 0, 500), (b - 320, 0, 800)])))
    ids = np.array(ids)
    assert set(ids[:, 0]) == {0} and set(ids[:, 1]) == {1}
    assert [len(tr.sightings) for tr in t.finish()] == [20, 20]


def test_a_missed_frame_is_bridged_by_the_velocity_model():
    t = tracker(min_hits=3, max_misses=2)
    ids = []
    for k in range(10):
        x = 100 + 25 * k
        boxes = [] if k in (4, 5) else [box_at(x)]
        ids.append(t.update(frame_result(k, boxes, [(x - 320, 0, 600)] * len(boxes))))
    assert {int(i) for frame_ids in ids for i in frame_ids} == {0}
    (track,) = t.finish()
    assert [s.frame for s in track.sightings] == [0, 1, 2, 3, 6, 7, 8, 9]


def test_a_track_ends_after_max_misses_and_a_new_one_starts():
    t = tracker(min_hits=3, max_misses=1, merge_fragments=False)  # the association alone
    for k in range(8):
        boxes = [] if k in (3, 4) else [box_at(200)]
        t.update(frame_result(k, boxes, [(-120, 0, 600)] * len(boxes)))
    assert [(tr.first_frame, tr.last_frame) for tr in t.finish()] == [(0, 2), (5, 7)]


def test_the_3d_gate_rejects_a_far_fruit_with_an_overlapping_box():
    t = tracker(min_hits=1, gate_min_mm=30.0)
    for k in range(3):
        t.update(frame_result(k, [box_at(300)], [(-20, 0, 600)]))
    # the same box, but 200 mm further away: another fruit behind the first one
    ids = t.update(frame_result(3, [box_at(300)], [(-20, 0, 800)]))
    assert ids[0] == 1
    ungated = tracker(min_hits=1, gate_min_mm=500.0)
    for k in range(3):
        ungated.update(frame_result(k, [box_at(300)], [(-20, 0, 600)]))
    assert ungated.update(frame_result(3, [box_at(300)], [(-20, 0, 800)]))[0] == 0


def test_unconfirmed_tracks_are_not_reported():
    t = tracker(min_hits=3)
    t.update(frame_result(0, [box_at(100)], [(-220, 0, 600)]))
    t.update(frame_result(1, [box_at(110)], [(-210, 0, 600)]))
    assert t.finish() == []


def sighting(frame, height=60.0, width=60.0, z=600.0, flags=0, fill=1.0, class_name="tomato"):
    return Sighting(frame, class_name, 1.0, (0.0, 0.0, z), height, width, 100.0, fill, int(flags), 385.0)


def test_fusion_is_the_weighted_mean_with_a_t_interval_and_the_depth_noise():
    options = FusionOptions(systematic_fraction=0.0)
    heights = [58.0, 60.0, 61.0, 62.0, 59.0]
    fruit = fuse(Track(7, [sighting(k, height=h) for k, h in enumerate(heights)]), options)
    assert fruit.sized and fruit.sightings == 5 and fruit.flags == ()
    assert fruit.height_mm == pytest.approx(np.mean(heights), abs=0.05)  # equal weights, no outlier
    spread = scipy_stats.t.ppf(0.975, 4) * np.std(heights, ddof=1) / math.sqrt(5)
    rel = 600.0 * 0.08 / (385.0 * 50.0)  # sigma_z / z
    model = 1.96 * math.sqrt(sum((h * rel) ** 2 for h in heights)) / 5
    assert fruit.height_ci95_mm == pytest.approx(math.hypot(spread, model), rel=0.02)
    floored = fuse(Track(7, [sighting(k, height=h) for k, h in enumerate(heights)]), FusionOptions(systematic_fraction=0.03))
    assert floored.height_ci95_mm == pytest.approx(math.sqrt(spread**2 + model**2 + (0.03 * 60.0) ** 2), rel=0.02)


def test_sightings_that_drift_together_count_as_fewer_than_their_number():
    # A size that wanders slowly across 40 frames (alike from one frame to the next) says less about the
    # mean than the same 40 values in a shuffled order.
    rng = np.random.default_rng(0)
    drifting = 60.0 + 1.5 * np.sin(np.linspace(0, 2 * np.pi, 40))
    shuffled = rng.permutation(drifting)
    w = np.ones(40)
    assert t_interval(drifting, w, drifting.mean()) > 3 * t_interval(shuffled, w, shuffled.mean())


def test_huber_mean_resists_an_outlier_and_weights_count():
    values = np.array([60.0, 61.0, 59.0, 60.5, 59.5, 120.0])
    assert abs(huber_mean(values, np.ones(6)) - 60.0) < 1.0
    assert np.mean(values) > 69
    assert huber_mean(np.array([10.0, 20.0]), np.array([3.0, 1.0])) < 15
    assert math.isnan(t_interval(np.array([1.0]), np.array([1.0]), 1.0))


def test_far_occluded_and_cut_sightings_weigh_less_or_nothing():
    good = [sighting(k, height=60.0) for k in range(4)]
    cut = [sighting(10 + k, height=30.0, flags=Flag.EDGE_CUT) for k in range(4)]
    assert fuse(Track(0, good + cut), FusionOptions()).height_mm == pytest.approx(60.0)
    weights = quality_weights(
        [sighting(0), sighting(1, flags=Flag.OCCLUDED), sighting(2, z=1200.0), sighting(3, fill=0.5)],
        FusionOptions(occluded_weight=0.25),
    )
    # twice as far: four times the relative depth variance of the size
    assert weights == pytest.approx([1.0, 0.25, 0.25, 0.5])


def test_few_sightings_are_counted_but_not_sized():
    options = FusionOptions(min_sightings=3)
    fruit = fuse(Track(1, [sighting(0), sighting(1), sighting(2, flags=Flag.EDGE_CUT)]), options)
    assert not fruit.sized and math.isnan(fruit.height_mm) and math.isnan(fruit.mass_g)
    assert fruit.flags == ("few_sightings",)
    cut = fuse(Track(2, [sighting(k, flags=Flag.EDGE_CUT | Flag.OCCLUDED) for k in range(5)]), options)
    assert cut.flags == ("occluded", "edge_cut", "few_sightings")
    votes = fuse(Track(3, [sighting(0, class_name="a"), sighting(1, class_name="b"), sighting(2, class_name="b")]), options)
    assert votes.class_name == "b"


@pytest.fixture(scope="module")
def tracked_row(tmp_path_factory):
    from fieldsize.survey import survey
    from fieldsize.synth import generate

    folder = tmp_path_factory.mktemp("row")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(folder))
        recording = generate("row", folder / "row.db3", frames=60, seed=0).recording
        profile = folder / "tracked.yaml"
        # the profile with its tracker left to this test (a key given twice is an error)
        text = registry_profile_text().replace("name: tomato-d435\n", "name: tracked\n")
        assert "tracker:\n  name: iou-3d" in text
        profile.write_text(text)
        stats, outputs = survey(str(recording), str(profile), folder / "run", rerun=False)
    return recording, stats, outputs


def registry_profile_text() -> str:
    from fieldsize.profile import resolve

    return resolve("tomato-d435").read_text()


def read_csv(path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_fruits_csv_counts_and_sizes_the_row(tracked_row):
    from fieldsize.evaluate import match, read_truth
    from fieldsize.sinks import read_detections_csv

    recording, stats, outputs = tracked_row
    truth = read_truth(recording.with_name("row.truth.csv"))
    true_rows = read_csv(recording.with_name("row.truth.csv"))
    # the colour detector sees ripe to breaker fruit; those seen well in at least 3 frames can be sized
    seen_well = Counter(r["fruit_id"] for r in true_rows if r["ripeness"] != "green" and float(r["visible_fraction"]) >= 0.5)
    expected = sum(count >= 3 for count in seen_well.values())
    fruits = read_csv(outputs.fruits_csv)
    assert abs(len(fruits) - expected) <= max(1, round(0.05 * expected))
    assert stats.fruits == len(fruits) and stats.fruits_sized == sum(f["sized"] == "1" for f in fruits)
    rows = read_detections_csv(outputs.detections_csv)
    votes: dict[int, Counter] = {}
    per_detection: list[float] = []
    sizes = {}
    for f, t in truth.items():
        frame_rows = [r for r in rows if r["frame"] == f]
        for i, fid in enumerate(t["fruit_id"]):
            sizes[int(fid)] = (t["height_mm"][i], t["width_mm"][i])
        if not frame_rows:
            continue
        pred = np.array([[r["x1"], r["y1"], r["x2"], r["y2"]] for r in frame_rows])
        for p, q in match(pred, t["xyxy"], 0.3):
            votes.setdefault(frame_rows[p]["track_id"], Counter())[int(t["fruit_id"][q])] += 1
            per_detection += [frame_rows[p]["height_mm"] - t["height_mm"][q], frame_rows[p]["width_mm"] - t["width_mm"][q]]
    fused = []
    for fruit in fruits:
        fid = votes[int(fruit["fruit_id"])].most_common(1)[0][0]
        if fruit["sized"] == "1":
            fused += [float(fruit["height_mm"]) - sizes[fid][0], float(fruit["width_mm"]) - sizes[fid][1]]
    per_detection_rmse = np.sqrt(np.nanmean(np.square(per_detection)))
    assert fused and np.sqrt(np.mean(np.square(fused))) < per_detection_rmse


@pytest.mark.slow
def test_detections_carry_track_ids_and_the_manifest_the_fruit_count(tracked_row):
    import json

    from fieldsize.sinks import read_detections_csv

    _, stats, outputs = tracked_row
    rows = read_detections_csv(outputs.detections_csv)
    fruit_ids = {int(f["fruit_id"]) for f in read_csv(outputs.fruits_csv)}
    assert fruit_ids <= {r["track_id"] for r in rows}
    manifest = json.loads(outputs.manifest.read_text())
    assert manifest["stats"]["fruits"] == len(fruit_ids) and manifest["plugins"]["tracker"]["name"] == "iou-3d"
    # the fruit stage's time is counted, as every stage's (how fast: `fieldsize bench speed`)
    assert stats.stage_ms["track"] > 0.0 and manifest["stats"]["fruit_tables"] == manifest["stats"]["camera_paths"]


def moving_track(track_id: int, frames: range, x0: float, size: float = 60.0, flags: int = 0) -> Track:
    # The camera pans: the fruit's centre moves -8 mm per frame in x.
    return Track(track_id, [
        Sighting(f, "tomato", 0.9, (x0 - 8.0 * f, 0.0, 600.0), size, size, math.nan, 1.0, flags, 600.0) for f in frames
    ])


RULE = MergeRule(max_gap=10, max_overlap=8, gate_mm=40.0, size_tolerance=0.25, window=10, max_gap_cut=10)


def merged(tracks: list[Track], rule: MergeRule = RULE) -> list[Track]:
    return merge_fragments(tracks, rule, estimate_camera_path(tracks))


def distance(a: Track, b: Track, rule: MergeRule = RULE) -> float:
    return fragment_distance(a, b, rule, estimate_camera_path([a, b]))


def test_fragments_of_one_moving_fruit_are_joined_across_a_gap_and_an_overlap():
    first, after_gap = moving_track(3, range(0, 20), 400.0), moving_track(7, range(25, 50), 400.0)
    overlapping = moving_track(9, range(46, 60), 400.0)
    (joined,) = merged([first, after_gap, overlapping])
    assert joined.track_id == 3 and joined.merged_ids == (7, 9)
    frames = [s.frame for s in joined.sightings]
    assert frames == sorted(set(frames)) and len(frames) == 20 + 25 + 10  # frames 46-49 once
    assert distance(first, after_gap) == pytest.approx(0.0, abs=0.5)


def test_a_fruit_hidden_for_longer_is_found_again_where_it_was_in_the_row():
    # Behind a leaf for 40 frames while the camera drives on: a fruit 35 mm away is another fruit
    # (closer than half a fruit would be inside it), the same fruit is joined.
    long_gap = MergeRule(max_gap=60, max_overlap=8, gate_mm=40.0, size_tolerance=0.25, window=10)
    neighbours = [moving_track(10 + k, range(0, 100), x0) for k, x0 in enumerate((100.0, 700.0))]  # give the motion
    first, again, other = moving_track(0, range(0, 20), 400.0), moving_track(1, range(60, 80), 400.0), moving_track(
        2, range(60, 80), 435.0)
    assert len(merged([first, again, *neighbours], long_gap)) == 3
    assert len(merged([first, other, *neighbours], long_gap)) == 4
    assert len(merged([first, again, *neighbours])) == 4  # RULE's max_gap of 10 frames


def test_tracks_of_other_fruit_are_not_joined():
    first = moving_track(0, range(0, 20), 400.0)
    elsewhere = moving_track(1, range(22, 40), 460.0)  # 60 mm off where the first fruit would be
    larger = moving_track(2, range(22, 40), 400.0, size=90.0)
    later = moving_track(3, range(35, 60), 400.0)  # 15 frames after the first ended
    concurrent = moving_track(4, range(5, 30), 400.0)  # shares 15 frames
    for other in (elsewhere, larger, later, concurrent):
        assert distance(first, other) == math.inf
        assert len(merged([first, other])) == 2


def test_a_fragment_cut_by_the_edge_joins_only_the_track_right_beside_it():
    # Every sighting cut by the image edge: its centre is biased by up to a radius and its size is wrong.
    cut = int(Flag.EDGE_CUT)
    first = moving_track(0, range(0, 20), 400.0)
    beside = moving_track(1, range(20, 26), 425.0, size=35.0, flags=cut)  # 25 mm bias, a cut size
    far = moving_track(2, range(20, 26), 500.0, size=35.0, flags=cut)  # 100 mm off
    late = moving_track(3, range(31, 37), 425.0, size=35.0, flags=cut)  # 11 frames later
    assert distance(first, beside) == pytest.approx(25.0, abs=1.0)
    assert len(merged([first, beside])) == 1
    for other in (far, late):
        assert distance(first, other) == math.inf
    both_cut = moving_track(4, range(0, 20), 400.0, flags=cut)
    assert distance(both_cut, beside) == math.inf  # nothing reliable on either side


def test_the_tracker_reports_a_fruit_lost_for_longer_than_max_misses_once():
    def run(**options):
        stage = FruitStage(tracker(min_hits=2, max_misses=2, **options), FusionOptions())
        for k in range(25):
            x = 100 + 10 * k
            seen = not 10 <= k < 15  # hidden in frames 10-14
            stage.track(frame_result(k, [box_at(x)] * seen, [(x - 320.0, 0.0, 600.0)] * seen))
        return stage.finish().fruits

    assert len(run(merge_fragments=False)) == 2
    (fruit,) = run()
    assert fruit.sightings == 20 and fruit.track_ids == (0, 1)


@pytest.mark.slow
def test_counting_benchmark_accounts_for_every_fused_fruit():
    from fieldsize.bench.counting import count_row, markdown

    result = count_row(seed=0, frames=60, profile_name="tomato-d435")
    assert 0 < result.detectable <= result.truth_fruit
    assert result.found <= result.detectable
    # every fused fruit is one of: the first on its truth fruit, a duplicate, on no truth fruit, or on a
    # fruit the detector was not expected to see
    assert result.found + result.duplicates + result.unmatched <= result.counted
    assert result.sized <= result.counted
    assert "| 0 |" in markdown([result], 60, "tomato-d435", "fieldsize bench counting")


@pytest.mark.slow
def test_fruit_lie_in_the_row_frame_as_far_apart_as_they_really_hang(tracked_row):
    # Distances are the same in every frame: the row-frame distance of two fruit should equal their true
    # distance in any frame that saw both, though the camera moved between their sightings.
    from fieldsize.evaluate import fruit_owner, read_truth, track_votes
    from fieldsize.sinks import read_detections_csv

    recording, _, outputs = tracked_row
    truth = read_truth(recording.with_name("row.truth.csv"))
    votes = track_votes(truth, read_detections_csv(outputs.detections_csv))
    placed = {}
    for fruit in read_csv(outputs.fruits_csv):
        owner = fruit_owner([int(i) for i in fruit["track_ids"].split("|")], votes)
        if fruit["sized"] == "1" and owner is not None:
            placed[owner] = np.array([float(fruit[f"row_{a}_mm"]) for a in "xyz"])
    errors = []
    for t in truth.values():
        where = {int(fid): np.array([t["x_mm"][i], t["y_mm"][i], t["z_mm"][i]]) for i, fid in enumerate(t["fruit_id"])}
        both = sorted(set(where) & set(placed))
        for i, a in enumerate(both):
            for b in both[i + 1 :]:
                errors.append(np.linalg.norm(placed[a] - placed[b]) - np.linalg.norm(where[a] - where[b]))
    assert len(errors) > 20
    assert np.sqrt(np.mean(np.square(errors))) < 8.0 and np.max(np.abs(errors)) < 25.0


def test_a_fruit_seen_mostly_in_part_is_counted_but_not_sized():
    # A breaker fruit whose colour patch the detector takes for the fruit: most views flag it partial.
    views = [sighting(k, height=50.0, width=20.0, flags=Flag.PARTIAL if k % 3 else 0) for k in range(12)]
    fruit = fuse(Track(4, views), FusionOptions(min_sightings=3))
    assert not fruit.sized and math.isnan(fruit.width_mm) and fruit.flags == ("partial",)
    mostly_whole = [sighting(k, flags=Flag.PARTIAL if k % 3 == 0 else 0) for k in range(12)]
    assert fuse(Track(5, mostly_whole), FusionOptions(min_sightings=3)).sized


def piece(track_id: int, frames: range, x_offset: float, box_shift_px: float, size: float = 60.0) -> Track:
    # The camera pans 8 mm per frame; 1 mm is 1 px at this distance, boxes 30 px wide.
    return Track(track_id, [
        Sighting(f, "tomato", 0.9, (400.0 - 8.0 * f + x_offset, 0.0, 600.0), size, size, math.nan, 1.0, 0, 600.0,
                 (320.0 + 400.0 - 8.0 * f + box_shift_px, 200.0, 350.0 + 400.0 - 8.0 * f + box_shift_px, 260.0))
        for f in frames
    ])


def test_two_pieces_of_one_fruit_seen_together_are_one_fruit_and_two_fruit_are_not():
    # The detector split one fruit in two for 20 frames: the pieces' boxes touch, their centres lie 20 mm
    # apart (a third of the fruit). Two touching fruit lie a fruit's size apart.
    whole = piece(0, range(0, 40), 0.0, 0.0)
    left, right = piece(1, range(10, 30), -10.0, -30.0), piece(2, range(10, 30), 10.0, 0.0)
    assert len(merged([left, right])) == 1
    (fruit,) = merged([whole, piece(3, range(10, 30), 10.0, 30.0)])  # a piece beside the tracked fruit
    assert fruit.merged_ids == (3,)
    neighbour = piece(4, range(0, 40), 62.0, 30.0)
    assert len(merged([whole, neighbour])) == 2
    apart = piece(5, range(10, 30), 10.0, 60.0)  # boxes 30 px apart: not pieces of one fruit
    assert len(merged([whole, apart])) == 2


def test_one_trusted_centre_is_too_little_to_refuse_a_join():
    # A sliver seen in one frame before the fruit comes in, then cut by the edge: its one trusted centre
    # and tiny size must not keep it from the track that takes over.
    cut = int(Flag.EDGE_CUT)
    sliver = Track(0, [Sighting(0, "tomato", 0.9, (400.0, 0.0, 600.0), 25.0, 12.0, math.nan, 1.0, 0, 600.0)] + [
        Sighting(f, "tomato", 0.9, (400.0 - 8.0 * f + 15.0, 0.0, 600.0), 50.0, 40.0, math.nan, 1.0, cut, 600.0)
        for f in range(1, 5)])
    fruit = moving_track(1, range(5, 40), 400.0)
    assert len(merged([sliver, fruit])) == 1


class SpyTracker:
    """Reports one track per frame seen; records what the fruit stage asks of it."""

    def __init__(self, seconds: float = 0.0, now: list[float] | None = None, keep: bool = True) -> None:
        self.seconds, self.now, self.keep, self.calls, self.joined_with = seconds, now, keep, 0, []
        self._tracks: list[Track] = []

    def update(self, result):
        if self.keep:
            self._tracks.append(Track(len(self._tracks), [sighting(result.frame.index, z=600.0)]))
        return np.full(len(result), -1)

    def tracks(self):
        self.calls += 1
        if self.now is not None:
            self.now[0] += self.seconds
        return list(self._tracks)

    def finish(self):
        return list(self._tracks)

    def join(self, tracks, path):
        self.joined_with.append(path)
        return tracks


def test_fruit_tables_are_spaced_out_when_they_grow_slow(monkeypatch):
    from fieldsize import fruit_stage

    now = [0.0]
    monkeypatch.setattr(fruit_stage.time, "perf_counter", lambda: now[0])

    def run(seconds: float) -> int:
        spy = SpyTracker(seconds, now, keep=False)  # the time a table takes is faked: it needs no tracks
        stage = FruitStage(spy, FusionOptions(rewrite_every=10))
        for k in range(1000):
            now[0] += 0.01  # 100 frames per second
            stage.track(frame_result(k, [], []))
        return spy.calls

    assert run(0.0) == 100  # every 10 frames
    assert run(0.5) == 2  # half a second per table: 500 frames apart, a tenth of the time


def test_one_camera_path_per_table_serves_joining_and_fusion(monkeypatch):
    from fieldsize import fruit_stage

    monkeypatch.setattr(fruit_stage.time, "perf_counter", lambda: 0.0)  # tables as often as rewrite_every says
    spy = SpyTracker()
    stage = FruitStage(spy, FusionOptions(rewrite_every=5, min_sightings=1))
    tables = [r.fruits for r in (stage.track(frame_result(k, [], [])) for k in range(12)) if r.fruits is not None]
    final = stage.finish()
    assert [t.frames for t in tables] == [5, 10] and final.final and final.frames == 12
    assert stage.path_solves == 3 and len(spy.joined_with) == 3
    assert spy.joined_with[-1] is stage.last_path
    # each fruit's row position is its centre moved by that same path
    for fruit in final.fruits:
        expected = stage.last_path.to_row(np.array([fruit.first_frame]), np.array([fruit.center_mm]))[0]
        assert np.allclose(fruit.row_center_mm, expected)
    assert stage.finish() is final  # the end is made once


def test_a_fruit_is_detectable_by_the_colour_it_shows_not_by_its_ripeness_stage():
    from fieldsize.bench.counting import seeable_colours, shows_fruit_colour

    colours = seeable_colours("tomato-d435")
    assert colours["ripe"][0] and not colours["breaker"][0] and colours["breaker"][1] and not any(colours["green"])
    # A breaker turned with its blush away shows only its yellow-green skin; turned towards the camera it shows
    # enough of the blush for the detector's smallest blob.
    assert not shows_fruit_colour(colours["breaker"], skin_px=2000, blush_px=40, least_px=150)
    assert shows_fruit_colour(colours["breaker"], skin_px=500, blush_px=900, least_px=150)
    assert shows_fruit_colour(colours["ripe"], skin_px=160, blush_px=0, least_px=150)
    assert not shows_fruit_colour(colours["green"], skin_px=5000, blush_px=0, least_px=150)
    assert shows_fruit_colour(colours["breaker"], skin_px=-1, blush_px=-1, least_px=150)  # an older truth file


def test_an_unconfirmed_track_survives_a_frame_merged_into_its_neighbour():
    # Two touching fruit: in frame 3 the detector gives one box over both, which the left one's track takes.
    # The right one's track, not yet confirmed, must go on after that frame rather than start again.
    t = tracker(min_hits=5, merge_fragments=False)
    left, right = box_at(300), box_at(360)
    merged = (left[0], left[1], right[2], right[3])
    for k in range(10):
        if k == 3:
            t.update(frame_result(k, [merged], [(0, 0, 600)]))
        else:
            t.update(frame_result(k, [left, right], [(-20, 0, 600), (40, 0, 600)]))
    assert [len(track.sightings) for track in t.finish()] == [10, 9]


def test_an_unconfirmed_track_merged_for_longer_than_tentative_max_misses_ends():
    for tolerated, expected in ((0, [10, 6]), (1, [10, 9])):
        t = tracker(min_hits=5, tentative_max_misses=tolerated, merge_fragments=False)
        left, right = box_at(300), box_at(360)
        for k in range(10):
            boxes = [(left[0], left[1], right[2], right[3])] if k == 3 else [left, right]
            t.update(frame_result(k, boxes, [(-20, 0, 600), (40, 0, 600)][: len(boxes)]))
        assert [len(track.sightings) for track in t.finish()] == expected


def test_an_unconfirmed_track_that_is_simply_missed_ends_at_once():
    # Noise seldom comes back to the same place: a blob seen twice, missed, then seen again starts anew.
    t = tracker(min_hits=3, merge_fragments=False)
    for k in range(5):
        boxes = [] if k == 2 else [box_at(200)]
        t.update(frame_result(k, boxes, [(-120, 0, 600)] * len(boxes)))
    assert t.finish() == []


@pytest.mark.parametrize("verdict", [Flag.NOT_FRUIT, Flag.DEPTH_UNCHECKED])
def test_a_track_hidden_in_a_detection_not_judged_fruit_is_not_kept(verdict):
    t = tracker(min_hits=5, merge_fragments=False)
    left, right = box_at(300), box_at(360)
    for k in range(10):
        if k == 3:
            result = frame_result(k, [(left[0], left[1], right[2], right[3])], [(-20, 0, 600)])
            result = replace(result, measurements=replace(result.measurements, flags=np.array([int(verdict)])))
            t.update(result)
        else:
            t.update(frame_result(k, [left, right], [(-20, 0, 600), (40, 0, 600)]))
    assert [len(track.sightings) for track in t.finish()] == [10, 6]


def test_a_piece_of_a_fruit_hidden_in_that_fruits_own_box_is_not_kept():
    # The detector splits a fruit's blush off now and then: the piece's track, inside the box of the fruit's
    # own track, ends when the piece joins its whole again, so it never becomes a second fruit.
    t = tracker(min_hits=3, merge_fragments=False)
    whole, piece = box_at(300, half=40), box_at(290, half=15)
    for k in range(12):
        boxes = [whole, piece] if k % 2 == 0 else [whole]
        t.update(frame_result(k, boxes, [(-20, 0, 600), (-30, 0, 590)][: len(boxes)]))
    assert [len(track.sightings) for track in t.finish()] == [12]
