"""The built-in plugins on small synthetic frames built here: discs of fruit colour, depth bumps on a plane."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import flat_wall_mm, make_detections, make_intrinsics, with_depth
from conftest import make_frame as frame_of
from pydantic import BaseModel, ValidationError

from fieldsize import registry
from fieldsize.errors import ConfigError
from fieldsize.geometry import deproject
from fieldsize.types import DepthSamples, Detections, Flag, Frame
from fieldsize_builtin._common import kmeans_1d
from fieldsize_builtin._color_ranges import ColorRange
from fieldsize_builtin.detectors.color import ColorDetector
from fieldsize_builtin.samplers.bbox_median import BBoxMedian
from fieldsize_builtin.samplers.center_point import CenterPoint
from fieldsize_builtin.samplers.kmeans_planar import KMeansPlanar
from fieldsize_builtin.sizers.bbox_thin_lens import BBoxThinLens
from fieldsize_builtin.sizers.depth_contour import DepthContour

W, H, F = 320, 240, 300.0
INTR = make_intrinsics(W, H, F)
VV, UU = np.mgrid[0:H, 0:W]
LEAF = (40, 130, 35)
RED = (200, 30, 30)
PLANE_MM = 900.0
OFFSET_MM = 4.2


def disc(u: float, v: float, r: float) -> np.ndarray:
    return (UU - u) ** 2 + (VV - v) ** 2 <= r * r


def truth_box(mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    return np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1], float)


def foliage(seed: int = 0, rgb: tuple[int, int, int] = LEAF) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(np.array(rgb) + rng.normal(0, 8, (H, W, 3)), 0, 255).astype(np.uint8)


def make_frame(color: np.ndarray | None = None, depth_mm: np.ndarray | None = None, scale: float = 0.001) -> Frame:
    depth_mm = flat_wall_mm(INTR, PLANE_MM) if depth_mm is None else depth_mm
    return frame_of(color, depth_mm=depth_mm, intrinsics=INTR, depth_scale=scale)


def hemisphere(depth_mm: np.ndarray, u: float, v: float, r_px: float, front_mm: float) -> np.ndarray:
    """Put a fruit-sized hemisphere (radius r_px * front / f in mm) with its apex at front_mm on the depth."""
    inside = disc(u, v, r_px)
    radius_mm = r_px * front_mm / F
    rho2 = ((UU - u) ** 2 + (VV - v) ** 2)[inside] / r_px**2
    depth_mm[inside] = front_mm + radius_mm * (1 - np.sqrt(1 - rho2))
    return inside


def boxes(*xyxy: np.ndarray | list[float]) -> Detections:
    return make_detections(*xyxy, class_name="tomato")


def grown(box: np.ndarray, margin: float) -> np.ndarray:
    return box + np.array([-margin, -margin, margin, margin])


# ---------------------------------------------------------------- detector


@pytest.fixture(scope="module")
def orchard() -> tuple[Frame, list[np.ndarray]]:
    """Three red/orange fruit with highlights, one cut by the left border, a green fruit and a red speck."""
    color = foliage()
    fruit = []
    for u, v, r, rgb in [(60.5, 60.5, 20, RED), (160, 130, 28, (230, 120, 30)), (250, 70, 24, (180, 20, 40))]:
        m = disc(u, v, r)
        color[m] = rgb
        color[disc(u - r / 3, v - r / 3, r / 5)] = 250  # specular highlight: white, unsaturated
        fruit.append(m)
    edge = disc(5, 200, 18)
    color[edge] = RED
    fruit.append(edge)
    color[disc(250, 190, 22)] = (150, 200, 40)  # green-stage fruit
    color[disc(120, 200, 4)] = RED  # a red speck below min_area_px
    return make_frame(color), fruit


def _match(det: Detections, truths: list[np.ndarray]) -> list[int]:
    """Index of the detection whose box is nearest each truth's box."""
    return [int(np.argmin(np.abs(det.xyxy - truth_box(t)).max(axis=1))) for t in truths]


def test_color_detector_finds_the_red_and_orange_fruit_with_boxes_within_2px(orchard):
    frame, fruit = orchard
    det = ColorDetector(ColorDetector.Config()).detect(frame)
    assert len(det) == 4  # not the green fruit, not the speck
    order = _match(det, fruit)
    assert sorted(order) == [0, 1, 2, 3]
    for i, truth in zip(order, fruit):
        assert np.abs(det.xyxy[i] - truth_box(truth)).max() <= 2
    assert set(det.class_name) == {"tomato"}
    assert det.mask is not None and det.mask.shape == (4, H, W)


