"""Seed 003's location methods on ray-cast frames built here: a red sphere, a leaf, a background board.

Method 1 is `bbox-median`; methods 2 and 3 are `color-median` and `color-kmeans-median`; 4 and 5 are
`dbscan-median` without and with its colour filter; 6 and 7 are `dbscan-median` + `points-box`.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import make_detections, make_frame, make_intrinsics, sphere_on_wall_mm, with_depth
from pydantic import BaseModel, ValidationError

from fieldsize import registry
from fieldsize.errors import ConfigError
from fieldsize.types import DepthSamples, Detections, Flag, Frame
from fieldsize_builtin.samplers.bbox_median import BBoxMedian
from fieldsize_builtin.samplers.color_kmeans_median import ColorKMeansMedian
from fieldsize_builtin.samplers.color_median import ColorFilterConfig, ColorMedian
from fieldsize_builtin.samplers.dbscan_median import DbscanMedian, thin_to_grid
from fieldsize_builtin.sizers.points_box import PointsBox

W, H, F = 320, 240, 400.0  # 1 px is 1 mm at 400 mm
INTR = make_intrinsics(W, H, F)
VV, UU = np.mgrid[0:H, 0:W]
RED = (200, 30, 30)
LEAF = (40, 130, 35)
BOARD_MM = 900.0
FRUIT_CENTER = np.array([0.0, 0.0, 430.0])  # a 60 mm sphere with its front at 400 mm
FRUIT_R = 30.0


def truth_box(mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    return np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1], float)


def grown(box: np.ndarray, margin: float) -> np.ndarray:
    return box + np.array([-margin, -margin, margin, margin])


def boxes(*xyxy: np.ndarray, mask: np.ndarray | None = None) -> Detections:
    return make_detections(*xyxy, class_name="strawberry", mask=mask)


class Scene:
    """A board of noisy green foliage at 900 mm with a red ray-cast sphere in front of it."""

    def __init__(self, center: np.ndarray = FRUIT_CENTER, radius: float = FRUIT_R) -> None:
        rng = np.random.default_rng(0)
        self.color = np.clip(np.array(LEAF) + rng.normal(0, 8, (H, W, 3)), 0, 255).astype(np.uint8)
        self.depth, self.silhouette = sphere_on_wall_mm(INTR, center, radius, BOARD_MM)  # ray-cast
        self.color[self.silhouette] = RED
        self.fruit = self.silhouette.copy()  # the fruit pixels still visible

    def paint(self, where: np.ndarray, rgb: tuple[int, int, int], depth_mm: float | np.ndarray) -> None:
        self.color[where] = rgb
        self.depth[where] = depth_mm if np.isscalar(depth_mm) else np.asarray(depth_mm)[where]
        self.fruit &= ~where

    def frame(self) -> Frame:
        return make_frame(self.color, depth_mm=self.depth, intrinsics=INTR)

    def fruit_median(self) -> float:
        return float(np.median(np.round(self.depth[self.fruit])))


def leaf_in_front(scene: Scene, depth_mm: float = 370.0) -> np.ndarray:
    """A green leaf over the fruit's lower right, reaching past it onto the board."""
    leaf = (UU > INTR.cx + 8) & (UU < INTR.cx + 45) & (VV > INTR.cy + 8) & (VV < INTR.cy + 45)
    scene.paint(leaf, LEAF, depth_mm)
    return leaf


@pytest.fixture(scope="module")
def leafy() -> tuple[Scene, Frame, np.ndarray]:
    scene = Scene()
    leaf_in_front(scene)
    return scene, scene.frame(), truth_box(scene.silhouette)


# ---------------------------------------------------------------- method 2: colour filter


def test_color_median_holds_on_the_fruit_where_bbox_median_is_pulled_off_it(leafy):
    scene, frame, box = leafy
    det = boxes(grown(box, 8), grown(box, 15))
    median = BBoxMedian(BBoxMedian.Config()).sample(frame, det)
    color = ColorMedian(ColorMedian.Config()).sample(frame, det)
    truth = scene.fruit_median()
    assert truth == 407.0
    assert median.depth_mm[0] == truth + 8  # board behind, leaf in front: the median is robust, not immune
    assert median.depth_mm[1] == BOARD_MM  # once the board is most of the box
    assert color.depth_mm.tolist() == [truth, truth]
    assert (color.region == scene.fruit).all(axis=(1, 2)).all()  # exactly the visible fruit
    assert color.flags.tolist() == [0, 0]
    np.testing.assert_allclose(color.pixel, [[INTR.cx, INTR.cy]] * 2)


