"""The colour detector's chroma rule, touching-fruit split and working resolution (issue 10, item 2)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from conftest import make_frame, make_intrinsics, sphere_depth_mm

import fieldsize_builtin
from fieldsize_builtin.detectors.color import ColorDetector, chroma_mask

PROFILE = Path(fieldsize_builtin.__file__).parent / "profiles" / "tomato-d435.yaml"
FOLIAGE = (40, 90, 30)


def profile_options(**changes) -> dict:
    options = yaml.safe_load(PROFILE.read_text())["detector"]["options"]
    return {**options, **changes}


def profile_detector(**changes) -> ColorDetector:
    return ColorDetector(ColorDetector.Config(**profile_options(**changes)))


def discs(shape, circles) -> np.ndarray:
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    out = np.zeros(shape, bool)
    for cx, cy, r in circles:
        out |= (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
    return out


def patches_frame(colours: list[tuple[int, int, int]]) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """One disc of radius 25 per colour on foliage, in a row; returns the image and the disc centres."""
    color = np.empty((480, 640, 3), np.uint8)
    color[:] = FOLIAGE
    centres = []
    for k, rgb in enumerate(colours):
        cx, cy = 50 + (k % 6) * 105, 80 + (k // 6) * 110
        color[discs((480, 640), [(cx, cy, 25)])] = rgb
        centres.append((cx, cy))
    return color, centres


def found(det, centre) -> bool:
    x, y = centre
    return bool(np.any((det.xyxy[:, 0] <= x) & (x <= det.xyxy[:, 2]) & (det.xyxy[:, 1] <= y) & (y <= det.xyxy[:, 3])))


def srgb_shaded(rgb, factor):
    """The display colour of a surface in `factor` times less light (linear light scaled)."""
    c = np.asarray(rgb, float) / 255
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4) * factor
    out = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055)
    return tuple(int(v) for v in np.rint(out * 255))


FRUIT = {
    "ripe tomato": (200, 30, 20),
    "half-ripe tomato": (224, 122, 36),
    "orange": (240, 140, 20),
    "yellow-orange": (255, 180, 50),
    "tomato in deep shade": srgb_shaded((200, 30, 20), 0.1),  # (68, 4, 2)
    "orange in shade": srgb_shaded((240, 140, 20), 0.25),  # (129, 72, 6)
}
PALE_BACKGROUND = {  # C* / (L* + 16) 0.25-0.5
    "sunlit soil": (190, 150, 110),
    "sand": (190, 160, 120),
    "tan": (210, 180, 140),
    "bark": (92, 66, 46),
    "grey": (128, 128, 128),
    "dark brown": (80, 50, 30),
}
BROWN = {  # C* / (L* + 16) 0.55-0.67: like breaker tomatoes; rejected by the stricter ripe-fruit ratio 0.7
    "brown": (120, 70, 40),
    "wood": (160, 110, 60),
    "dead leaf": (140, 90, 40),
}


def test_the_chroma_rule_is_what_rejects_the_background_patches():
    color, centres = patches_frame([*PALE_BACKGROUND.values(), *BROWN.values()])
    frame = make_frame(color)
    hsv_only = profile_detector(min_chroma=None, min_chroma_ratio=None, weak_chroma_ratio=None).detect(frame)
    # soil, bark and the browns pass the profile's HSV box (HSV calls dark orange saturated); sand, tan and
    # grey already fail its saturation >= 0.4
    names = [*PALE_BACKGROUND, *BROWN]
    assert [found(hsv_only, c) for c in centres] == [n not in ("sand", "tan", "grey") for n in names]
    assert len(profile_detector().detect(frame)) == len(BROWN)  # the profile keeps only the reddish browns
    assert len(profile_detector(min_chroma_ratio=0.7).detect(frame)) == 0


@pytest.mark.parametrize("ratio", [0.55, 0.7])
def test_red_orange_and_shaded_fruit_pass_the_chroma_rule(ratio):
    color, centres = patches_frame(list(FRUIT.values()))
    det = profile_detector(min_chroma_ratio=ratio).detect(make_frame(color))
    assert len(det) == len(FRUIT)
    assert all(found(det, c) for c in centres)


def test_the_profile_rejects_pale_background_and_keeps_fruit_side_by_side():
    color, centres = patches_frame([*FRUIT.values(), *PALE_BACKGROUND.values()])
    det = profile_detector().detect(make_frame(color))
    assert [found(det, c) for c in centres] == [True] * len(FRUIT) + [False] * len(PALE_BACKGROUND)


def test_chroma_ratio_is_the_same_in_sun_and_shade():
    colours = [(200, 30, 20), (240, 140, 20), (120, 70, 40), (190, 150, 110)]
    for factor in (1.0, 0.5, 0.25, 0.1):
        row = np.array([[srgb_shaded(c, factor) for c in colours]], np.uint8)
        passed = chroma_mask(cv2.cvtColor(row, cv2.COLOR_RGB2Lab), None, 0.7)[0] > 0
        assert passed.tolist() == [True, True, False, False], factor


def test_chroma_options_are_off_by_default():
    config = ColorDetector.Config()
    assert config.min_chroma is None and config.min_chroma_ratio is None
    color, _ = patches_frame([BROWN["brown"]])
    assert len(ColorDetector(config).detect(make_frame(color))) == 1  # HSV alone, as before


@pytest.mark.parametrize("radius", [12, 20, 35])
def test_two_touching_fruit_split_into_two_with_the_profile(radius):
    color = np.empty((480, 640, 3), np.uint8)
    color[:] = FOLIAGE
    left, right = (320 - radius, 240, radius), (320 + radius, 240, radius)
    color[discs((480, 640), [left, right])] = FRUIT["ripe tomato"]
    det = profile_detector().detect(make_frame(color))
    assert len(det) == 2
    boxes = sorted(det.xyxy.tolist())
    for box, (cx, cy, r) in zip(boxes, (left, right)):
        assert box == pytest.approx([cx - r, cy - r, cx + r + 1, cy + r + 1], abs=3)


def test_three_touching_fruit_in_a_triangle_split_into_three():
    color = np.empty((480, 640, 3), np.uint8)
    color[:] = FOLIAGE
    r, d = 25, 45  # overlapping a little: the blob is as thick at the middle as inside each fruit
    centres = [(300, 260), (300 + d, 260), (300 + d / 2, 260 - d * 0.866)]
    color[discs((480, 640), [(x, y, r) for x, y in centres])] = FRUIT["ripe tomato"]
    det = profile_detector().detect(make_frame(color))
    assert len(det) == 3
    assert all(found(det, c) for c in centres)


def spheres_depth(circles_px, z_centre_mm: float = 600.0, wall_mm: float = 900.0) -> np.ndarray:
    """Depth (mm) of spheres seen as the given (u, v, r) pixel circles, their centres at `z_centre_mm`."""
    k = make_intrinsics()
    depth = np.full((k.height, k.width), wall_mm)
    for u, v, r in circles_px:
        radius = r * z_centre_mm / k.fx
        centre = np.array([(u - k.cx) * z_centre_mm / k.fx, (v - k.cy) * z_centre_mm / k.fy, z_centre_mm])
        z, hit = sphere_depth_mm(k, centre, radius)
        depth[hit] = np.minimum(depth[hit], z[hit])
    return depth


def test_a_big_fruit_and_a_small_one_half_in_shadow_split_though_the_segment_between_them_crosses_background():
    # The small fruit's dark lower half fails the colour rule; what is left of it touches the big one only
    # along a thin strip, off the segment joining the two centres. Depth shows two bulges.
    color = np.empty((480, 640, 3), np.uint8)
    color[:] = FOLIAGE
    big, small = (250, 260, 70), (345, 230, 40)
    color[discs((480, 640), [big])] = FRUIT["ripe tomato"]
    lit = discs((480, 640), [small]) & (np.arange(480)[:, None] < small[1] + 22)
    color[lit] = FRUIT["ripe tomato"]
    color[233:252, 300:330] = FOLIAGE  # the two touch only above this gap, off the segment joining them
    depth = spheres_depth([big, small])
    assert len(profile_detector().detect(make_frame(color, depth_mm=depth))) == 2
    # Without depth there is no telling two bulges from one fruit with a notch: it stays one blob.
    assert len(profile_detector().detect(make_frame(color))) == 1


def test_one_fruit_behind_a_stalk_is_not_split_across_it():
    # A stalk in front of a fruit cuts its mask almost in two; the halves join only below it and the
    # segment between their centres crosses the stalk. Depth shows one bulge (and the stalk nearer).
    color = np.empty((480, 640, 3), np.uint8)
    color[:] = FOLIAGE
    fruit = (320, 240, 70)
    color[discs((480, 640), [fruit])] = FRUIT["ripe tomato"]
    stalk = np.s_[160:295, 315:325]
    color[stalk] = FOLIAGE
    depth = spheres_depth([fruit])
    depth[stalk] = 480.0
    for frame in (make_frame(color, depth_mm=depth), make_frame(color)):
        assert len(profile_detector().detect(frame)) == 1


def test_one_fruit_whose_mask_pinches_is_split_only_without_depth():
    # A pale band across one wide fruit fails the colour rule above and below its middle: the mask is two
    # touching lobes and, by shape alone, two fruit. Depth shows one bulge.
    color = np.empty((480, 640, 3), np.uint8)
    color[:] = FOLIAGE
    r = 35
    color[discs((480, 640), [(320 - r, 240, r), (320 + r, 240, r)])] = FRUIT["ripe tomato"]
    one_fruit = spheres_depth([(320, 240, 2 * r)])
    assert len(profile_detector().detect(make_frame(color, depth_mm=one_fruit))) == 1
    assert len(profile_detector().detect(make_frame(color))) == 2
    two_fruit = spheres_depth([(320 - r, 240, r), (320 + r, 240, r)])
    assert len(profile_detector().detect(make_frame(color, depth_mm=two_fruit))) == 2


def test_the_two_ends_of_a_crescent_stay_one_fruit():
    color = np.empty((480, 640, 3), np.uint8)
    color[:] = FOLIAGE
    color[discs((480, 640), [(320, 240, 50)])] = FRUIT["ripe tomato"]
    color[discs((480, 640), [(345, 240, 42)])] = FOLIAGE  # a leaf in front of most of it
    det = profile_detector().detect(make_frame(color))
    assert len(det) == 1


def test_a_large_frame_gives_full_frame_boxes_close_to_full_resolution():
    h, w = 2000, 3000  # reduced 2.34 times to 1280 x 853
    color = np.empty((h, w, 3), np.uint8)
    color[:] = FOLIAGE
    circles = [(400, 500, 120), (1500, 1000, 200), (2600, 400, 90), (900, 1600, 150), (2400, 1500, 60)]
    color[discs((h, w), circles)] = FRUIT["ripe tomato"]
    frame = make_frame(color, intrinsics=make_intrinsics(w, h, fx=2500.0))
    options = {"max_area_px": 1_000_000, "split_touching": False}
    reduced = profile_detector(**options).detect(frame)
    full = profile_detector(working_long_side_px=None, **options).detect(frame)
    assert len(reduced) == len(full) == len(circles)
    order_r, order_f = np.argsort(reduced.xyxy[:, 0]), np.argsort(full.xyxy[:, 0])
    assert np.abs(reduced.xyxy[order_r] - full.xyxy[order_f]).max() <= 4
    assert reduced.mask.shape == (len(circles), h, w)
    overlap = (reduced.mask[order_r] & full.mask[order_f]).sum((1, 2)) / full.mask[order_f].sum((1, 2))
    assert overlap.min() > 0.97


def test_area_limits_scale_with_the_focal_length():
    # A fruit of 8 px radius and a speck of 5 px at 640x480 (fx 615); the same scene at twice the resolution.
    def scene(scale: int) -> np.ndarray:
        color = np.empty((480 * scale, 640 * scale, 3), np.uint8)
        color[:] = FOLIAGE
        color[discs(color.shape[:2], [(200 * scale, 200 * scale, 8 * scale), (400 * scale, 200 * scale, 5 * scale)])] = (
            FRUIT["ripe tomato"])
        return color

    options = {"split_touching": False, "split_depth_edges": False}
    for scale in (1, 2):
        intrinsics = make_intrinsics(640 * scale, 480 * scale, fx=615.0 * scale)
        det = profile_detector(**options).detect(make_frame(scene(scale), intrinsics=intrinsics))
        assert len(det) == 1 and det.xyxy[0, 0] < 300 * scale  # the fruit, never the speck
    unscaled = profile_detector(areas_at_fx=None, **options)
    assert len(unscaled.detect(make_frame(scene(2), intrinsics=make_intrinsics(1280, 960, fx=1230.0)))) == 2


def test_too_many_blobs_are_cut_to_the_largest_with_a_warning(caplog):
    color, _ = patches_frame(list(FRUIT.values()))
    color[discs((480, 640), [(50, 300, 40)])] = FRUIT["ripe tomato"]
    with caplog.at_level("WARNING", logger="fieldsize"):
        det = profile_detector(max_detections=2).detect(make_frame(color))
    assert len(det) == 2 and "kept the largest 2 (max_detections)" in caplog.text


def test_growing_the_chroma_rule_keeps_a_pale_rim_but_no_pale_patch_of_its_own():
    # A ripe fruit with a pale orange rim (ratio about 0.5, under the profile's 0.55) and, apart, a disc
    # of that same pale orange.
    pale = (200, 140, 95)
    color = np.empty((480, 640, 3), np.uint8)
    color[:] = FOLIAGE
    color[discs((480, 640), [(200, 240, 40)])] = pale
    color[discs((480, 640), [(200, 240, 30)])] = FRUIT["ripe tomato"]
    color[discs((480, 640), [(450, 240, 40)])] = pale
    options = {"split_touching": False, "split_depth_edges": False}
    strict = profile_detector(**options).detect(make_frame(color))
    grown = profile_detector(grow_chroma_ratio=0.4, **options).detect(make_frame(color))
    assert len(strict) == len(grown) == 1  # the pale disc alone never passes
    assert strict.xyxy[0].tolist() == pytest.approx([170, 210, 231, 271], abs=2)  # the red core only
    assert grown.xyxy[0].tolist() == pytest.approx([160, 200, 241, 281], abs=2)  # the whole fruit


def test_a_fruit_merged_with_a_huge_background_blob_is_cut_out_not_dropped():
    # Orange-brown soil fills most of the frame 2 m behind a fruit at 0.6 m: one colour blob far over
    # max_area_px. With depth, the blob is cut and the fruit kept; without depth, it is too large to trust.
    color = np.empty((480, 640, 3), np.uint8)
    color[:] = FRUIT["half-ripe tomato"]
    fruit = discs((480, 640), [(320, 240, 40)])
    color[fruit] = FRUIT["ripe tomato"]
    depth = np.where(fruit, 600, 2600).astype(np.uint16)
    det = profile_detector(max_area_px=50_000).detect(make_frame(color, depth))
    assert len(det) == 1 and det.xyxy[0].tolist() == pytest.approx([280, 200, 361, 281], abs=2)
    flat = profile_detector(max_area_px=50_000).detect(make_frame(color, np.zeros((480, 640), np.uint16)))
    assert len(flat) == 0


def test_max_detections_keeps_the_largest():
    color, _ = patches_frame(list(FRUIT.values()))
    color[discs((480, 640), [(50, 300, 40)])] = FRUIT["ripe tomato"]
    det = profile_detector(max_detections=1).detect(make_frame(color))
    assert len(det) == 1 and det.xyxy[0].tolist() == pytest.approx([10, 260, 91, 341], abs=2)


@pytest.mark.parametrize(
    ("photo", "tomatoes", "not_fruit"),
    [
        ("test3.jpg", [(612, 564)], [(626, 1015), (353, 1033), (129, 99)]),  # two coins, the marble desk
        ("test4.jpg", [(895, 648), (528, 970)], [(843, 1368), (548, 1397), (157, 275)]),
    ],
)
def test_real_photo_tomatoes_found_and_coins_and_desk_not(shared_data, photo, tomatoes, not_fruit):
    path = shared_data / "images" / "tomatoes_with_scale" / photo
    if not path.is_file():
        pytest.skip(f"{path} not found")
    rgb = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    h, w = rgb.shape[:2]
    frame = make_frame(rgb, intrinsics=make_intrinsics(w, h, fx=1500.0))
    # a phone photo from some 30 cm: areas for the fruit in view, as given (no depth check without depth)
    areas = {"min_area_px": 2000, "max_area_px": 1_000_000, "areas_at_fx": None}
    det = profile_detector(**areas).detect(frame)
    assert all(found(det, t) for t in tomatoes)
    assert not any(found(det, p) for p in not_fruit)
    hsv_only = profile_detector(min_chroma=None, min_chroma_ratio=None, weak_chroma_ratio=None, **areas).detect(frame)
    assert all(found(hsv_only, p) for p in not_fruit)  # what the chroma rule removed


PALE_ORANGE = (200, 140, 95)  # C* / (L* + 16) about 0.45: under the profile's 0.55, the colour of a pale breaker or soil


def weak_profile_check():
    from fieldsize.depth_check import DepthCheck
    from fieldsize.profile import load

    prof, _ = load("tomato-d435")
    return DepthCheck(prof.depth_check)


def test_a_pale_fruit_is_offered_as_weak_evidence_and_kept_only_where_depth_shows_a_fruit():
    # A pale-orange fruit (a sphere 300 mm in front of the wall) and a pale-orange patch of the same size on
    # the wall: colour cannot tell them apart, depth can.
    color = np.empty((480, 640, 3), np.uint8)
    color[:] = FOLIAGE
    fruit, patch = (200, 240, 35), (450, 240, 35)
    color[discs((480, 640), [fruit, patch])] = PALE_ORANGE
    frame = make_frame(color, depth_mm=spheres_depth([fruit]))
    from fieldsize.types import Flag

    # the chroma rule drops both; depth alone (depth_proposals) finds the fruit, which stands out, not the patch
    assert len(profile_detector(weak_chroma_ratio=None, depth_proposals=False).detect(frame)) == 0
    by_depth = profile_detector(weak_chroma_ratio=None).detect(frame)
    assert len(by_depth) == 1 and found(by_depth, fruit[:2]) and by_depth.flags[0] & int(Flag.WEAK_EVIDENCE)
    det = profile_detector().detect(frame)  # the profile offers both as weak evidence
    assert len(det) == 2 and np.all(det.flags & int(Flag.WEAK_EVIDENCE))
    kept = det[weak_profile_check().confirmed(frame, det)]
    assert len(kept) == 1 and found(kept, fruit[:2]) and not found(kept, patch[:2])


def test_weak_evidence_needs_depth():
    color = np.empty((480, 640, 3), np.uint8)
    color[:] = FOLIAGE
    color[discs((480, 640), [(200, 240, 35)])] = PALE_ORANGE
    assert len(profile_detector().detect(make_frame(color))) == 0


def test_the_pale_rim_of_a_ripe_fruit_is_not_offered_again_as_weak_evidence():
    # A ripe fruit with a pale rim 12 px wide, and beside it, touching, a pale fruit of its own.
    color = np.empty((480, 640, 3), np.uint8)
    color[:] = FOLIAGE
    ripe, pale = (250, 240, 45), (337, 240, 40)
    color[discs((480, 640), [pale, ripe])] = PALE_ORANGE
    color[discs((480, 640), [(250, 240, 33)])] = FRUIT["ripe tomato"]
    frame = make_frame(color, depth_mm=spheres_depth([ripe, pale]))
    det = profile_detector().detect(frame)
    det = det[weak_profile_check().confirmed(frame, det)]
    from fieldsize.types import Flag

    weak = (det.flags & int(Flag.WEAK_EVIDENCE)) != 0
    assert int((~weak).sum()) == 1 and found(det[~weak], ripe[:2])
    assert int(weak.sum()) == 1 and found(det[weak], pale[:2]) and not found(det[weak], ripe[:2])


def test_weak_chroma_ratio_must_be_below_the_fruit_colour_ratio():
    with pytest.raises(ValueError, match="weak_chroma_ratio"):
        profile_detector(weak_chroma_ratio=0.6)


def test_a_grey_stream_is_an_error_not_zero_detections():
    from fieldsize.errors import PluginError

    grey = np.repeat(np.random.default_rng(0).integers(0, 255, (480, 640, 1), dtype=np.uint8), 3, axis=2)
    with pytest.raises(PluginError, match="needs a colour image, and frame 0 is grey"):
        profile_detector().detect(make_frame(grey))
    assert len(profile_detector().detect(make_frame())) == 0  # a black frame is a dark scene: no fruit, no error


def test_the_survey_keeps_weak_evidence_only_where_its_depth_check_confirms_it():
    from fieldsize import profile as profiles
    from fieldsize.pipeline import Measuring
    from fieldsize.types import Flag

    color = np.empty((480, 640, 3), np.uint8)
    color[:] = FOLIAGE
    fruit, patch, ripe = (200, 240, 35), (450, 240, 35), (320, 100, 30)
    color[discs((480, 640), [fruit, patch])] = PALE_ORANGE
    color[discs((480, 640), [ripe])] = FRUIT["ripe tomato"]
    frame = make_frame(color, depth_mm=spheres_depth([fruit, ripe]))
    prof, _ = profiles.load("tomato-d435")
    detector, sampler, sizer = profiles.build_plugins(prof)
    checked = Measuring(detector, sampler, sizer, depth_check=weak_profile_check()).measure(frame, {})
    weak = (checked.detections.flags & int(Flag.WEAK_EVIDENCE)) != 0
    assert len(checked) == 2 and found(checked.detections[weak], fruit[:2]) and found(checked.detections[~weak], ripe[:2])
    unchecked = Measuring(detector, sampler, sizer).measure(frame, {})  # no depth check: no weak evidence kept
    assert len(unchecked) == 1 and found(unchecked.detections, ripe[:2])
