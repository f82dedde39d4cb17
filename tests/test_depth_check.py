"""The depth check: a detection is a fruit only if it is a body in front of its surroundings, within the
working distance and of a plausible size; what fails is flagged and kept out of the fruit table and the
sizes."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest
from conftest import make_frame, make_intrinsics, sphere_depth_mm, sphere_on_wall_mm

from fieldsize import registry
from fieldsize.depth_check import DepthCheck
from fieldsize.depth_check_options import DepthCheckOptions
from fieldsize.fruit_stage import FruitStage
from fieldsize.fusion import fuse, is_fruit, unverifiable
from fieldsize.fusion_options import FusionOptions
from fieldsize.pipeline import Measuring, SurveyStats, run
from fieldsize.tracks import Sighting, Track
from fieldsize.types import CameraIntrinsics, Detections, Flag, Frame, Measurements

K = make_intrinsics()
TOMATO = DepthCheckOptions(enabled=True, distance_mm=(150, 2500), size_mm=(25, 120))


def box_of(center_mm, radius_mm, k: CameraIntrinsics = K) -> tuple[float, float, float, float]:
    x, y, z = center_mm
    u, v, r = k.fx * x / z + k.cx, k.fy * y / z + k.cy, k.fx * radius_mm / z
    return (u - r, v - r, u + r, v + r)


def detections(*boxes) -> Detections:
    n = len(boxes)
    return Detections(np.array(boxes, float).reshape(-1, 4), np.ones(n), np.zeros(n, np.int64),
                      np.array(["tomato"] * n, object))


def unsized(n: int) -> Measurements:
    return Measurements(np.full((n, 3), np.nan), np.full(n, np.nan), np.full(n, np.nan))


def verdicts(frame: Frame, det: Detections, options: DepthCheckOptions = TOMATO) -> list[str]:
    flags = DepthCheck(options).apply(frame, det, unsized(len(det))).flags
    return [Flag.describe(int(f)) or "fruit" for f in flags]


def tilted_wall_mm(k: CameraIntrinsics, distance_mm: float, slope: float) -> np.ndarray:
    """A wall whose depth grows by `slope` mm per mm of height (steeply tilted away at the top)."""
    v = np.arange(k.height, dtype=float)[:, None]
    # depth z at row v satisfies z = d + slope * y, with y = (v - cy) z / fy
    return np.broadcast_to(distance_mm / (1 - slope * (v - k.cy) / k.fy), (k.height, k.width)).copy()


def test_a_sphere_in_front_of_a_wall_is_a_fruit_a_patch_of_the_wall_is_not():
    centre = np.array([0.0, 0.0, 600.0])
    depth, _ = sphere_on_wall_mm(K, centre, 35.0, 700.0)
    frame = make_frame(depth_mm=depth)
    patch = box_of((150.0, 100.0, 700.0), 35.0)  # fruit-coloured paint on the wall, as big as the fruit
    assert verdicts(frame, detections(box_of(centre, 35.0), patch)) == ["fruit", "not_fruit|flat"]


def test_a_patch_on_a_steeply_tilted_surface_is_flat_too():
    # Across a 70 mm patch the tilted wall's depth changes by about 60 mm, more than the fruit's own
    # step threshold: only comparing the two sides of the outline tells it from a body in front.
    wall = tilted_wall_mm(K, 700.0, 0.9)
    frame = make_frame(depth_mm=wall)
    assert verdicts(frame, detections(box_of((0.0, 0.0, 700.0), 35.0))) == ["not_fruit|flat"]
    depth = wall.copy()
    z, hit = sphere_depth_mm(K, np.array([0.0, 0.0, 600.0]), 35.0)
    depth[hit] = np.minimum(depth[hit], z[hit])
    assert verdicts(make_frame(depth_mm=depth), detections(box_of((0.0, 0.0, 600.0), 35.0))) == ["fruit"]


def stereo_noise(depth: np.ndarray, rng: np.random.Generator, options: DepthCheckOptions = TOMATO) -> np.ndarray:
    """Depth with the stereo model's noise, correlated over 3 x 3 patches as a D435's is."""
    sigma = depth**2 * options.subpixel / (K.fx * options.baseline_mm)
    white = rng.standard_normal(depth.shape)
    patchy = cv2.blur(white, (3, 3)) * 3.0  # unit variance again, correlated over 3 x 3
    return depth + sigma * patchy


def test_a_flat_board_in_front_of_the_leaves_steps_back_like_a_fruit_but_is_not_convex():
    centre = np.array([0.0, 0.0, 600.0])
    board = np.full((K.height, K.width), 700.0)
    _, disc = sphere_depth_mm(K, centre, 35.0)
    board[disc] = 600.0  # a round fruit-coloured plate hanging 100 mm in front of the leaves
    rng = np.random.default_rng(3)
    assert verdicts(make_frame(depth_mm=stereo_noise(board, rng)), detections(box_of(centre, 35.0))) == [
        "not_fruit|not_convex"]
    tilted = board.copy()  # the plate turned 40 degrees about its vertical axis is no rounder
    u = np.arange(K.width, dtype=float)[None, :] - K.cx
    tilted[disc] = np.broadcast_to(600.0 + np.tan(np.radians(40)) * u * 600.0 / K.fx, board.shape)[disc]
    assert verdicts(make_frame(depth_mm=stereo_noise(tilted, rng)), detections(box_of(centre, 35.0))) == [
        "not_fruit|not_convex"]
    fruit, _ = sphere_on_wall_mm(K, centre, 35.0, 700.0)
    for seed in range(5):  # the real sphere passes with the same noise, whatever its draw
        noisy = stereo_noise(fruit, np.random.default_rng(seed))
        assert verdicts(make_frame(depth_mm=noisy), detections(box_of(centre, 35.0))) == ["fruit"]


def test_where_noise_hides_the_bulge_the_surface_is_not_judged():
    # A 60 mm fruit at 2.4 m spans 15 px: its bulge of some 11 mm is below what the stereo noise there
    # (15 mm a pixel) lets its few pixels resolve, so the outline's step back decides alone, and a plate
    # as small and as far is not called convex or not.
    centre = np.array([0.0, 0.0, 2400.0])
    board = np.full((K.height, K.width), 2900.0)
    _, disc = sphere_depth_mm(K, centre, 30.0)
    board[disc] = 2400.0
    assert verdicts(make_frame(depth_mm=board), detections(box_of(centre, 30.0))) == ["fruit"]


def test_a_far_blob_and_a_300_mm_fruit_are_not_fruit():
    far = np.array([0.0, 0.0, 3500.0])  # a fruit-coloured blob beyond the working distance
    depth, _ = sphere_on_wall_mm(K, far, 40.0, 4000.0)
    assert verdicts(make_frame(depth_mm=depth), detections(box_of(far, 40.0))) == ["not_fruit|out_of_working_distance"]
    huge = np.array([0.0, 0.0, 1500.0])  # a body in front of the wall, but 300 mm across
    depth, _ = sphere_on_wall_mm(K, huge, 150.0, 2200.0)
    assert verdicts(make_frame(depth_mm=depth), detections(box_of(huge, 150.0))) == ["not_fruit|implausible_size"]
    everything = DepthCheckOptions(enabled=True)  # no size range, the default working distance
    assert verdicts(make_frame(depth_mm=depth), detections(box_of(huge, 150.0)), everything) == ["fruit"]


def test_without_depth_the_check_says_it_could_not_tell():
    centre = np.array([0.0, 0.0, 600.0])
    assert verdicts(make_frame(), detections(box_of(centre, 35.0))) == ["depth_unchecked"]
    depth, hit = sphere_on_wall_mm(K, centre, 35.0, 700.0)
    depth[~hit] = 0.0  # the sphere has depth, nothing around it does (sky, out of range)
    assert verdicts(make_frame(depth_mm=depth), detections(box_of(centre, 35.0))) == ["depth_unchecked"]


def test_a_plate_with_depth_only_where_fruit_in_front_fattened_is_unchecked_a_fruit_with_holes_is_judged():
    """A textureless painted plate gives the stereo matcher nothing inside: its only depth is the edge of
    the fruit hanging in front of it, smeared a few pixels past their outline. That little depth is not the
    plate's surface, and no verdict is drawn from it; a fruit missing a third of its depth still gets one."""
    plate_box = (260.0, 200.0, 380.0, 260.0)  # 120 x 60 px, about 120 x 60 mm at 615 mm
    depth = np.full((K.height, K.width), 1100.0)
    depth[200:260, 260:380] = 0.0
    fruit, hit = sphere_depth_mm(K, np.array([0.0, -70.0, 560.0]), 30.0)
    depth[hit] = fruit[hit]
    depth[200:214, 290:350] = 560.0  # the fruit's depth fattened onto the plate's top rows (about 12 %)
    assert verdicts(make_frame(depth_mm=depth), detections(plate_box)) == ["depth_unchecked"]
    centre = np.array([0.0, 0.0, 600.0])
    holed, _ = sphere_on_wall_mm(K, centre, 35.0, 700.0)
    holed[np.random.default_rng(1).random(holed.shape) < 0.35] = 0.0
    assert verdicts(make_frame(depth_mm=holed), detections(box_of(centre, 35.0))) == ["fruit"]


