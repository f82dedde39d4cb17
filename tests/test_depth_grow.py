"""A colour patch on a fruit grows to the fruit's rim along its depth surface (the colour detector's
grow_in_depth); a patch on a wall, on the ground or beside another fruit's blob does not run on."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import make_frame, make_intrinsics, sphere_depth_mm, sphere_on_wall_mm
from fieldsize import registry
from fieldsize_builtin.detectors._depth_grow import grow_in_depth

INTR = make_intrinsics()  # a D435's colour camera at 640x480
CENTRE = np.array([0.0, 0.0, 800.0])
RADIUS = 30.0


def noisy(depth_mm: np.ndarray, sigma_mm: float, seed: int = 0) -> np.ndarray:
    """Depth with the smoothed noise of a stereo matcher (neighbours correlated over a few pixels)."""
    import cv2

    noise = np.random.default_rng(seed).normal(0.0, 1.0, depth_mm.shape).astype(np.float32)
    noise = cv2.GaussianBlur(noise, (0, 0), 1.5)
    return (depth_mm + noise * (sigma_mm / noise.std())).astype(np.float32)


def patch_of(silhouette: np.ndarray, side: str = "left") -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """A third of the silhouette (its left or upper part), as a blob's mask and box."""
    ys, xs = np.nonzero(silhouette)
    x1, y1, x2, y2 = xs.min(), ys.min(), xs.max() + 1, ys.max() + 1
    part = silhouette.copy()
    if side == "left":
        part[:, x1 + (x2 - x1) // 3 :] = False
    else:
        part[y1 + (y2 - y1) // 3 :, :] = False
    ys, xs = np.nonzero(part)
    box = (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1)
    return part[box[1] : box[3], box[0] : box[2]], box


def grow(depth_mm, patch, box, claimed=None):
    claimed = np.zeros(depth_mm.shape, np.int32) if claimed is None else claimed
    claimed[box[1] : box[3], box[0] : box[2]][patch] = 1
    return grow_in_depth(depth_mm, patch, box, claimed, 1, INTR, INTR.fx, 120.0)


def truth_box(silhouette: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(silhouette)
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1])


@pytest.mark.parametrize("sigma_mm", [0.0, 2.0])
@pytest.mark.parametrize("side", ["left", "top"])
def test_a_patch_on_a_fruit_grows_to_the_fruit(sigma_mm, side):
    depth, silhouette = sphere_on_wall_mm(INTR, CENTRE, RADIUS, 1100.0)
    depth = noisy(depth, sigma_mm)
    patch, box = patch_of(silhouette, side)
    grown = grow(depth, patch, box)
    assert grown is not None
    assert np.abs(np.array(grown.box) - truth_box(silhouette)).max() <= 3  # the rim's steepest pixels may stay out
    full = np.zeros(silhouette.shape, bool)
    full[grown.box[1] : grown.box[3], grown.box[0] : grown.box[2]] = grown.mask
    assert (full & silhouette).sum() / silhouette.sum() > 0.9 and not (full & ~silhouette).sum() > 0.02 * silhouette.sum()


def test_a_patch_on_a_wall_runs_on_and_is_left_as_it_was():
    depth = np.full((INTR.height, INTR.width), 900.0, np.float32)
    patch = np.ones((30, 30), bool)
    assert grow(depth, patch, (300, 200, 330, 230)) is None


def test_a_fruit_resting_on_the_ground_is_not_grown_into_the_ground():
    """The ground, seen from above, meets the fruit's underside at the fruit's own depth: the fill runs on
    over the ground and reaches the disc."""
    z, hit = sphere_depth_mm(INTR, CENTRE, RADIUS)
    bottom = np.nonzero(hit.any(axis=1))[0].max()
    rim_mm = float(z[bottom][hit[bottom]].max())
    v = np.arange(INTR.height, dtype=np.float32)[:, None]
    ground = np.broadcast_to(rim_mm - 1.5 * (v - bottom), (INTR.height, INTR.width))
    depth = np.minimum(ground, z).astype(np.float32)
    patch, box = patch_of(hit, "top")
    assert grow(depth, patch, box) is None


def test_growth_never_takes_another_blobs_pixels():
    left, right = np.array([-31.0, 0.0, 800.0]), np.array([31.0, 0.0, 800.0])
    za, hit_a = sphere_depth_mm(INTR, left, RADIUS)
    zb, hit_b = sphere_depth_mm(INTR, right, RADIUS)
    depth = np.full((INTR.height, INTR.width), 1100.0)
    depth = np.minimum(depth, np.minimum(za, zb)).astype(np.float32)
    claimed = np.zeros(depth.shape, np.int32)
    claimed[hit_b] = 2  # the right fruit is a blob of its own
    patch, box = patch_of(hit_a, "left")
    grown = grow(depth, patch, box, claimed)
    assert grown is not None
    full = np.zeros(depth.shape, bool)
    full[grown.box[1] : grown.box[3], grown.box[0] : grown.box[2]] = grown.mask
    assert not (full & hit_b).any() and (full & hit_a).sum() / hit_a.sum() > 0.9


def test_a_blob_that_covers_its_fruit_already_is_left_as_it_was():
    depth, silhouette = sphere_on_wall_mm(INTR, CENTRE, RADIUS, 1100.0)
    box = tuple(int(v) for v in truth_box(silhouette))
    patch = silhouette[box[1] : box[3], box[0] : box[2]]
    assert grow(depth.astype(np.float32), patch, box) is None


def test_the_colour_detector_sizes_a_breaker_by_its_whole_fruit_only_when_asked():
    depth, silhouette = sphere_on_wall_mm(INTR, CENTRE, RADIUS, 1100.0)
    rgb = np.zeros((INTR.height, INTR.width, 3), np.uint8)
    rgb[:] = (60, 110, 50)  # leaves behind
    rgb[silhouette] = (150, 170, 60)  # a breaker's yellow-green skin: not fruit colour
    blush, box = patch_of(silhouette, "left")
    rgb[box[1] : box[3], box[0] : box[2]][blush] = (200, 40, 30)  # its red blush
    frame = make_frame(color=rgb, depth_mm=noisy(depth, 1.5), intrinsics=INTR)
    options = {"ranges": [{"hue_deg": [330, 60], "saturation": [0.4, 1.0], "value": [0.15, 1.0]}],
               "min_area_px": 150}
    plain = registry.load("detectors", "color", options).detect(frame)
    grown = registry.load("detectors", "color", {**options, "grow_in_depth": True}).detect(frame)
    assert len(plain) == len(grown) == 1
    truth = truth_box(silhouette)
    assert (plain.xyxy[0, 2] - plain.xyxy[0, 0]) < 0.5 * (truth[2] - truth[0])  # the blush alone
    assert np.abs(grown.xyxy[0] - truth).max() <= 3
    assert grown.mask[0].sum() > 0.9 * silhouette.sum()


def breaker_on_wall() -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """A yellow-green breaker (skin not of fruit colour) in front of a wall of leaves: RGB to paint blushes
    on, depth, the fruit's silhouette and its centre (row, column)."""
    depth, silhouette = sphere_on_wall_mm(INTR, CENTRE, RADIUS, 1100.0)
    rgb = np.zeros((INTR.height, INTR.width, 3), np.uint8)
    rgb[:] = (60, 110, 50)
    rgb[silhouette] = (150, 170, 60)
    ys, xs = np.nonzero(silhouette)
    return rgb, depth, silhouette, int(ys.mean()), int(xs.mean())


RED_RANGE = [{"hue_deg": [330, 60], "saturation": [0.4, 1.0], "value": [0.15, 1.0]}]


def test_a_blush_smaller_than_a_fruit_is_kept_only_where_it_grows_to_one():
    """With growth in depth the smallest area is the fruit's: a blush below min_area_px on a fruit is found,
    the same blush on a wall is not."""
    rgb, depth, silhouette, cy, cx = breaker_on_wall()
    rgb[cy - 6 : cy + 6, cx - 6 : cx + 6] = (200, 40, 30)  # 144 px of blush on a fruit of about 1800
    rgb[100:112, 100:112] = (200, 40, 30)  # and as much red on the wall
    options = {"ranges": RED_RANGE, "min_area_px": 400, "grow_in_depth": True}
    frame = make_frame(color=rgb, depth_mm=noisy(depth, 1.5), intrinsics=INTR)
    found = registry.load("detectors", "color", options).detect(frame)
    assert len(found) == 1
    assert np.abs(found.xyxy[0] - truth_box(silhouette)).max() <= 3
    without = registry.load("detectors", "color", {**options, "grow_in_depth": False}).detect(frame)
    assert len(without) == 0


def test_two_blush_patches_on_one_fruit_are_one_detection():
    rgb, depth, silhouette, cy, cx = breaker_on_wall()
    rgb[cy - 12 : cy - 2, cx - 12 : cx + 12] = (200, 40, 30)  # two blushes with skin between them
    rgb[cy + 4 : cy + 14, cx - 12 : cx + 12] = (200, 40, 30)
    options = {"ranges": RED_RANGE, "min_area_px": 150, "open_px": 0, "close_px": 0, "grow_in_depth": True}
    frame = make_frame(color=rgb, depth_mm=noisy(depth, 1.5), intrinsics=INTR)
    assert len(registry.load("detectors", "color", {**options, "grow_in_depth": False}).detect(frame)) == 2
    found = registry.load("detectors", "color", options).detect(frame)
    assert len(found) == 1 and np.abs(found.xyxy[0] - truth_box(silhouette)).max() <= 3


def touching_pair() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two fruit side by side at one depth, pressed together (their surfaces meet without a depth step),
    in front of leaves: depth, and each fruit's silhouette."""
    za, hit_a = sphere_depth_mm(INTR, np.array([-27.0, 0.0, 800.0]), RADIUS)
    zb, hit_b = sphere_depth_mm(INTR, np.array([27.0, 0.0, 800.0]), RADIUS)
    depth = np.minimum(np.full(za.shape, 1100.0), np.minimum(za, zb)).astype(np.float32)
    return depth, hit_a & (za <= zb), hit_b & (zb < za)


def test_a_blush_on_a_fruit_touching_a_green_one_is_not_grown_into_both():
    depth, a, b = touching_pair()
    ys, xs = np.nonzero(a)
    cy, cx = int(ys.mean()), int(xs.mean())
    patch_box = (cx - 8, cy - 8, cx + 8, cy + 8)
    patch = np.ones((16, 16), bool)
    grown = grow(noisy(depth, 1.0), patch, patch_box)
    if grown is not None:  # grown to its own fruit at most
        full = np.zeros(depth.shape, bool)
        full[grown.box[1] : grown.box[3], grown.box[0] : grown.box[2]] = grown.mask
        assert (full & b).sum() < 0.05 * b.sum()


def test_a_fruit_found_whole_by_its_colour_is_not_grown_into_its_green_neighbour():
    depth, a, b = touching_pair()
    box = tuple(int(v) for v in truth_box(a))
    assert grow(noisy(depth, 1.0), a[box[1] : box[3], box[0] : box[2]], box) is None