def test_color_detector_masks_are_the_fruit_silhouette_including_the_highlight(orchard):
    frame, fruit = orchard
    det = ColorDetector(ColorDetector.Config()).detect(frame)
    for i, truth in zip(_match(det, fruit), fruit):
        iou = (det.mask[i] & truth).sum() / (det.mask[i] | truth).sum()
        assert iou > 0.97
    highlight = disc(160 - 28 / 3, 130 - 28 / 3, 28 / 5)
    assert det.mask[_match(det, fruit)[1]][highlight].all()


def test_color_detector_flags_only_the_fruit_cut_by_the_border(orchard):
    frame, fruit = orchard
    det = ColorDetector(ColorDetector.Config()).detect(frame)
    edge_cut = (det.flags & Flag.EDGE_CUT) != 0
    assert edge_cut.tolist() == [i == _match(det, fruit)[3] for i in range(len(det))]


def test_color_detector_finds_green_fruit_only_when_a_green_range_is_given(orchard):
    frame, _ = orchard
    green = ColorRange(hue_deg=(60.0, 100.0))
    det = ColorDetector(ColorDetector.Config(green_range=green, class_name="fruit")).detect(frame)
    assert len(det) == 5
    assert np.abs(det.xyxy - truth_box(disc(250, 190, 22))).max(axis=1).min() <= 2
    assert set(det.class_name) == {"fruit"}


def test_color_detector_area_window_drops_small_components(orchard):
    frame, _ = orchard
    assert len(ColorDetector(ColorDetector.Config(min_area_px=10)).detect(frame)) == 5  # the speck too
    assert len(ColorDetector(ColorDetector.Config(min_area_px=1500)).detect(frame)) == 2  # the two largest


def test_color_detector_downscaled_boxes_stay_within_2px(orchard):
    frame, fruit = orchard
    det = ColorDetector(ColorDetector.Config(downscale=2)).detect(frame)
    assert len(det) == 4
    for i, truth in zip(_match(det, fruit), fruit):
        assert np.abs(det.xyxy[i] - truth_box(truth)).max() <= 2
        assert (det.mask[i] & truth).sum() / (det.mask[i] | truth).sum() > 0.9


def test_color_detector_merges_touching_fruit_with_a_lower_confidence():
    color = foliage()
    color[disc(100, 120, 25) | disc(148, 120, 25)] = RED
    color[disc(240, 120, 25)] = RED
    det = ColorDetector(ColorDetector.Config()).detect(make_frame(color))
    assert len(det) == 2  # touching fruit are not split
    single = int(np.argmax(det.xyxy[:, 0]))
    assert det.confidence[single] > 0.97
    assert det.confidence[1 - single] < 0.93


def test_color_detector_otsu_on_lightness_drops_dark_red_background():
    color = foliage(rgb=(30, 90, 25))
    fruit = disc(120, 120, 25)
    color[fruit] = (240, 60, 50)
    color[disc(220, 120, 25)] = (100, 20, 15)  # dark, red-hued dead leaf: passes the colour test
    assert len(ColorDetector(ColorDetector.Config()).detect(make_frame(color))) == 2
    det = ColorDetector(ColorDetector.Config(otsu_lightness=True)).detect(make_frame(color))
    assert len(det) == 1
    assert np.abs(det.xyxy[0] - truth_box(fruit)).max() <= 2


def test_color_detector_with_nothing_to_find():
    det = ColorDetector(ColorDetector.Config()).detect(make_frame(foliage()))
    assert len(det) == 0


def test_color_detector_leaf_in_front_of_a_fruit_is_not_part_of_its_mask():
    color = foliage()
    fruit = disc(160, 120, 30)
    color[fruit] = RED
    leaf = (UU > 170) & (VV > 100) & (VV < 140)
    color[leaf] = LEAF
    det = ColorDetector(ColorDetector.Config()).detect(make_frame(color))
    assert len(det) == 1
    hidden = fruit & leaf
    assert hidden.sum() > 600
    assert (det.mask[0] & hidden).sum() <= 10  # closing rounds the notch's inner corners, nothing more
    assert np.abs(det.xyxy[0] - truth_box(fruit & ~leaf)).max() <= 2