def test_color_median_can_take_the_detectors_mask_instead_of_the_colour():
    scene = Scene()
    highlight = (UU - INTR.cx + 8) ** 2 + (VV - INTR.cy + 8) ** 2 <= 12**2
    scene.color[highlight] = 250  # white: unsaturated, fails the colour test
    frame = scene.frame()
    box = truth_box(scene.silhouette)
    by_colour = ColorMedian(ColorMedian.Config()).sample(frame, boxes(box))
    assert not (by_colour.region[0] & highlight).any()
    masked = boxes(box, mask=scene.silhouette[None])
    by_mask = ColorMedian(ColorMedian.Config(use_detector_mask=True)).sample(frame, masked)
    assert (by_mask.region[0] == scene.silhouette).all()
    assert by_mask.depth_mm[0] == float(np.median(frame.depth[scene.silhouette]))
    assert by_mask.depth_mm[0] < by_colour.depth_mm[0]  # the highlight is on the fruit's front
    with pytest.raises(ConfigError, match="^sampler.options.use_detector_mask: the detector gives no masks"):
        ColorMedian(ColorMedian.Config(use_detector_mask=True)).sample(frame, boxes(box))


def test_color_median_ranges_choose_which_colours_are_fruit(leafy):
    scene, frame, box = leafy
    green = ColorMedian.Config(ranges=[{"hue_deg": (90.0, 150.0)}])
    s = ColorMedian(green).sample(frame, boxes(box))
    in_box = np.zeros((H, W), bool)
    in_box[boxes(box).box_slices(0, frame.shape)] = True
    assert (s.region[0] == in_box & ~scene.fruit).all()  # the leaf and the board, not the fruit


# ---------------------------------------------------------------- method 3: colour, then 1-D k-means


def red_patch_scene(width_px: int) -> tuple[Scene, np.ndarray]:
    """The fruit in a box whose right part shows a red object on the board (at 900 mm)."""
    scene = Scene()
    box = grown(truth_box(scene.silhouette), 12)
    patch = (UU >= box[2] - width_px) & (UU < box[2]) & (VV >= box[1]) & (VV < box[3]) & ~scene.silhouette
    scene.paint(patch, (190, 25, 35), BOARD_MM)
    return scene, box


def test_color_kmeans_median_holds_where_a_red_background_patch_pulls_color_median():
    scene, box = red_patch_scene(width_px=26)
    frame = scene.frame()
    patch = (frame.depth == BOARD_MM) & (ColorMedian(ColorMedian.Config()).sample(frame, boxes(box)).region[0])
    assert 0.5 < patch.sum() / scene.fruit.sum() < 0.95  # red board pixels that pass the colour test
    truth = scene.fruit_median()
    color = ColorMedian(ColorMedian.Config()).sample(frame, boxes(box))
    assert color.depth_mm[0] == truth + 8  # pulled back, though fewer red board pixels than fruit ones
    for cluster in ("largest", "nearest"):
        s = ColorKMeansMedian(ColorKMeansMedian.Config(cluster=cluster)).sample(frame, boxes(box))
        assert s.depth_mm[0] == truth
        assert (s.region[0] == scene.fruit).all()


def test_color_kmeans_median_keeps_the_largest_cluster_unless_told_the_nearest():
    scene, box = red_patch_scene(width_px=80)  # the whole board in the box is red: more than the fruit
    frame = scene.frame()
    largest = ColorKMeansMedian(ColorKMeansMedian.Config()).sample(frame, boxes(box))
    nearest = ColorKMeansMedian(ColorKMeansMedian.Config(cluster="nearest")).sample(frame, boxes(box))
    assert largest.depth_mm[0] == BOARD_MM
    assert nearest.depth_mm[0] == scene.fruit_median()


def test_color_kmeans_median_k2_on_a_clean_fruit_keeps_its_front_part():
    """With nothing to remove, k = 2 still splits the fruit's own depths; the front part is the larger."""
    scene = Scene()
    frame = scene.frame()
    box = truth_box(scene.silhouette)
    front = ColorKMeansMedian(ColorKMeansMedian.Config()).sample(frame, boxes(box))
    whole = ColorMedian(ColorMedian.Config()).sample(frame, boxes(box))
    assert 400 < front.depth_mm[0] < whole.depth_mm[0]
    assert 0.5 < front.region.sum() / whole.region.sum() < 1
    near_half = scene.silhouette & (frame.depth <= frame.depth[front.region[0]].max())
    assert (front.region[0] == near_half).all()


