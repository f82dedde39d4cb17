"""fieldsize's own sampler and sizer, on ray-cast spheroids whose centre and size are known exactly."""

import numpy as np
import pytest
from conftest import make_frame, make_intrinsics

from fieldsize import registry
from fieldsize.types import Detections, Flag
from fieldsize_builtin._spheroid import complete_silhouettes, silhouette

INTR = make_intrinsics()  # 640 x 480, f = 615 px, principal point (319.5, 239.5)


def render(spheroids, plane_mm=1500.0, occluders=()):
    """Depth (mm) of spheroids (cx, cy, cz, a, c) with a vertical axis, in front of a plane; masks per fruit.

    `occluders` are fronto-parallel rectangles (u0, v0, u1, v1, z_mm), drawn where they are nearer.
    """
    u, v = np.meshgrid(np.arange(INTR.width), np.arange(INTR.height))
    d = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones_like(u, float)], -1)
    depth = np.full(u.shape, plane_mm)
    owner = np.full(u.shape, -1)
    for k, (cx, cy, cz, a, c) in enumerate(spheroids):
        # Ray t*d hits (x-cx)^2/a^2 + (y-cy)^2/c^2 + (z-cz)^2/a^2 = 1; solve for the nearer t.
        s = np.array([1 / a, 1 / c, 1 / a])
        dd, oo = d * s, -np.array([cx, cy, cz]) * s
        qa, qb, qc = (dd**2).sum(-1), 2 * (dd * oo).sum(-1), (oo**2).sum() - 1
        disc = qb**2 - 4 * qa * qc
        t = (-qb - np.sqrt(np.where(disc > 0, disc, np.nan))) / (2 * qa)
        z = t  # d has z = 1, so t is the depth
        hit = np.isfinite(z) & (z < depth)
        depth[hit] = z[hit]
        owner[hit] = k
    for u0, v0, u1, v1, z in occluders:
        region = (slice(v0, v1), slice(u0, u1))
        nearer = depth[region] > z
        depth[region][nearer] = z
        owner[region][nearer] = -2
    masks = np.stack([owner == k for k in range(len(spheroids))])
    return depth, masks


def frame_and_detections(spheroids, noise_mm=0.0, holes=0.0, seed=0, **kw):
    depth, masks = render(spheroids, **kw)
    rng = np.random.default_rng(seed)
    depth = depth + rng.normal(0, noise_mm, depth.shape)
    raw = np.round(depth * 10).astype(np.uint16)  # 0.1 mm units keep the test about geometry, not rounding
    raw[rng.random(raw.shape) < holes] = 0
    frame = make_frame(depth=raw, depth_scale=0.0001, intrinsics=INTR)
    boxes = []
    for m in masks:
        ys, xs = np.nonzero(m)
        boxes.append([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1])
    n = len(masks)
    return frame, Detections(np.array(boxes, float), np.ones(n), np.zeros(n), ["fruit"] * n, mask=masks)


def plugins(sampler, sizer, **sampler_options):
    return registry.load("samplers", sampler, sampler_options), registry.load("sizers", sizer)


def measure(frame, detections, sampler, sizer, **sampler_options):
    sa, si = plugins(sampler, sizer, **sampler_options)
    samples = sa.sample(frame, detections)
    return samples, si.size(frame, detections, samples)


FRUIT = (40.0, -30.0, 500.0, 32.0, 27.0)  # centre (mm), horizontal and vertical semi-axes


def test_seed_methods_carry_the_front_surface_bias_and_ours_removes_it():
    frame, dets = frame_and_detections([FRUIT])
    _, seed = measure(frame, dets, "center-point", "bbox-thin-lens")
    _, fixed = measure(frame, dets, "center-point", "surface-corrected")
    # The box centre sees the front of the fruit, a radius (32 mm) nearer than its centre, and thin
    # lens at that depth makes it small by about r / Z (6%).
    assert seed.center_mm[0, 2] - FRUIT[2] == pytest.approx(-32.0, abs=1.5)
    assert seed.width_mm[0] / 64.0 == pytest.approx(1 - 32 / 500, abs=0.02)
    np.testing.assert_allclose(fixed.center_mm[0], FRUIT[:3], atol=1.0)
    assert fixed.width_mm[0] == pytest.approx(64.0, abs=1.0)
    assert fixed.height_mm[0] == pytest.approx(54.0, abs=1.0)