# ---------------------------------------------------------------- samplers


@pytest.fixture(scope="module")
def bump_frame() -> tuple[Frame, np.ndarray]:
    """A 60 mm fruit (30 px radius) with its front at 600 mm in front of a plane at 900 mm."""
    depth = flat_wall_mm(INTR, PLANE_MM)
    inside = hemisphere(depth, 160, 120, 30, 600.0)
    return make_frame(depth_mm=depth), inside


def test_center_point_reads_the_box_centre_pixel(bump_frame):
    frame, inside = bump_frame
    box = truth_box(inside)
    s = CenterPoint(CenterPoint.Config()).sample(frame, boxes(box, grown(box, 10)))
    assert s.depth_mm.tolist() == [600.0, 600.0]
    np.testing.assert_allclose(s.pixel, [[160, 120], [160, 120]])
    assert s.flags.tolist() == [0, 0]
    assert s.valid_fraction.tolist() == [1.0, 1.0]


def test_center_point_fails_on_a_hole_unless_a_fallback_radius_is_set(bump_frame):
    frame, inside = bump_frame
    depth = frame.depth.copy()
    depth[119:122, 159:162] = 0  # 3x3 hole at the centre
    holed = with_depth(frame, depth)
    det = boxes(truth_box(inside))
    s = CenterPoint(CenterPoint.Config()).sample(holed, det)
    assert np.isnan(s.depth_mm[0]) and s.flags[0] & Flag.NO_DEPTH
    assert s.valid_fraction[0] == pytest.approx(1 - 9 / (61 * 61))
    s = CenterPoint(CenterPoint.Config(fallback_radius_px=2)).sample(holed, det)
    assert s.depth_mm[0] == 600.0 and s.flags[0] == 0
    s = CenterPoint(CenterPoint.Config(fallback_radius_px=1)).sample(holed, det)
    assert np.isnan(s.depth_mm[0])


def test_kmeans_planar_finds_the_front_surface_where_bbox_median_is_pulled_back(bump_frame):
    frame, inside = bump_frame
    box = truth_box(inside)
    det = boxes(box, grown(box, 10), grown(box, 25))
    median = BBoxMedian(BBoxMedian.Config()).sample(frame, det)
    planar = KMeansPlanar(KMeansPlanar.Config()).sample(frame, det)
    # the tight box's corners are background; looser boxes are mostly background
    assert median.depth_mm[0] > 620
    assert median.depth_mm[1:].tolist() == [PLANE_MM, PLANE_MM]
    np.testing.assert_allclose(planar.depth_mm, 600.0 + OFFSET_MM, atol=3.0)
    assert np.ptp(planar.depth_mm) < 0.01  # the background does not move it
    assert planar.region is not None
    assert not (planar.region & ~inside).any()  # it kept only fruit pixels
    assert planar.flags.tolist() == [0, 0, 0]


def test_kmeans_planar_adds_the_front_glass_offset(bump_frame):
    frame, inside = bump_frame
    det = boxes(grown(truth_box(inside), 10))
    with_offset = KMeansPlanar(KMeansPlanar.Config()).sample(frame, det).depth_mm[0]
    without = KMeansPlanar(KMeansPlanar.Config(front_glass_offset_mm=0.0)).sample(frame, det).depth_mm[0]
    assert with_offset - without == pytest.approx(4.2)


def test_kmeans_planar_gradient_filter_keeps_fewer_pixels_when_a_is_smaller(bump_frame):
    frame, inside = bump_frame
    det = boxes(grown(truth_box(inside), 10))
    kept = {a: KMeansPlanar(KMeansPlanar.Config(gradient_a=a)).sample(frame, det) for a in (0.0, 0.01, 1.0, 10.0)}
    counts = [int(s.region.sum()) for s in kept.values()]
    assert counts == sorted(counts) and counts[0] < counts[2] < counts[3]
    # flatter pixels are nearer the apex, so a stricter filter also reads nearer the front
    assert kept[0.01].depth_mm[0] < kept[10.0].depth_mm[0]
    # A = 10 keeps (almost) the whole foreground cluster: the pixels nearer than the first cluster boundary
    cluster = kmeans_1d(frame.depth[inside], 5)
    assert counts[3] <= int(cluster.counts[0])
    assert counts[3] > 0.9 * cluster.counts[0]