# ---------------------------------------------------------------- methods 4 and 5: DBSCAN of 3D points


@pytest.mark.parametrize("color_filter", [False, True])
def test_dbscan_median_separates_the_fruit_from_a_leaf_in_front_and_the_board_behind(leafy, color_filter):
    scene, frame, box = leafy
    det = boxes(grown(box, 3))
    s = DbscanMedian(DbscanMedian.Config(color_filter=color_filter)).sample(frame, det)
    region = s.region[0]
    assert not (region & ~scene.fruit).any()  # neither leaf nor board
    grid = thin_to_grid(scene.fruit & (frame.depth > 0), 2000)
    assert region.sum() > 0.95 * grid.sum()
    assert abs(s.depth_mm[0] - scene.fruit_median()) <= 1.0
    assert s.flags[0] == 0
    np.testing.assert_allclose(s.pixel[0], [INTR.cx, INTR.cy])  # the box centre pixel


def test_dbscan_median_cluster_rules(leafy):
    scene, frame, box = leafy
    tight, loose = boxes(grown(box, 3)), boxes(grown(box, 15))

    def depth(box_det: Detections, **options: object) -> float:
        return float(DbscanMedian(DbscanMedian.Config(**options)).sample(frame, box_det).depth_mm[0])

    truth = scene.fruit_median()
    assert depth(tight, cluster="nearest") == 370.0  # the leaf
    assert abs(depth(tight, cluster="nearest", color_filter=True) - truth) <= 1
    assert depth(loose) == BOARD_MM  # the board outnumbers the fruit in a loose box
    assert abs(depth(loose, cluster="center") - truth) <= 1
    assert abs(depth(loose, color_filter=True) - truth) <= 1


def test_dbscan_median_keeps_a_leaf_touching_the_fruit_unless_the_colour_filter_removes_it():
    """The paper's Fig. 5c and 5e: clustering alone keeps leaves close to the berry; colour drops them."""
    scene = Scene()
    fruit_z = scene.depth.copy()
    touching = scene.silhouette & (UU > INTR.cx + 10) & (VV < INTR.cy - 5)
    scene.paint(touching, LEAF, fruit_z - 2.0)  # a leaf lying on the fruit
    frame = scene.frame()
    det = boxes(truth_box(scene.silhouette))
    m4 = DbscanMedian(DbscanMedian.Config(max_points=100_000)).sample(frame, det)
    m5 = DbscanMedian(DbscanMedian.Config(max_points=100_000, color_filter=True)).sample(frame, det)
    assert (m4.region[0] & touching).sum() == touching.sum()
    assert not (m5.region[0] & touching).any()
    assert (m5.region[0] == scene.fruit).all()


def test_dbscan_median_thins_large_boxes_to_a_regular_grid(leafy):
    scene, frame, box = leafy
    det = boxes(grown(box, 3))
    full = DbscanMedian(DbscanMedian.Config(max_points=100_000)).sample(frame, det)
    thin = DbscanMedian(DbscanMedian.Config(max_points=500)).sample(frame, det)
    assert (full.region[0] == scene.fruit).all()
    assert thin.region[0].sum() <= 500
    assert not (thin.region[0] & ~full.region[0]).any()
    assert abs(thin.depth_mm[0] - full.depth_mm[0]) <= 1.0
    candidates = np.ones((50, 40), bool)
    kept = thin_to_grid(candidates, 100)
    assert kept.sum() == 80 and kept[::5, ::5].all()  # 5 x 5 strides: 10 x 8 <= 100 < 13 x 8 (4 x 5)
    kept = thin_to_grid(candidates, 110)
    assert kept.sum() == 104 and kept[::4, ::5].all()
    assert thin_to_grid(candidates, 2000).all()


# ---------------------------------------------------------------- failure modes


SAMPLERS = {
    "color-median": (ColorMedian, {}),
    "color-kmeans-median": (ColorKMeansMedian, {}),
    "dbscan-median": (DbscanMedian, {}),
    "dbscan-median+colour": (DbscanMedian, {"color_filter": True}),
}


