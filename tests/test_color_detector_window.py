"""The colour detector's cheaper paths (issue 13) give exactly what the whole-frame computation gives: cleaning and
labelling within the candidates' window, Lab for the candidates alone, medians, the grey check."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from conftest import make_frame, make_intrinsics, sphere_depth_mm

import fieldsize_builtin
from fieldsize.types import Flag
from fieldsize_builtin.detectors import color
from fieldsize_builtin.detectors._depth_split import _compactness, _depth_steps, _occlusion_steps, finite_median
from fieldsize_builtin.detectors.color import ColorDetector, _chroma_candidates, _label, _Window, chroma_mask

PROFILE = Path(fieldsize_builtin.__file__).parent / "profiles" / "tomato-d435.yaml"
FOLIAGE = (40, 90, 30)
RIPE, HALF_RIPE, BREAKER, PALE = (200, 30, 20), (224, 122, 36), (214, 150, 90), (200, 140, 95)


def profile_detector() -> ColorDetector:
    return ColorDetector(ColorDetector.Config(**yaml.safe_load(PROFILE.read_text())["detector"]["options"]))


def scene(seed: int, width: int, height: int, fx: float):
    """Foliage with a cluster of fruit of several colours (some touching, some pale, the cluster somewhere in the
    frame, sometimes cut by its border) as spheres in front of a wall, and fruit-coloured flat patches on the
    wall."""
    rng = np.random.default_rng(seed)
    k = make_intrinsics(width=width, height=height, fx=fx)
    color = np.empty((height, width, 3), np.uint8)
    color[:] = FOLIAGE
    depth = np.full((height, width), 900.0)
    yy, xx = np.mgrid[:height, :width]
    cu, cv = rng.uniform(0.0, width), rng.uniform(0.0, height)
    for _ in range(int(rng.integers(4, 12))):
        r = float(rng.uniform(0.03, 0.09) * height)
        u, v = float(cu + rng.normal(0.0, 0.12 * width)), float(cv + rng.normal(0.0, 0.12 * height))
        disc = (xx - u) ** 2 + (yy - v) ** 2 <= r * r
        color[disc] = [RIPE, HALF_RIPE, BREAKER, PALE][int(rng.integers(4))]
        if rng.random() < 0.8:  # a fruit; else a patch on the wall
            z = float(rng.uniform(450.0, 800.0))
            centre = np.array([(u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z])
            zs, hit = sphere_depth_mm(k, centre, r * z / k.fx)
            depth[hit] = np.minimum(depth[hit], zs[hit])
    return make_frame(color, depth_mm=depth, intrinsics=k)


def outputs(detector: ColorDetector, frame) -> tuple:
    d = detector.detect(frame)
    masks = [] if d.mask is None else [np.packbits(m).tobytes() for m in d.mask]
    return d.xyxy.tolist(), d.confidence.tolist(), d.flags.tolist(), masks


@pytest.mark.parametrize(("width", "height", "fx"), [(640, 480, 615.0), (1280, 720, 920.0), (1920, 1080, 1380.0)])
def test_detections_within_the_candidates_window_are_those_of_the_whole_frame(monkeypatch, width, height, fx):
    # 1920x1080 is cleaned at 1280x720 (working_long_side_px): the window is on the downscaled mask.
    frames = [scene(seed, width, height, fx) for seed in range(6 if width == 640 else 2)]
    around = _Window.around
    windows = []

    def seen(strong, weak, margin_px):
        windows.append(around(strong, weak, margin_px))
        return windows[-1]

    def whole_frame(strong, weak, margin_px):
        w = around(strong, weak, margin_px)
        return None if w is None else _Window(0, 0, strong.shape[1], strong.shape[0], strong.shape)

    monkeypatch.setattr(_Window, "around", staticmethod(seen))
    windowed = [outputs(profile_detector(), f) for f in frames]
    monkeypatch.setattr(_Window, "around", staticmethod(whole_frame))
    assert [outputs(profile_detector(), f) for f in frames] == windowed
    # The windows were smaller than the frame, not all at its corner; the scenes held fruit, weak ones too.
    assert all(w.x1 - w.x0 < w.mask_shape[1] or w.y1 - w.y0 < w.mask_shape[0] for w in windows)
    assert any(w.x0 > 0 and w.y0 > 0 for w in windows)
    flags = [f for o in windowed for f in o[2]]
    assert len(flags) >= 2 * len(frames) and any(f & int(Flag.WEAK_EVIDENCE) for f in flags)


def test_the_window_holds_both_masks_with_the_margin_and_starts_on_even_pixels():
    strong = np.zeros((100, 120), np.uint8)
    weak = np.zeros((100, 120), np.uint8)
    assert _Window.around(strong, weak, 5) is None
    assert _Window.around(strong, None, 5) is None
    strong[41:45, 31:36] = 255
    weak[60:70, 100:110] = 255
    w = _Window.around(strong, weak, 5)
    assert (w.x0, w.y0, w.x1, w.y1, w.mask_shape) == (26, 36, 115, 75, (100, 120))
    assert _Window.around(strong, None, 50) == _Window(0, 0, 86, 95, (100, 120))  # clipped to the mask


def test_components_of_a_window_are_numbered_as_in_the_whole_mask():
    # OpenCV numbers components in the raster order of 2x2 blocks: a crop starting on an odd row or column
    # would number some of them otherwise, and reorder the detections.
    rng = np.random.default_rng(3)
    for _ in range(100):
        mask = np.zeros((60, 80), np.uint8)
        for _ in range(12):
            y, x = rng.integers(3, 57), rng.integers(3, 77)
            mask[y : y + rng.integers(1, 3), x : x + rng.integers(1, 3)] = 255
        window = _Window.around(mask, None, int(rng.integers(0, 3)))
        _, _, full = _label(mask)
        _, _, cropped = _label(window.crop(mask))
        cropped[1:, 0] += window.x0
        cropped[1:, 1] += window.y0
        assert np.array_equal(cropped[1:], full[1:])


def test_chroma_of_the_candidates_alone_is_that_of_the_whole_image():
    rng = np.random.default_rng(5)
    rgb = rng.integers(0, 256, (90, 110, 3), np.uint8)
    candidates = np.where(rng.random((90, 110)) < 0.2, 255, 0).astype(np.uint8)
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2Lab)
    got = _chroma_candidates(rgb, candidates, 20.0, 0.55, None, 0.35)
    for mask, ratio in zip(got, (0.55, None, 0.35)):
        assert np.array_equal(mask, chroma_mask(lab, 20.0, ratio) & candidates)
    assert not any(m.any() for m in _chroma_candidates(rgb, np.zeros_like(candidates), 20.0, 0.55))


def test_finite_median_is_numpys_median():
    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 4, 101, 1000):
        for dtype in (np.float32, np.float64):
            values = np.round(rng.uniform(300, 900, n) / 25) * 25  # ties, as depth in whole mm has
            assert finite_median(values.astype(dtype)) == float(np.median(values.astype(dtype)))


def test_compactness_of_a_part_cut_to_its_box_is_that_of_the_part_in_the_mask():
    part = np.zeros((70, 90), bool)
    yy, xx = np.mgrid[:70, :90]
    part[(xx - 51.3) ** 2 + (yy - 33.7) ** 2 <= 17.2**2] = True
    part[30:34, 20:52] = True  # a stalk
    ys, xs = np.nonzero(part)
    box = part[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1]
    assert _compactness(box, (int(xs.min()), int(ys.min()))) == _compactness(part)


def test_the_grey_check_rejects_a_grey_stream_but_not_a_colour_frame_with_grey_regions():
    rng = np.random.default_rng(0)
    grey = np.repeat(rng.integers(0, 255, (480, 640, 1), dtype=np.uint8), 3, axis=2)
    assert color._grey(grey)
    tinted = grey.copy()
    tinted[3, 4, 0] ^= 1  # one pixel off the sparse grid the check looks at first
    assert not color._grey(tinted)
    half = grey.copy()
    half[:, 320:] = FOLIAGE  # a grey left half, colour on the right
    assert not color._grey(half)
    assert not color._grey(np.zeros((480, 640, 3), np.uint8))  # a black frame is a dark scene
    assert len(profile_detector().detect(make_frame(half))) == 0  # and the detector accepts it


def _occlusion_steps_whole_arrays(steps, labels, n):
    """The straightforward count over whole shifted label images, for reference."""

    def shifted(axis, k):
        out = np.zeros_like(labels)
        m = labels.shape[axis]
        if abs(k) < m:
            src, dst = [slice(None)] * 2, [slice(None)] * 2
            if k >= 0:
                src[axis], dst[axis] = slice(k, None), slice(None, m - k)
            else:
                src[axis], dst[axis] = slice(None, m + k), slice(-k, None)
            out[tuple(dst)] = labels[tuple(src)]
        return out

    counts = np.zeros((n + 1, n + 1), np.int64)
    for axis, (a_far, b_far) in enumerate(steps):
        lo = [slice(None)] * 2
        lo[axis] = slice(None, -1)
        for far, near_shift, (k1, k2) in ((b_far, 0, (2, 3)), (a_far, 1, (-1, -2))):
            near = shifted(axis, near_shift)[tuple(lo)]
            behind = np.where(shifted(axis, k1) > 0, shifted(axis, k1), shifted(axis, k2))[tuple(lo)]
            hit = far & (near > 0) & (behind > 0) & (near != behind)
            np.add.at(counts, (near[hit], behind[hit]), 1)
    return counts


def test_occluding_steps_counted_at_the_step_pixels_alone_are_those_counted_over_the_whole_part_image():
    rng = np.random.default_rng(11)
    for _ in range(200):
        h, w = (int(v) for v in rng.integers(1, 30, 2))
        labels = rng.integers(0, 5, (h, w)).astype(np.int32)
        z = rng.uniform(500.0, 700.0, (h, w)).astype(np.float32)
        steps = _depth_steps(z, rng.random((h, w)) < 0.8, np.full((h, w), 30.0, np.float32))
        assert np.array_equal(_occlusion_steps(steps, labels, 4), _occlusion_steps_whole_arrays(steps, labels, 4))


def test_solidity_behind_counts_exactly_the_strictly_nearer_parts():
    rng = np.random.default_rng(13)
    yy, xx = np.mgrid[:60, :80]
    for _ in range(30):
        parts = [(xx - rng.uniform(10, 70)) ** 2 + (yy - rng.uniform(10, 50)) ** 2 <= rng.uniform(6, 18) ** 2
                 for _ in range(int(rng.integers(1, 6)))]
        depth = np.zeros((60, 80), np.float32)
        for p in parts:  # whole hundreds of mm: parts at one depth happen
            depth[p] = float(rng.integers(5, 9) * 100)
        valid = depth > 0
        z = [float(np.median(depth[p & valid])) if (p & valid).any() else np.inf for p in parts]
        expected = []
        for p, zp in zip(parts, z):
            hull = np.zeros(p.shape, np.uint8)
            cv2.fillConvexPoly(hull, cv2.convexHull(cv2.findNonZero(p.view(np.uint8))), 1)
            nearer = np.logical_or.reduce([q for q, zq in zip(parts, z) if zq < zp] + [p])
            expected.append(min(1.0, float((nearer & (hull > 0)).sum()) / max(int(hull.sum()), 1)))
        assert color._solidity_behind(parts, depth) == expected