def test_spheroid_cap_finds_the_centre_through_noise_and_holes():
    frame, dets = frame_and_detections([FRUIT], noise_mm=1.5, holes=0.3)
    samples, m = measure(frame, dets, "spheroid-cap", "surface-corrected", depth_offset_mm=0.0)
    np.testing.assert_allclose(samples.center_mm[0], FRUIT[:3], atol=1.0)
    np.testing.assert_allclose(m.center_mm[0], FRUIT[:3], atol=1.0)
    assert samples.radius_mm[0] == pytest.approx(32.0, abs=1.0)
    # A single noisy pixel is what the seed methods rely on; the cap uses all of them.
    _, single = measure(frame, dets, "center-point", "surface-corrected", fallback_radius_px=2)
    assert abs(m.center_mm[0, 2] - FRUIT[2]) < abs(single.center_mm[0, 2] - FRUIT[2]) + 0.5


def test_off_axis_fruit_is_not_inflated_by_perspective():
    far_side = (150.0, 0.0, 450.0, 30.0, 30.0)  # about 18 degrees off the optical axis
    frame, dets = frame_and_detections([far_side])
    _, ours = measure(frame, dets, "spheroid-cap", "surface-corrected", depth_offset_mm=0.0)
    true_width = 60.0
    assert ours.width_mm[0] == pytest.approx(true_width, abs=1.0)
    # Thin lens at the centre's depth would still be inflated by the tangent cone's perspective.
    centre_z = ours.center_mm[0, 2]
    thin_at_centre = centre_z * dets.wh[0, 0] / INTR.fx
    assert thin_at_centre > true_width * 1.04
    assert abs(ours.width_mm[0] - true_width) < 0.25 * (thin_at_centre - true_width)


def test_hidden_outline_is_completed_and_flagged():
    fruit = (0.0, 0.0, 600.0, 35.0, 35.0)
    # A leaf 100 mm in front covers the fruit's right third.
    u_cut = int(INTR.cx + INTR.fx * 12.0 / 600.0)
    frame, dets = frame_and_detections([fruit], occluders=[(u_cut, 0, 640, 480, 500.0)])
    visible_width_px = dets.wh[0, 0]
    whole = complete_silhouettes(frame, dets)
    assert whole.occluded[0] and whole.completed[0]
    true_width_px = 2 * INTR.fx * 35.0 / np.sqrt(600.0**2 - 35.0**2)
    assert visible_width_px < 0.8 * true_width_px
    assert whole.xyxy[0, 2] - whole.xyxy[0, 0] == pytest.approx(true_width_px, rel=0.05)
    samples, m = measure(frame, dets, "spheroid-cap", "surface-corrected", depth_offset_mm=0.0)
    assert m.width_mm[0] == pytest.approx(70.0, rel=0.05)
    assert samples.flags[0] & Flag.OCCLUDED


def test_fruit_in_front_of_a_nearby_object_is_not_called_occluded():
    fruit = (0.0, 0.0, 600.0, 35.0, 35.0)
    u_cut = int(INTR.cx + INTR.fx * 12.0 / 600.0)
    # The same rectangle as above, but behind the fruit: the outline is whole.
    frame, dets = frame_and_detections([fruit], occluders=[(u_cut, 0, 640, 480, 800.0)])
    whole = complete_silhouettes(frame, dets)
    assert not whole.occluded[0]
    np.testing.assert_array_equal(whole.xyxy, dets.xyxy)


def test_a_colour_patch_on_a_fruit_is_a_partial_view_and_the_whole_fruit_is_not():
    # A breaker fruit whose colour gate passes only a blush patch: its surface runs on past the patch.
    fruit = (0.0, 0.0, 600.0, 35.0, 35.0)
    frame, dets = frame_and_detections([fruit], noise_mm=0.5, seed=3)
    whole = complete_silhouettes(frame, dets)
    assert not whole.partial[0] and whole.continuing_fraction[0] < 0.05
    u, v = np.meshgrid(np.arange(INTR.width), np.arange(INTR.height))
    patch = dets.mask[0] & ((u - INTR.cx) ** 2 + (v - INTR.cy + 5) ** 2 < 18.0**2)
    ys, xs = np.nonzero(patch)
    blush = Detections(np.array([[xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]], float), np.ones(1), np.zeros(1),
                       ["fruit"], mask=patch[None])
    seen = complete_silhouettes(frame, blush)
    assert seen.partial[0] and seen.continuing_fraction[0] > 0.5
    samples, m = measure(frame, blush, "spheroid-cap", "surface-corrected", depth_offset_mm=0.0)
    assert samples.flags[0] & Flag.PARTIAL and (m.flags[0] & Flag.PARTIAL) == 0  # the sampler flags it, once
    from fieldsize.fusion import NOT_FOR_SIZE

    assert NOT_FOR_SIZE & Flag.PARTIAL