def test_kmeans_planar_is_deterministic():
    rng = np.random.default_rng(3)
    depth = flat_wall_mm(INTR, PLANE_MM) + rng.normal(0, 4, (H, W))
    inside = hemisphere(depth, 160, 120, 30, 650.0)
    depth[inside] += rng.normal(0, 2, inside.sum())
    frame = make_frame(depth_mm=depth)
    det = boxes(grown(truth_box(inside), 12))
    runs = [KMeansPlanar(KMeansPlanar.Config(attempts=3)).sample(frame, det) for _ in range(3)]
    assert len({r.depth_mm[0] for r in runs}) == 1
    assert all((r.region == runs[0].region).all() for r in runs)
    # the nearest of 5 clusters spans about a quarter of the 65 mm radius behind the apex
    assert 650.0 + OFFSET_MM < runs[0].depth_mm[0] < 650.0 + OFFSET_MM + 65.0 / 4


def test_kmeans_planar_flags_low_fill_and_no_depth(bump_frame):
    frame, inside = bump_frame
    box = truth_box(inside)
    depth = frame.depth.copy()
    depth[:, :155] = 0  # most of the box has no depth
    sparse = with_depth(frame, depth)
    s = KMeansPlanar(KMeansPlanar.Config()).sample(sparse, boxes(box, [10, 10, 40, 40]))
    assert s.valid_fraction[0] == pytest.approx(36 / 61)
    assert s.flags[0] == 0
    assert s.flags[1] == Flag.NO_DEPTH | Flag.LOW_DEPTH_FILL and np.isnan(s.depth_mm[1])
    s = KMeansPlanar(KMeansPlanar.Config(min_valid_fraction=0.7)).sample(sparse, boxes(box))
    assert s.flags[0] == Flag.LOW_DEPTH_FILL and np.isfinite(s.depth_mm[0])


def test_kmeans_planar_takes_a_leaf_in_front_of_the_fruit_as_the_foreground(bump_frame):
    """The paper's occlusion failure (seed 000, Fig. 10b): the nearest cluster is the leaf."""
    frame, inside = bump_frame
    depth = frame.depth.astype(float)
    leaf = (UU > 165) & (VV > 100) & (VV < 140)
    depth[leaf] = 560.0
    occluded = make_frame(depth_mm=depth)
    det = boxes(truth_box(inside))
    assert KMeansPlanar(KMeansPlanar.Config()).sample(occluded, det).depth_mm[0] == pytest.approx(564.2)
    assert CenterPoint(CenterPoint.Config()).sample(occluded, det).depth_mm[0] == 600.0


def test_bbox_median_inner_fraction_and_region(bump_frame):
    frame, inside = bump_frame
    box = truth_box(inside)
    s = BBoxMedian(BBoxMedian.Config(inner_fraction=0.5)).sample(frame, boxes(grown(box, 10)))
    inner = frame.depth[100:140, 140:180]  # the central 40 of 81 pixels each way
    assert s.depth_mm[0] == float(np.median(inner))
    assert s.region[0].sum() == inner.size
    assert s.valid_fraction[0] == 1.0


def test_samplers_return_empty_samples_for_no_detections(bump_frame):
    frame, _ = bump_frame
    for sampler in (CenterPoint, BBoxMedian, KMeansPlanar):
        assert len(sampler(sampler.Config()).sample(frame, Detections.empty())) == 0


def test_kmeans_1d_finds_the_optimum_on_small_data():
    values = np.array([3, 4, 4, 5, 20, 21, 22, 22, 50, 51, 90], np.uint16)
    got = kmeans_1d(values, 3)
    # the optimum by brute force over all ways to cut the sorted values into 3 intervals
    x = np.sort(values).astype(float)
    best = min(
        sum(((p - p.mean()) ** 2).sum() for p in np.split(x, cuts))
        for cuts in itertools.combinations(range(1, x.size), 2)
    )
    assert got.inertia == pytest.approx(best)
    assert kmeans_1d(np.array([7, 7, 7], np.uint16), 5).centers.tolist() == [7.0]
    assert kmeans_1d(np.array([], np.uint16), 5) is None
    two = kmeans_1d(np.array([100] * 50 + [300] * 10), 2)
    assert two.centers.tolist() == [100.0, 300.0] and two.counts.tolist() == [50, 10]
    assert two.upper.tolist() == [100.0, 300.0]