def test_a_fruit_against_the_sky_is_unchecked_not_flat():
    # No depth beyond the fruit but the stereo rim: the fruit's own depth smeared 3 px past its outline.
    centre = np.array([0.0, 0.0, 600.0])
    z, hit = sphere_depth_mm(K, centre, 35.0)
    depth = np.where(hit, z, 0.0)
    fattened = cv2.dilate(hit.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    depth[fattened & ~hit] = z[hit].max()
    assert verdicts(make_frame(depth_mm=depth), detections(box_of(centre, 35.0))) == ["depth_unchecked"]
    beside = np.array([75.0, 0.0, 600.0])  # a second fruit touching it at the same distance, sky elsewhere
    z2, hit2 = sphere_depth_mm(K, beside, 35.0)
    depth[hit2] = np.minimum(np.where(depth[hit2] > 0, depth[hit2], np.inf), z2[hit2])
    assert verdicts(make_frame(depth_mm=depth), detections(box_of(centre, 35.0))) == ["depth_unchecked"]


def with_mask(box, region: np.ndarray) -> Detections:
    det = detections(box)
    return Detections(det.xyxy, det.confidence, det.class_id, det.class_name, mask=region[None].astype(bool))


def test_a_fruit_whose_mask_keeps_only_its_middle_is_not_flat_a_patch_of_the_wall_still_is():
    # The fruit's rim is in shadow and fails the colour rule: all round the mask, the outer band lies on
    # the fruit's own surface, barely behind the inner band. Its surface still curves as a fruit's does.
    centre = np.array([0.0, 0.0, 500.0])
    depth, _ = sphere_on_wall_mm(K, centre, 45.0, 650.0)
    x1, y1, x2, y2 = box_of(centre, 45.0)
    u, v, r = (x1 + x2) / 2, (y1 + y2) / 2, (x2 - x1) / 2
    middle = np.zeros(depth.shape, np.uint8)
    cv2.circle(middle, (int(round(u)), int(round(v))), int(round(0.5 * r)), 1, -1)
    box = (u - 0.5 * r, v - 0.5 * r, u + 0.5 * r, v + 0.5 * r)
    for seed in range(3):
        noisy = stereo_noise(depth, np.random.default_rng(seed))
        assert verdicts(make_frame(depth_mm=noisy), with_mask(box, middle)) == ["fruit"]
    wall = np.full(depth.shape, 650.0)  # the same mask on the wall behind
    assert verdicts(make_frame(depth_mm=stereo_noise(wall, np.random.default_rng(0))), with_mask(box, middle)) == [
        "not_fruit|flat"]
    everything = DepthCheckOptions(enabled=True)  # no size range: no largest fruit to compare the curve with
    assert verdicts(make_frame(depth_mm=depth), with_mask(box, middle), everything) == ["not_fruit|flat"]


def test_a_fruit_against_the_sky_whose_mask_stops_short_of_its_rim_is_not_flat():
    # Lit from above in deep shade, the colour mask keeps only the fruit's upper part: at its lower edge the
    # outer band lies on the fruit's own surface, stepping back a few mm, and past its top the sky gives no
    # depth. A body bordering nothing is no patch of a surface; its bulge decides.
    centre = np.array([0.0, 0.0, 600.0])
    z, hit = sphere_depth_mm(K, centre, 35.0)
    sky = np.where(hit, z, 0.0)
    x1, y1, x2, y2 = box_of(centre, 35.0)
    u, v, r = (x1 + x2) / 2, (y1 + y2) / 2, (x2 - x1) / 2
    lit = np.zeros(sky.shape, np.uint8)
    cv2.circle(lit, (int(round(u)), int(round(v - 0.5 * r))), int(round(0.5 * r)), 1, -1)
    shrunk = (u - 0.5 * r, v - r, u + 0.5 * r, v)
    assert verdicts(make_frame(depth_mm=sky), with_mask(shrunk, lit)) == ["fruit"]
    board = np.where(hit, 600.0, 0.0)  # a round plate against the sky, its middle fruit-coloured
    assert verdicts(make_frame(depth_mm=board), with_mask(shrunk, lit))[0].startswith("not_fruit|")


def test_leaves_in_front_of_half_the_outline_do_not_make_a_fruit_flat():
    centre = np.array([0.0, 0.0, 600.0])
    depth, _ = sphere_on_wall_mm(K, centre, 35.0, 700.0)
    x1, y1, x2, y2 = (int(v) for v in box_of(centre, 35.0))
    leaf = np.zeros(depth.shape, bool)
    leaf[:, : (x1 + x2) // 2] = True
    leaf &= np.abs(np.arange(depth.shape[0])[:, None] - (y1 + y2) / 2) < (y2 - y1)  # a leaf over the left half
    depth[leaf] = 560.0  # in front of the fruit
    region = np.zeros(depth.shape, np.uint8)  # the detector's mask: the fruit's visible right half
    cv2.ellipse(region, ((x1 + x2) // 2, (y1 + y2) // 2), ((x2 - x1) // 2, (y2 - y1) // 2), 0, 0, 360, 1, -1)
    region[leaf] = 0
    det = detections((float((x1 + x2) // 2), y1, x2, y2))
    det = Detections(det.xyxy, det.confidence, det.class_id, det.class_name, mask=region[None].astype(bool))
    assert verdicts(make_frame(depth_mm=depth), det) == ["fruit"]


def sighting(frame: int, flags: int = 0, height: float = 60.0) -> Sighting:
    return Sighting(frame, "tomato", 0.9, (0.0, 0.0, 600.0), height, height, math.nan, 1.0, flags, 600.0)


def test_a_track_of_rejected_sightings_is_not_a_fruit_a_fruit_rejected_now_and_then_is():
    rejected = int(Flag.NOT_FRUIT | Flag.FLAT)
    unchecked = int(Flag.DEPTH_UNCHECKED)
    assert not is_fruit(Track(0, [sighting(k, rejected if k % 4 else 0) for k in range(12)]))
    assert is_fruit(Track(1, [sighting(k, rejected if k % 4 == 0 else 0) for k in range(12)]))
    assert is_fruit(Track(2, [sighting(k, unchecked) for k in range(5)]))  # no depth: not judged, kept
    # never judged and never measured as a whole fruit: a colour blob, counted apart; unchecked but sized: kept
    shadowed = int(Flag.DEPTH_UNCHECKED | Flag.NO_DEPTH)
    assert unverifiable(Track(4, [sighting(k, shadowed, height=math.nan) for k in range(5)]))
    assert unverifiable(Track(5, [sighting(k, unchecked | int(Flag.SHAPE_REJECTED)) for k in range(5)]))
    assert not unverifiable(Track(2, [sighting(k, unchecked) for k in range(5)]))
    assert not unverifiable(Track(6, [sighting(k, shadowed if k else 0) for k in range(5)]))
    # sized from depth on under a third of the blob (dead leaves far off, depth here and there): a guess too
    sparse = unchecked | int(Flag.LOW_DEPTH_FILL | Flag.OCCLUDED)
    assert unverifiable(Track(10, [sighting(k, sparse) for k in range(10)]))
    assert not unverifiable(Track(11, [sighting(k, sparse if k else unchecked) for k in range(10)]))
    # weak evidence the depth check passed but the sampler never took for a fruit's shape (a piece of a leaf
    # standing out) or never sized: counted apart; sized in a fruit's shape once, if only in part: kept
    weak = int(Flag.WEAK_EVIDENCE)
    leaf_piece = weak | int(Flag.SHAPE_REJECTED | Flag.PARTIAL)
    assert unverifiable(Track(7, [sighting(k, leaf_piece) for k in range(6)]))
    assert unverifiable(Track(8, [sighting(k, weak, height=math.nan) for k in range(6)]))
    assert not unverifiable(Track(9, [sighting(k, leaf_piece if k else weak | int(Flag.PARTIAL)) for k in range(6)]))
    # a fruit's views that the depth check rejected saw a patch of it: they vote with the partial views
    views = [sighting(k, rejected if k % 2 else 0, height=40.0 if k % 2 else 60.0) for k in range(12)]
    fruit = fuse(Track(3, views), FusionOptions())
    assert not fruit.sized and fruit.flags == ("partial",)


class FixedBoxes:
    """A detector that finds the same boxes in every frame (what a colour detector would on this scene)."""

    def __init__(self, boxes) -> None:
        self.boxes = boxes

    def detect(self, frame: Frame) -> Detections:
        return detections(*self.boxes)


def test_what_is_not_fruit_stays_in_the_detections_but_not_in_the_fruit_table_or_the_sizes(tmp_path):
    from fieldsize.sinks import CsvSink, FruitsSink, read_detections_csv, read_fruits_csv
    from fieldsize.survey_end import end_survey

    fruit = np.array([-120.0, 0.0, 600.0])
    huge = np.array([90.0, 0.0, 1500.0])
    depth, _ = sphere_on_wall_mm(K, fruit, 35.0, 2400.0)
    z, hit = sphere_depth_mm(K, huge, 150.0)
    depth[hit] = np.minimum(depth[hit], z[hit])
    patch = box_of((-450.0, -550.0, 2400.0), 40.0)  # flat paint on the wall, upper left, fruit-sized
    far = np.array([0.0, 0.0, 3000.0])  # beyond the wall's edge: a far blob through a gap
    zf, hitf = sphere_depth_mm(K, far, 40.0)
    gap = np.zeros(depth.shape, bool)
    x1, y1, x2, y2 = (int(v) for v in box_of(far, 60.0))
    gap[y1 + 120 : y2 + 120, x1 + 200 : x2 + 200] = True
    far_at = np.array([far[0] + 200 * far[2] / K.fx, far[1] + 120 * far[2] / K.fy, far[2]])
    zf, hitf = sphere_depth_mm(K, far_at, 40.0)
    depth[gap] = 3300.0
    depth[hitf] = zf[hitf]
    shadow = box_of((-450.0, 550.0, 2400.0), 40.0)  # a blob in a stereo shadow: no depth in or around it
    sx1, sy1, sx2, sy2 = (int(v) for v in shadow)
    depth[sy1 - 10 : sy2 + 10, sx1 - 10 : sx2 + 10] = 0.0
    frames = [make_frame(depth_mm=depth, index=k) for k in range(8)]
    boxes = [box_of(fruit, 35.0), box_of(huge, 150.0), patch, box_of(far_at, 40.0), shadow]
    measuring = Measuring(FixedBoxes(boxes), registry.load("samplers", "bbox-median"),
                          registry.load("sizers", "bbox-thin-lens"), depth_check=DepthCheck(TOMATO))
    stage = FruitStage(registry.load("trackers", "iou-3d", {"min_hits": 3}), FusionOptions())
    stats = SurveyStats()
    with CsvSink(tmp_path / "detections.csv") as csv_sink, FruitsSink(tmp_path / "fruits.csv") as fruits_sink:
        sinks = [csv_sink, fruits_sink]
        run(frames, measuring, sinks, stage, stats=stats)
        end = end_survey(sinks, stats, "complete", stage)
    rows = read_detections_csv(tmp_path / "detections.csv")
    assert len(rows) == len(boxes) * len(frames)  # nothing is dropped from the detections
    verdict = {(round(r["x1"]), round(r["y1"])): r["flags"] for r in rows}
    assert [verdict[round(b[0]), round(b[1])] for b in boxes] == [
        "", "not_fruit|implausible_size", "not_fruit|flat", "not_fruit|out_of_working_distance",
        "no_depth|depth_unchecked"]
    (only,) = read_fruits_csv(tmp_path / "fruits.csv")  # the blob without depth is no fruit of the table
    assert only.sized and only.width_mm == pytest.approx(70.0, abs=8.0)
    assert end.fruits is not None and end.fruits.not_fruit == 3 and stats.tracks_not_fruit == 3
    assert end.fruits.unverified == 1 and end.stats["tracks_unverified"] == 1
    assert stats.fruits == 1 and stats.not_fruit == 3 * len(frames)
    assert stats.sized == len(frames) and max(stats.widths_mm) < 120.0  # the summary sizes only the fruit
    assert end.stats["not_fruit"] == 3 * len(frames) and end.stats["tracks_not_fruit"] == 3


def test_real_spheres_pass_and_the_cabinet_fronts_behind_them_fail(shared_data):
    # Azure Kinect DK (ToF) frames: white spheres on a drawer unit, flat cabinet doors behind (see
    # shared/data/PROVENANCE.md). Boxes drawn by hand on the colour image; the factory intrinsics.
    folder = shared_data / "rgbd" / "azure_kinect_spheres"
    k = CameraIntrinsics(1920, 1080, 917.1, 917.0, 959.5, 539.5)
    spheres = [(956, 404, 60), (918, 504, 26)]  # the two whose depth is registered to the colour well
    cabinet_fronts = [(400, 400, 560, 560), (1160, 200, 1280, 320), (760, 560, 1060, 660), (1300, 500, 1420, 620)]
    boxes = [(x - r, y - r, x + r, y + r) for x, y, r in spheres] + cabinet_fronts
    for n in (0, 1):
        rgb = cv2.cvtColor(cv2.imread(str(folder / f"frame_0_{n}_color.png")), cv2.COLOR_BGR2RGB)
        depth = cv2.imread(str(folder / f"frame_0_{n}_depth.png"), cv2.IMREAD_UNCHANGED)
        frame = Frame(n, n / 30, rgb, depth, 0.001, k)
        assert verdicts(frame, detections(*boxes), DepthCheckOptions(enabled=True)) == (
            ["fruit"] * len(spheres) + ["not_fruit|flat"] * len(cabinet_fronts))


def test_a_fruit_seen_in_part_is_never_too_small_only_too_large():
    # A 14 mm sphere (under the 18 mm the profile allows) in front of a wall: too small when whole; when
    # the sizer says only part of it was seen, its size is a lower bound and it may be a larger fruit.
    small = np.array([0.0, 0.0, 600.0])
    depth, _ = sphere_on_wall_mm(K, small, 7.0, 700.0)
    frame = make_frame(depth_mm=depth)
    det = detections(box_of(small, 7.0))
    assert verdicts(frame, det) == ["not_fruit|implausible_size"]
    partial = replace(unsized(1), flags=np.array([int(Flag.PARTIAL)]))
    flags = DepthCheck(TOMATO).apply(frame, det, partial).flags
    assert not int(flags[0]) & int(Flag.IMPLAUSIBLE_SIZE)
    huge = np.array([0.0, 0.0, 1500.0])
    depth, _ = sphere_on_wall_mm(K, huge, 150.0, 2200.0)
    partial_huge = DepthCheck(TOMATO).apply(make_frame(depth_mm=depth), detections(box_of(huge, 150.0)), partial).flags
    assert Flag.describe(int(partial_huge[0])) == "partial|not_fruit|implausible_size"


def test_a_fruit_among_leaves_at_its_rim_depth_curves_as_a_fruit_a_mound_or_noise_does_not():
    from fieldsize.depth_check import _fruit_curvature

    # Held-out random scene 204: a ripe 40 mm fruit with leaves all round at the depth of its rim (no step
    # back along its outline) measured d = 0.0113 +- 0.0010 / mm, above a 120 mm fruit's 1/120 but not by
    # 3 standard errors: it was called flat and lost in every frame.
    assert _fruit_curvature((0.0113, 0.0010), 120.0, 3.0)
    assert not _fruit_curvature((0.0050, 0.0005), 120.0, 3.0)  # curving less than the largest fruit: a mound
    assert not _fruit_curvature((0.0090, 0.0040), 120.0, 3.0)  # curved only by noise (2.2 standard errors)
    assert not _fruit_curvature(None, 120.0, 3.0)