def test_a_shadowed_underside_missing_from_the_mask_is_completed_from_the_lit_outline():
    # Sun from above: the colour gate misses the dark lower third of the fruit, where its surface runs on
    # past the mask. The rest of the outline steps back to the wall: the ellipse through it is the fruit.
    fruit = (0.0, 0.0, 600.0, 35.0, 35.0)
    frame, dets = frame_and_detections([fruit], noise_mm=0.5, seed=4)
    radius_px = INTR.fx * 35.0 / 600.0
    lit = dets.mask[0] & (np.arange(INTR.height)[:, None] < INTR.cy + 0.35 * radius_px)
    ys, xs = np.nonzero(lit)
    top = Detections(np.array([[xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]], float), np.ones(1), np.zeros(1),
                     ["fruit"], mask=lit[None])
    whole = complete_silhouettes(frame, top)
    assert whole.continuing_fraction[0] > 0.2 and whole.completed[0] and not whole.partial[0]
    assert whole.xyxy[0, 3] - whole.xyxy[0, 1] == pytest.approx(dets.wh[0, 1], rel=0.08)  # an ellipse through an arc
    samples, m = measure(frame, top, "spheroid-cap", "surface-corrected", depth_offset_mm=0.0)
    assert not samples.flags[0] & Flag.PARTIAL and samples.flags[0] & Flag.OCCLUDED
    assert m.height_mm[0] == pytest.approx(70.0, rel=0.08) and m.width_mm[0] == pytest.approx(70.0, rel=0.05)


def test_silhouette_angles_match_a_sphere():
    sphere = (0.0, 0.0, 500.0, 40.0, 40.0)
    _, dets = frame_and_detections([sphere])
    sil = silhouette(INTR, dets.xyxy)
    semi_w, semi_h = sil.semi_axes(np.hypot(500.0, 0.0))
    assert semi_w[0] == pytest.approx(40.0, abs=0.7) and semi_h[0] == pytest.approx(40.0, abs=0.7)


def test_without_masks_the_box_ellipse_is_sampled():
    frame, dets = frame_and_detections([FRUIT], noise_mm=1.0)
    boxes_only = Detections(dets.xyxy, dets.confidence, dets.class_id, dets.class_name)  # as YOLO gives
    samples, m = measure(frame, boxes_only, "spheroid-cap", "surface-corrected", depth_offset_mm=0.0)
    np.testing.assert_allclose(samples.center_mm[0], FRUIT[:3], atol=1.5)
    assert m.width_mm[0] == pytest.approx(64.0, abs=1.5)


def test_two_fruit_in_one_detection_are_flagged_and_not_sized():
    near, far = (-20.0, 0.0, 450.0, 30.0, 30.0), (45.0, 10.0, 520.0, 30.0, 30.0)
    frame, dets = frame_and_detections([near, far])
    merged = Detections(
        [[dets.xyxy[:, 0].min(), dets.xyxy[:, 1].min(), dets.xyxy[:, 2].max(), dets.xyxy[:, 3].max()]],
        [1.0], [0], ["fruit"], mask=dets.mask.any(axis=0, keepdims=True),
    )
    samples, m = measure(frame, merged, "spheroid-cap", "surface-corrected", depth_offset_mm=0.0)
    assert samples.flags[0] & Flag.SHAPE_REJECTED
    assert np.isnan(m.width_mm[0]) and np.isfinite(m.center_mm[0]).all()
    single, _ = measure(frame, dets[[0]], "spheroid-cap", "surface-corrected", depth_offset_mm=0.0)
    assert not single.flags[0] & Flag.SHAPE_REJECTED