# ---------------------------------------------------------------- sizers


def _samples(depth: list[float], pixel: list[list[float]]) -> DepthSamples:
    return DepthSamples(np.array(depth), np.ones(len(depth)), np.array(pixel, float))


def test_bbox_thin_lens_is_the_pinhole_relation():
    intr = make_intrinsics(W, H, 300.0, 320.0, cx=150.0, cy=110.0)
    frame = frame_of(intrinsics=intr)
    det = boxes([100, 50, 160, 90], [10, 10, 30, 40])
    samples = _samples([500.0, np.nan], [[129.5, 69.5], [19.5, 24.5]])
    m = BBoxThinLens(BBoxThinLens.Config()).size(frame, det, samples)
    assert m.width_mm[0] == pytest.approx(500 * 60 / 300.0)
    assert m.height_mm[0] == pytest.approx(500 * 40 / 320.0)
    np.testing.assert_allclose(m.center_mm[0], [500 * (129.5 - 150) / 300, 500 * (69.5 - 110) / 320, 500])
    np.testing.assert_allclose(m.center_mm[0], deproject(intr, [[129.5, 69.5]], [500.0])[0])
    assert np.isnan(m.width_mm[1]) and np.isnan(m.height_mm[1]) and np.isnan(m.center_mm[1]).all()


@pytest.fixture(scope="module")
def flat_disc() -> tuple[Frame, np.ndarray]:
    """A flat 60 mm disc at 500 mm on the optical axis: 36 px across at f = 300 (centred between pixels)."""
    depth = flat_wall_mm(INTR, PLANE_MM)
    inside = disc(INTR.cx, INTR.cy, 18)
    depth[inside] = 500.0
    return make_frame(depth_mm=depth), inside


def test_depth_contour_recovers_the_diameter_where_the_box_is_loose(flat_disc):
    frame, inside = flat_disc
    det = boxes(grown(truth_box(inside), 15))
    samples = CenterPoint(CenterPoint.Config()).sample(frame, det)
    contour = DepthContour(DepthContour.Config()).size(frame, det, samples)
    box = BBoxThinLens(BBoxThinLens.Config()).size(frame, det, samples)
    assert contour.width_mm[0] == pytest.approx(60.0, rel=0.03)
    assert contour.height_mm[0] == pytest.approx(60.0, rel=0.03)
    assert box.width_mm[0] == pytest.approx(110.0)  # (36 + 30) px * 500 / 300
    assert contour.flags[0] == 0
    np.testing.assert_allclose(contour.center_mm[0], [0.0, 0.0, 500.0], atol=1e-9)


def test_depth_contour_uses_the_largest_contour_of_the_near_cluster(flat_disc):
    frame, inside = flat_disc
    depth = frame.depth.copy()
    depth[100:103, 180:183] = 500  # a speck at the fruit's depth, not attached to it
    specked = with_depth(frame, depth)
    det = boxes(grown(truth_box(inside), 20))
    samples = _samples([500.0], [[INTR.cx, INTR.cy]])
    m = DepthContour(DepthContour.Config()).size(specked, det, samples)
    assert m.width_mm[0] == pytest.approx(60.0)


def test_depth_contour_falls_back_to_the_box_without_depth(flat_disc):
    frame, inside = flat_disc
    empty = with_depth(frame, np.zeros_like(frame.depth))
    det = boxes(truth_box(inside), truth_box(inside))
    samples = _samples([500.0, np.nan], [[INTR.cx, INTR.cy]] * 2)
    m = DepthContour(DepthContour.Config()).size(empty, det, samples)
    assert m.flags.tolist() == [int(Flag.SIZE_FALLBACK), 0]
    assert m.width_mm[0] == pytest.approx(60.0)  # the tight box: 36 px at 500 mm
    assert np.isnan(m.width_mm[1]) and np.isnan(m.center_mm[1]).all()


def test_sizers_return_empty_measurements_for_no_detections(flat_disc):
    frame, _ = flat_disc
    for sizer in (BBoxThinLens, DepthContour):
        assert len(sizer(sizer.Config()).size(frame, Detections.empty(), DepthSamples.empty())) == 0