@pytest.mark.parametrize("name", list(SAMPLERS))
def test_samplers_flag_no_depth_without_valid_depth_and_without_fruit_colour(name, leafy):
    scene, frame, box = leafy
    cls, options = SAMPLERS[name]
    sampler = cls(cls.Config(**options))
    depth = frame.depth.copy()
    depth[scene.silhouette] = 0  # the fruit gave no depth (too far, too dark)
    no_fruit_depth = with_depth(frame, depth)
    green_only = boxes(np.array([10.0, 10.0, 60.0, 60.0]))  # board, no red
    s = sampler.sample(no_fruit_depth, boxes(box))
    colour_used = name != "dbscan-median"
    if colour_used:
        assert s.flags[0] == Flag.NO_DEPTH and np.isnan(s.depth_mm[0]) and not s.region[0].any()
    else:
        assert s.flags[0] == 0 and s.depth_mm[0] == BOARD_MM  # method 4 takes whatever has depth: the board
    s = sampler.sample(frame, green_only)
    assert (s.flags[0] == Flag.NO_DEPTH) == colour_used
    empty = with_depth(frame, np.zeros_like(frame.depth))
    s = sampler.sample(empty, boxes(box, grown(box, 5)))
    assert s.flags.tolist() == [int(Flag.NO_DEPTH)] * 2
    assert np.isnan(s.depth_mm).all() and s.valid_fraction.tolist() == [0.0, 0.0]
    assert len(sampler.sample(frame, Detections.empty())) == 0


def test_dbscan_median_flags_no_depth_when_every_point_is_noise(leafy):
    _, frame, _ = leafy
    depth = np.zeros_like(frame.depth)
    depth[::12, ::12] = 600  # points 18 mm apart: none has a neighbour within 8 mm
    sparse = with_depth(frame, depth)
    det = boxes(np.array([100.0, 60.0, 220.0, 180.0]), np.array([100.0, 60.0, 110.0, 70.0]))
    s = DbscanMedian(DbscanMedian.Config()).sample(sparse, det)
    assert s.flags.tolist() == [int(Flag.NO_DEPTH)] * 2  # all noise; fewer points than min_samples
    assert DbscanMedian(DbscanMedian.Config(eps_mm=30)).sample(sparse, det).flags.tolist() == [0, int(Flag.NO_DEPTH)]


# ---------------------------------------------------------------- methods 6 and 7: 3D box of the points


@pytest.fixture(scope="module")
def lone_fruit() -> tuple[Scene, Frame, np.ndarray]:
    """The sphere off the optical axis (centre at x = 25, y = -15 mm), nothing in front."""
    scene = Scene(center=np.array([25.0, -15.0, 430.0]))
    return scene, scene.frame(), truth_box(scene.silhouette)


@pytest.mark.parametrize("color_filter", [False, True])
def test_points_box_recovers_the_spheres_width_and_height_from_its_visible_cap(lone_fruit, color_filter):
    scene, frame, box = lone_fruit
    det = boxes(grown(box, 3))
    samples = DbscanMedian(DbscanMedian.Config(color_filter=color_filter)).sample(frame, det)
    m = PointsBox(PointsBox.Config()).size(frame, det, samples)
    # pixel centres fall short of the silhouette by about a pixel (1.07 mm at the rim), more when thinned
    assert 56.5 < m.width_mm[0] < 60.0 and 56.5 < m.height_mm[0] < 60.0
    np.testing.assert_allclose(m.center_mm[0, :2], [25.0, -15.0], atol=1.0)
    front, rim = frame.depth[scene.silhouette].min(), 430.0  # the visible cap spans the front half in z
    assert m.center_mm[0, 2] == pytest.approx((front + rim) / 2, abs=1.5)
    assert m.flags[0] == 0


def test_points_box_centre_depth_options(lone_fruit):
    _, frame, box = lone_fruit
    det = boxes(box)
    samples = ColorMedian(ColorMedian.Config()).sample(frame, det)
    z = {
        option: PointsBox(PointsBox.Config(center_z=option)).size(frame, det, samples).center_mm[0, 2]
        for option in ("box", "sampled", "front-plus-radius")
    }
    assert z["sampled"] == samples.depth_mm[0]
    assert z["front-plus-radius"] == pytest.approx(430.0, abs=1.5)  # the sphere's centre
    # most of a cap's pixels face the camera: their median is nearer than the middle of the z extent
    assert z["sampled"] < z["box"] < z["front-plus-radius"]


