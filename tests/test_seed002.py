"""Seed 002 (on-tree mango sizing with a Kinect v2): the colour detector's Lab, stalk and ellipse steps,
the centre-window sampler, the ellipse-fit sizer and the mango profile, on synthetic frames built here.

Scenes are lit fruit on dark foliage, as in the paper's night images.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import flat_wall_mm, make_intrinsics
from conftest import make_frame as frame_of
from pydantic import BaseModel, ValidationError

from fieldsize import profile, registry
from fieldsize.errors import ConfigError
from fieldsize.types import CameraIntrinsics, DepthSamples, Detections, Flag, Frame
from fieldsize_builtin._common import moment_ellipse
from fieldsize_builtin.detectors.color import ColorDetector, EllipseTests, stalk_filter
from fieldsize_builtin.samplers.center_window import CenterWindow
from fieldsize_builtin.sizers.bbox_thin_lens import BBoxThinLens
from fieldsize_builtin.sizers.ellipse_fit import EllipseFit

W, H, F = 320, 240, 300.0
INTR = make_intrinsics(W, H, F)
VV, UU = np.mgrid[0:H, 0:W]
CANOPY = (40, 70, 30)  # unlit foliage: dark
MANGO = (145, 155, 105)  # L* 62, a* -12, b* 25: inside the paper's a*/b* window
BRIGHT_LEAF = (105, 165, 115)  # a* -30: too green
YELLOW_LEAF = (165, 150, 70)  # b* 43: too yellow

# The paper's chain on this test camera: no HSV gate, Otsu on L*, a*/b* window, area opening and hole
# closing at 300 px, stalk filter w = 8, the four ellipse tests with the paper's numbers.
SEED_002 = {
    "ranges": [{"hue_deg": [0, 360], "saturation": [0, 1], "value": [0, 1]}],
    "otsu_lightness": True,
    "lab_a": [-25, 25],
    "lab_b": [-20, 35],
    "open_px": 0,
    "close_px": 0,
    "min_area_px": 300,
    "fill_holes_px": 300,
    "stalk_filter_px": 8,
    "ellipse_tests": {"area_px": [1000, 8000]},
    "class_name": "mango",
}


def ellipse(u: float, v: float, a: float, b: float, angle_deg: float = 0.0) -> np.ndarray:
    """Pixels inside an ellipse with semi-axes a (along angle_deg from +x, towards +y) and b."""
    t = math.radians(angle_deg)
    x, y = UU - u, VV - v
    return ((x * math.cos(t) + y * math.sin(t)) / a) ** 2 + ((y * math.cos(t) - x * math.sin(t)) / b) ** 2 <= 1


def hanging_mango(u: float, v: float) -> np.ndarray:
    """A mango hanging vertically: 48 px wide, 60 px long (eccentricity 0.6)."""
    return ellipse(u, v, 30, 24, 90)


def extent(mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    return np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1], float)


def night_scene(*shapes: tuple[np.ndarray, tuple[int, int, int]], seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    color = np.array(CANOPY, float) + rng.normal(0, 6, (H, W, 3))
    for mask, rgb in shapes:
        color[mask] = np.array(rgb) + rng.normal(0, 3, (int(mask.sum()), 3))
    return np.clip(color, 0, 255).astype(np.uint8)


def make_frame(color: np.ndarray, depth_mm: np.ndarray | float = 2000.0, intr: CameraIntrinsics = INTR) -> Frame:
    return frame_of(color, depth_mm=depth_mm, intrinsics=intr)


def detect(color: np.ndarray, **changes: object) -> Detections:
    return ColorDetector(ColorDetector.Config.model_validate({**SEED_002, **changes})).detect(make_frame(color))


def rejected(det: Detections) -> list[bool]:
    return ((det.flags & Flag.SHAPE_REJECTED) != 0).tolist()


def srgb_to_lab(rgb: tuple[int, int, int]) -> np.ndarray:
    """CIE L*a*b* (D65) of an sRGB colour by the textbook formulas, independent of OpenCV."""
    c = np.asarray(rgb, float) / 255.0
    linear = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    to_xyz = np.array([[0.4124564, 0.3575761, 0.1804375], [0.2126729, 0.7151522, 0.0721750],
                       [0.0193339, 0.1191920, 0.9503041]])
    xyz = to_xyz @ linear / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


# ---------------------------------------------------------------- stalk filter


def _reference_stalk_filter(mask: np.ndarray, w: int) -> np.ndarray:
    """The paper's wording, pixel by pixel: clear runs shorter than w between two zeros (the border is
    a zero), rows then columns; then dilate by the 4-neighbour disk, within the input mask."""
    out = mask.copy()
    for lines in (out, out.T):
        for line in lines:
            j = 0
            while j < line.size:
                k = j
                while k < line.size and line[k]:
                    k += 1
                if k - j < w:
                    line[j:k] = False
                j = k + 1
    grown = out.copy()
    grown[1:] |= out[:-1]
    grown[:-1] |= out[1:]
    grown[:, 1:] |= out[:, :-1]
    grown[:, :-1] |= out[:, 1:]
    return grown & mask


@pytest.mark.parametrize("w", [2, 3, 4, 8])
def test_stalk_filter_is_the_papers_run_length_filter(w):
    rng = np.random.default_rng(w)
    blobs = np.zeros((60, 80))
    for _ in range(4):  # a blobby mask: runs of every length, some touching the border
        blobs += np.roll(rng.random((60, 80)) < 0.6, rng.integers(0, 5), axis=1)
    mask = blobs >= 2
    got = stalk_filter(mask.view(np.uint8) * np.uint8(255), w) > 0
    want = _reference_stalk_filter(mask, w)
    assert 0 < want.sum() < mask.sum()
    np.testing.assert_array_equal(got, want)


def test_stalk_filter_removes_a_thin_stalk_and_keeps_the_fruit():
    fruit = hanging_mango(100.3, 130.6)
    stalk = (np.abs(UU - 100.3) < 2) & (VV > 70) & (VV < 105)  # 4 px wide, 30 px above the fruit
    filtered = stalk_filter((fruit | stalk).view(np.uint8) * np.uint8(255), 8) > 0
    assert (stalk & ~fruit).sum() > 100
    assert (filtered & ~fruit & (VV < 99)).sum() == 0  # gone but for the one pixel of dilation at its foot
    assert abs(int((filtered & fruit).sum()) - int(fruit.sum())) <= 0.02 * fruit.sum()

    color = night_scene((fruit | stalk, MANGO))
    with_filter, without = detect(color), detect(color, stalk_filter_px=0)
    np.testing.assert_allclose(with_filter.xyxy[0], extent(fruit), atol=1)
    assert without.xyxy[0, 1] < extent(fruit)[1] - 25  # the box runs up the stalk
    assert rejected(with_filter) == [False]
    assert rejected(without) == [True]


# ---------------------------------------------------------------- ellipse tests


def test_a_whole_fruit_passes_and_a_fruit_cut_by_a_leaf_fails_the_area_ratio():
    whole, behind = hanging_mango(80.3, 120.6), hanging_mango(220.4, 120.2)
    leaf = behind & (VV < 120.2 - 30 + 20)  # a leaf's straight edge hides the top third
    color = night_scene((whole, MANGO), (behind & ~leaf, MANGO))
    det = detect(color)
    assert len(det) == 2
    left = int(np.argmin(det.xyxy[:, 0]))
    assert rejected(det) == [i != left for i in range(2)]
    cut = moment_ellipse(det.mask[1 - left])
    assert cut is not None and 0.95 < cut.area_ratio < 0.97 and cut.eccentricity < 0.75  # r alone fails
    assert moment_ellipse(det.mask[left]).area_ratio > 0.99
    assert rejected(detect(color, ellipse_tests={"area_px": [1000, 8000], "min_area_ratio": 0})) == [False] * 2


def test_touching_fruit_fail_both_the_eccentricity_and_the_area_ratio():
    pair = ellipse(140.2, 120.3, 22, 22) | ellipse(183.1, 120.7, 22, 22)
    color = night_scene((pair, MANGO))
    assert rejected(detect(color)) == [True]
    ratio_only = {"area_px": [1000, 8000], "max_eccentricity": 1.0}
    eccentricity_only = {"area_px": [1000, 8000], "min_area_ratio": 0.0}
    assert rejected(detect(color, ellipse_tests=ratio_only)) == [True]
    assert rejected(detect(color, ellipse_tests=eccentricity_only)) == [True]
    assert rejected(detect(color, ellipse_tests={**ratio_only, **eccentricity_only})) == [False]


def test_a_thick_stalk_end_fails_the_box_against_major_axis_test():
    fruit = hanging_mango(100.3, 130.6)
    stalk_end = (np.abs(UU - 100.3) < 5) & (VV > 130.6 - 30 - 9) & (VV < 110)  # 10 px wide: not thin
    color = night_scene((fruit | stalk_end, MANGO))
    det = detect(color)
    assert det.xyxy[0, 1] <= extent(fruit)[1] - 7  # the stalk end stays in the box
    assert rejected(det) == [True]
    assert rejected(detect(color, ellipse_tests={"area_px": [1000, 8000], "max_box_excess_px": 100})) == [False]


def test_the_area_window_flags_fragments_and_clusters():
    small, large = ellipse(60.2, 60.3, 15, 15), ellipse(200.4, 140.1, 55, 60, 90)
    color = night_scene((small, MANGO), (large, MANGO))
    det = detect(color)
    assert len(det) == 2 and rejected(det) == [True, True]
    assert rejected(detect(color, ellipse_tests={"area_px": [500, 12000]})) == [False, False]


def test_without_ellipse_tests_nothing_is_flagged():
    color = night_scene((ellipse(140.2, 120.3, 22, 22) | ellipse(183.1, 120.7, 22, 22), MANGO))
    assert rejected(detect(color, ellipse_tests=None)) == [False]


# ---------------------------------------------------------------- Lab thresholds and holes


def test_lab_thresholds_remove_leaf_coloured_blobs():
    for rgb, a_in, b_in in ((MANGO, True, True), (BRIGHT_LEAF, False, True), (YELLOW_LEAF, True, False)):
        _, a, b = srgb_to_lab(rgb)
        assert (-23 <= a <= 23) == a_in and (-18 <= b <= 33) == b_in  # 2 units clear of the paper's bounds
    fruit, leaf, yellow = hanging_mango(60.3, 120.6), hanging_mango(160.2, 120.4), hanging_mango(260.1, 120.8)
    color = night_scene((fruit, MANGO), (leaf, BRIGHT_LEAF), (yellow, YELLOW_LEAF))
    assert len(detect(color, lab_a=None, lab_b=None)) == 3  # all three are brighter than the canopy
    only_a = detect(color, lab_b=None)
    assert sorted(np.round(only_a.xyxy[:, 0])) == [extent(fruit)[0], extent(yellow)[0]]
    det = detect(color)
    assert len(det) == 1
    np.testing.assert_allclose(det.xyxy[0], extent(fruit), atol=1)


def test_fill_holes_px_fills_small_holes_and_keeps_large_ones():
    spotted, leaf_in_front = hanging_mango(80.3, 120.6), hanging_mango(220.4, 120.2)
    spot = ellipse(80.3, 115.0, 4, 4)  # 49 px of dark skin
    leaf = ellipse(220.4, 120.2, 10, 14)  # about 440 px of canopy in front of the fruit
    color = night_scene((spotted & ~spot, MANGO), (leaf_in_front & ~leaf, MANGO))
    det = detect(color)
    left = int(np.argmin(det.xyxy[:, 0]))
    assert det.mask[left][spot].all()
    assert not det.mask[1 - left][leaf].any()
    assert rejected(det) == [i != left for i in range(2)]  # the hole lowers the area ratio
    every_hole = detect(color, fill_holes_px=None)
    left = int(np.argmin(every_hole.xyxy[:, 0]))
    assert every_hole.mask[left][spot].all() and every_hole.mask[1 - left][leaf].all()


def test_lab_options_are_checked():
    with pytest.raises(ConfigError, match=r"^detector\.options"):
        registry.load("detectors", "color", {"lab_a": [25, -25]}, "detector.options")
    with pytest.raises(ConfigError, match=r"^detector\.options\.lab_b\.1"):
        registry.load("detectors", "color", {"lab_b": [-20, 200]}, "detector.options")
    with pytest.raises(ConfigError, match=r"^detector\.options\.ellipse_tests"):
        registry.load("detectors", "color", {"ellipse_tests": {"area_px": [8000, 1000]}}, "detector.options")


# ---------------------------------------------------------------- center-window sampler


def box(x1: float, y1: float, x2: float, y2: float) -> Detections:
    return Detections(np.array([[x1, y1, x2, y2]], float), [1.0], [0], np.array(["mango"], dtype=object))


@pytest.fixture
def centre_depth() -> np.ndarray:
    """Background at 2500 mm; the four pixels around the centre (120, 100) of box (100, 80, 140, 120)."""
    depth = flat_wall_mm(INTR, 2500.0)
    depth[99:101, 119:121] = [[2000, 2002], [2004, 2010]]
    return depth


def test_center_window_is_the_mean_of_the_2x2_pixels_at_the_box_centre(centre_depth):
    frame = make_frame(night_scene(), centre_depth)
    s = CenterWindow(CenterWindow.Config()).sample(frame, box(100, 80, 140, 120))
    assert s.depth_mm[0] == pytest.approx(2004.0)
    np.testing.assert_allclose(s.pixel[0], [119.5, 99.5])
    assert s.flags[0] == 0 and s.valid_fraction[0] == 1.0
    assert s.region is not None and np.argwhere(s.region[0]).tolist() == [[99, 119], [99, 120], [100, 119], [100, 120]]
    wider = CenterWindow(CenterWindow.Config(window_px=4)).sample(frame, box(100, 80, 140, 120))
    assert wider.depth_mm[0] == pytest.approx((2000 + 2002 + 2004 + 2010 + 12 * 2500) / 16)


def test_center_window_averages_only_valid_depths_and_grows_over_a_hole(centre_depth):
    centre_depth[99, 119] = 0
    frame = make_frame(night_scene(), centre_depth)
    s = CenterWindow(CenterWindow.Config()).sample(frame, box(100, 80, 140, 120))
    assert s.depth_mm[0] == pytest.approx((2002 + 2004 + 2010) / 3)

    centre_depth[99:101, 119:121] = 0
    centre_depth[98, 118:122] = 1990  # the ring one pixel out has depth only on its top row
    frame = make_frame(night_scene(), centre_depth)
    no_fallback = CenterWindow(CenterWindow.Config()).sample(frame, box(100, 80, 140, 120))
    assert np.isnan(no_fallback.depth_mm[0]) and no_fallback.flags[0] == Flag.NO_DEPTH
    fallback = CenterWindow(CenterWindow.Config(fallback_radius_px=1)).sample(frame, box(100, 80, 140, 120))
    assert fallback.depth_mm[0] == pytest.approx((4 * 1990 + 8 * 2500) / 12)
    assert fallback.flags[0] == 0


def test_center_window_leaves_out_depths_outside_the_valid_range_and_flags_fruit_with_no_other(centre_depth):
    config = CenterWindow.Config(min_depth_mm=800, max_depth_mm=4500)
    for window_mm, flagged in ((700.0, True), (900.0, False), (5000.0, True)):
        centre_depth[99:101, 119:121] = window_mm
        s = CenterWindow(config).sample(make_frame(night_scene(), centre_depth), box(100, 80, 140, 120))
        assert s.flags[0] == (Flag.OUT_OF_RANGE if flagged else 0)
        if flagged:
            assert np.isnan(s.depth_mm[0]) and not s.region[0].any()  # excluded from sizing, as in the paper
        else:
            assert s.depth_mm[0] == pytest.approx(window_mm)

    centre_depth[99:101, 119:121] = [[2000, 2002], [2004, 600]]  # a leaf's edge in front of one pixel
    s = CenterWindow(config).sample(make_frame(night_scene(), centre_depth), box(100, 80, 140, 120))
    assert s.depth_mm[0] == pytest.approx(2002.0) and s.flags[0] == 0

    centre_depth[99:101, 119:121] = 700.0  # nothing in range in the window: the ring around it has 2500
    grown = CenterWindow(config.model_copy(update={"fallback_radius_px": 1}))
    s = grown.sample(make_frame(night_scene(), centre_depth), box(100, 80, 140, 120))
    assert s.depth_mm[0] == pytest.approx(2500.0) and s.flags[0] == 0
    with pytest.raises(ConfigError, match=r"^sampler\.options"):
        registry.load("samplers", "center-window", {"min_depth_mm": 900, "max_depth_mm": 800}, "sampler.options")


def test_center_window_with_no_detections():
    frame = make_frame(night_scene())
    assert len(CenterWindow(CenterWindow.Config()).sample(frame, Detections.empty())) == 0


# ---------------------------------------------------------------- ellipse-fit sizer


def _masked(mask: np.ndarray) -> Detections:
    return Detections(extent(mask)[None], [1.0], [0], np.array(["mango"], dtype=object), mask=mask[None])


def _samples(det: Detections, z_mm: float) -> DepthSamples:
    return DepthSamples(np.array([z_mm]), np.ones(1), det.center - 0.5)


@pytest.mark.parametrize("angle_deg", [30.0, 70.0, -50.0])
def test_ellipse_fit_recovers_a_tilted_ellipses_axes_within_2_percent(angle_deg):
    z = 1500.0
    det = _masked(ellipse(160.3, 120.6, 40, 25, angle_deg))
    m = EllipseFit(EllipseFit.Config(size_from="axes")).size(make_frame(night_scene()), det, _samples(det, z))
    major, minor = 80 * z / F, 50 * z / F
    nearer_vertical = abs(math.sin(math.radians(angle_deg))) > abs(math.cos(math.radians(angle_deg)))
    want_h, want_w = (major, minor) if nearer_vertical else (minor, major)
    assert m.height_mm[0] == pytest.approx(want_h, rel=0.02)
    assert m.width_mm[0] == pytest.approx(want_w, rel=0.02)
    assert m.flags[0] == 0


def test_ellipse_fit_bbox_mode_is_the_ellipses_bounding_box():
    z = 1500.0
    mask = ellipse(160.3, 120.6, 40, 25, 30)
    det = _masked(mask)
    m = EllipseFit(EllipseFit.Config()).size(make_frame(night_scene()), det, _samples(det, z))
    t = math.radians(30)
    box_w = 2 * math.hypot(40 * math.cos(t), 25 * math.sin(t))
    box_h = 2 * math.hypot(40 * math.sin(t), 25 * math.cos(t))
    assert m.width_mm[0] == pytest.approx(box_w * z / F, rel=0.02)
    assert m.height_mm[0] == pytest.approx(box_h * z / F, rel=0.02)
    drawn_w, drawn_h = extent(mask)[2:] - extent(mask)[:2]
    assert m.width_mm[0] == pytest.approx(drawn_w * z / F, rel=0.02)
    assert m.height_mm[0] == pytest.approx(drawn_h * z / F, rel=0.02)


def test_ellipse_fit_converts_each_axis_with_its_own_focal_length():
    intr = make_intrinsics(W, H, 300.0, 330.0)
    det = _masked(hanging_mango(160.3, 120.6))
    frame = frame_of(night_scene(), intrinsics=intr)  # no depth
    m = EllipseFit(EllipseFit.Config(size_from="axes")).size(frame, det, _samples(det, 2000.0))
    assert m.height_mm[0] == pytest.approx(60 * 2000 / 330, rel=0.02)
    assert m.width_mm[0] == pytest.approx(48 * 2000 / 300, rel=0.02)


def test_ellipse_fit_falls_back_to_the_box_without_a_mask():
    frame = make_frame(night_scene())
    no_mask = box(100, 80, 140, 140)
    empty_mask = Detections(no_mask.xyxy, [1.0], [0], no_mask.class_name, mask=np.zeros((1, H, W), bool))
    for det in (no_mask, empty_mask):
        m = EllipseFit(EllipseFit.Config(size_from="axes")).size(frame, det, _samples(det, 1500.0))
        assert m.flags[0] == Flag.SIZE_FALLBACK
        assert (m.width_mm[0], m.height_mm[0]) == pytest.approx((40 * 1500 / F, 60 * 1500 / F))
    assert len(EllipseFit(EllipseFit.Config()).size(frame, Detections.empty(), DepthSamples.empty())) == 0


# ---------------------------------------------------------------- configs and the mango profile


@pytest.mark.parametrize(
    "kind,name,cls", [("samplers", "center-window", CenterWindow), ("sizers", "ellipse-fit", EllipseFit)]
)
def test_new_plugins_load_through_their_entry_points(kind, name, cls):
    plugin = registry.load(kind, name)
    assert type(plugin) is cls


@pytest.mark.parametrize("model", [CenterWindow.Config, EllipseFit.Config, EllipseTests])
def test_every_new_option_is_described_and_unknown_ones_are_rejected(model: type[BaseModel]):
    for name, info in model.model_fields.items():
        assert info.description, f"{model.__qualname__}.{name} has no description"
    with pytest.raises(ValidationError, match="extra"):
        model.model_validate({"no_such_option": 1})


def test_mango_profile_uses_the_full_seed_002_chain():
    prof, _ = profile.load("mango-kinect2")
    detector, sampler, sizer = profile.build_plugins(prof)
    assert (type(detector), type(sampler), type(sizer)) == (ColorDetector, CenterWindow, BBoxThinLens)
    d = detector.config
    assert d.otsu_lightness and d.lab_a == (-25, 25) and d.lab_b == (-20, 35)
    assert (d.stalk_filter_px, d.min_area_px, d.fill_holes_px) == (8, 300, 300)
    t = d.ellipse_tests
    assert t is not None and (t.min_area_ratio, t.max_eccentricity, t.max_box_excess_px) == (0.97, 0.75, 4)
    assert t.area_px[0] <= 1000 and t.area_px[1] >= 8000  # the paper's window at 2 m, widened for 1.5-2.5 m
    assert (sampler.config.window_px, sampler.config.min_depth_mm) == (2, 800)


def test_mango_profile_sizes_a_whole_mango_at_2_m_and_flags_the_rest():
    """A Kinect v2 colour camera (f = 1060 px) 2 m from a 100 x 80 mm mango (53 x 42 px) hanging by a
    thin stalk; a mango behind a leaf; a bright leaf; a fruit-sized blob at 0.7 m."""
    intr = make_intrinsics(640, 480, 1060.0)
    vv, uu = np.mgrid[0:480, 0:640]

    def mango(u: float, v: float) -> np.ndarray:
        return ((uu - u) / (40 / 2000 * 1060)) ** 2 + ((vv - v) / (50 / 2000 * 1060)) ** 2 <= 1

    whole, behind, near = mango(200.3, 240.6), mango(420.2, 240.3), mango(320.4, 380.2)
    stalk = (np.abs(uu - 200.3) < 1.6) & (vv > 190) & (vv < 220)  # 6 mm thick
    leaf = (vv < 240.3 - 6) & (np.abs(uu - 420.2) < 40)
    bright_leaf = ((uu - 320.2) / 25) ** 2 + ((vv - 110.6) / 18) ** 2 <= 1
    rng = np.random.default_rng(2)
    color = np.array(CANOPY, float) + rng.normal(0, 6, (480, 640, 3))
    for m, rgb in ((whole | stalk, MANGO), (behind & ~leaf, MANGO), (near, MANGO), (bright_leaf, BRIGHT_LEAF)):
        color[m] = rgb
    depth = flat_wall_mm(intr, 3500.0)
    depth[whole | behind] = 2000.0
    depth[near] = 700.0
    frame = make_frame(np.clip(color, 0, 255).astype(np.uint8), depth, intr)

    detector, sampler, sizer = profile.build_plugins(profile.load("mango-kinect2")[0])
    det = detector.detect(frame)
    samples = sampler.sample(frame, det)
    sizes = sizer.size(frame, det, samples)
    assert len(det) == 3  # not the leaf
    order = np.argsort(det.xyxy[:, 0])  # whole (left), near (middle), behind (right)
    flags = (det.flags | samples.flags | sizes.flags)[order]
    assert flags.tolist() == [0, Flag.OUT_OF_RANGE, Flag.SHAPE_REJECTED]
    assert np.isnan(sizes.height_mm[order[1]])  # the fruit at 0.7 m is not sized
    i = order[0]
    assert samples.depth_mm[i] == pytest.approx(2000.0)
    assert sizes.height_mm[i] == pytest.approx(100.0, abs=2.5)  # a pixel is 1.9 mm at 2 m
    assert sizes.width_mm[i] == pytest.approx(80.0, abs=2.5)