def test_kmeans_planar_and_depth_contour_end_to_end_on_a_detected_fruit():
    color = foliage()
    depth = flat_wall_mm(INTR, PLANE_MM)
    inside = hemisphere(depth, INTR.cx, INTR.cy, 30, 600.0)
    color[inside] = RED
    frame = make_frame(color, depth)
    det = ColorDetector(ColorDetector.Config()).detect(frame)
    samples = KMeansPlanar(KMeansPlanar.Config()).sample(frame, det)
    m = DepthContour(DepthContour.Config()).size(frame, det, samples)
    assert len(m) == 1
    # 60 px across at the sampled surface depth: slightly under the 61.6 mm fruit (surface, not centre depth)
    assert m.width_mm[0] == pytest.approx(60 * samples.depth_mm[0] / F)
    assert m.center_mm[0, 2] == samples.depth_mm[0]
    np.testing.assert_allclose(m.center_mm[0, :2], 0.0, atol=1e-9)


# ---------------------------------------------------------------- configs and registry

PLUGINS = {
    ("detectors", "color"): ColorDetector,
    ("samplers", "center-point"): CenterPoint,
    ("samplers", "bbox-median"): BBoxMedian,
    ("samplers", "kmeans-planar"): KMeansPlanar,
    ("sizers", "bbox-thin-lens"): BBoxThinLens,
    ("sizers", "depth-contour"): DepthContour,
}


@pytest.mark.parametrize("kind,name", list(PLUGINS))
def test_registry_loads_each_builtin_through_its_entry_point(kind, name):
    plugin = registry.load(kind, name)
    assert type(plugin) is PLUGINS[(kind, name)]
    assert isinstance(plugin.config, PLUGINS[(kind, name)].Config)


@pytest.mark.parametrize("model", [*(cls.Config for cls in PLUGINS.values()), ColorRange])
def test_every_option_is_described_and_unknown_ones_are_rejected(model: type[BaseModel]):
    for name, info in model.model_fields.items():
        assert info.description, f"{model.__qualname__}.{name} has no description"
    with pytest.raises(ValidationError, match="extra"):
        model.model_validate({"no_such_option": 1, **({"hue_deg": [0, 10]} if model is ColorRange else {})})


@pytest.mark.parametrize(
    "kind,name,options,path",
    [
        ("samplers", "kmeans-planar", {"k": 0}, "sampler.options.k"),
        ("samplers", "kmeans-planar", {"gradient_a": -1}, "sampler.options.gradient_a"),
        ("samplers", "kmeans-planar", {"min_valid_fraction": 1.5}, "sampler.options.min_valid_fraction"),
        ("samplers", "bbox-median", {"inner_fraction": 0}, "sampler.options.inner_fraction"),
        ("samplers", "center-point", {"fallback_radius_px": -1}, "sampler.options.fallback_radius_px"),
        ("sizers", "depth-contour", {"k": 1}, "sizer.options.k"),
        ("detectors", "color", {"downscale": 8}, "detector.options.downscale"),
        ("detectors", "color", {"ranges": []}, "detector.options.ranges"),
        ("detectors", "color", {"ranges": [{"hue_deg": [0, 400]}]}, "detector.options.ranges.0.hue_deg.1"),
        ("detectors", "color", {"green_range": {"hue_deg": [60, 90], "value": [0.8, 0.2]}}, "detector.options"),
        ("detectors", "color", {"min_area_px": 500, "max_area_px": 100}, "detector.options"),
        ("detectors", "color", {"colour": "red"}, "detector.options.colour: unknown option"),
    ],
)
def test_bad_options_raise_config_errors_naming_the_option(kind, name, options, path):
    with pytest.raises(ConfigError) as err:
        registry.load(kind, name, options)
    assert str(err.value).startswith(path)


def test_configs_are_frozen_and_dump_their_defaults():
    cfg = KMeansPlanar.Config()
    with pytest.raises(ValidationError):
        cfg.k = 3  # type: ignore[misc]
    assert cfg.model_dump() == {
        "k": 5,
        "gradient_a": 0.01,
        "front_glass_offset_mm": 4.2,
        "min_pixels": 10,
        "min_valid_fraction": 0.3,
        "max_iter": 30,
        "attempts": 1,
        "seed": 0,
    }
    assert ColorDetector.Config().model_dump(mode="json")["ranges"][0]["hue_deg"] == [330.0, 40.0]