def test_points_box_percentile_resists_a_stray_point_and_shrinks_the_box(lone_fruit):
    scene, frame, box = lone_fruit
    det = boxes(box)
    region = scene.silhouette.copy()
    stray = (int(box[1]) - 20, int(box[2]) + 30)  # a board pixel 30 px right of the fruit
    region[stray] = True

    def samples(pixels: np.ndarray) -> DepthSamples:
        return DepthSamples([430.0], [1.0], [[INTR.cx, INTR.cy]], region=pixels[None])

    plain = PointsBox(PointsBox.Config()).size(frame, det, samples(region))
    trimmed = PointsBox(PointsBox.Config(percentile=1.0)).size(frame, det, samples(region))
    clean = PointsBox(PointsBox.Config()).size(frame, det, samples(scene.silhouette))
    assert plain.width_mm[0] > 150 and plain.height_mm[0] > 80  # the board pixel is 900 mm away
    # 1 % off each end of a disc's evenly spread points removes about 6.5 % of its diameter
    assert trimmed.width_mm[0] / clean.width_mm[0] == pytest.approx(0.935, abs=0.02)
    assert trimmed.height_mm[0] / clean.height_mm[0] == pytest.approx(0.935, abs=0.02)


def test_points_box_falls_back_to_the_thin_lens_box_without_region_points(lone_fruit):
    _, frame, box = lone_fruit
    det = boxes(box, box, box)
    few = np.zeros((3, H, W), bool)
    few[0, 100, 150:155] = True  # 5 points, fewer than min_points
    samples = DepthSamples([430.0, 430.0, np.nan], [1.0] * 3, [[INTR.cx, INTR.cy]] * 3, region=few)
    m = PointsBox(PointsBox.Config()).size(frame, det, samples)
    assert m.flags.tolist() == [int(Flag.SIZE_FALLBACK)] * 2 + [0]
    assert m.width_mm[:2].tolist() == pytest.approx([430.0 * (box[2] - box[0]) / F] * 2)
    assert np.isnan(m.width_mm[2]) and np.isnan(m.center_mm[2]).all()
    assert PointsBox(PointsBox.Config(min_points=5)).size(frame, det, samples).flags[0] == 0
    no_region = DepthSamples([430.0], [1.0], [[INTR.cx, INTR.cy]])
    m = PointsBox(PointsBox.Config()).size(frame, boxes(box), no_region)
    assert m.flags[0] == Flag.SIZE_FALLBACK and m.height_mm[0] == pytest.approx(430.0 * (box[3] - box[1]) / F)
    assert len(PointsBox(PointsBox.Config()).size(frame, Detections.empty(), DepthSamples.empty())) == 0


# ---------------------------------------------------------------- configs and registry

PLUGINS = {
    ("samplers", "color-median"): ColorMedian,
    ("samplers", "color-kmeans-median"): ColorKMeansMedian,
    ("samplers", "dbscan-median"): DbscanMedian,
    ("sizers", "points-box"): PointsBox,
}


@pytest.mark.parametrize("kind,name", list(PLUGINS))
def test_registry_loads_each_seed003_plugin_through_its_entry_point(kind, name):
    plugin = registry.load(kind, name)
    assert type(plugin) is PLUGINS[(kind, name)]


@pytest.mark.parametrize("model", [*(cls.Config for cls in PLUGINS.values()), ColorFilterConfig])
def test_every_option_is_described_and_unknown_ones_are_rejected(model: type[BaseModel]):
    for name, info in model.model_fields.items():
        assert info.description, f"{model.__qualname__}.{name} has no description"
    with pytest.raises(ValidationError, match="extra"):
        model.model_validate({"no_such_option": 1})


@pytest.mark.parametrize(
    "kind,name,options,path",
    [
        ("samplers", "color-median", {"ranges": []}, "sampler.options.ranges"),
        ("samplers", "color-kmeans-median", {"k": 1}, "sampler.options.k"),
        ("samplers", "color-kmeans-median", {"cluster": "smallest"}, "sampler.options.cluster"),
        ("samplers", "dbscan-median", {"eps_mm": 0}, "sampler.options.eps_mm"),
        ("samplers", "dbscan-median", {"max_points": 5}, "sampler.options.max_points"),
        ("sizers", "points-box", {"percentile": 50}, "sizer.options.percentile"),
        ("sizers", "points-box", {"center_z": "middle"}, "sizer.options.center_z"),
    ],
)
def test_bad_options_raise_config_errors_naming_the_option(kind, name, options, path):
    with pytest.raises(ConfigError) as err:
        registry.load(kind, name, options)
    assert str(err.value).startswith(path)
