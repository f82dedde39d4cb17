"""Splitting colour blobs at depth steps: fruit hiding fruit (plugins/fieldsize_builtin/detectors/_depth_split.py)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import make_frame, make_intrinsics
from fieldsize_builtin.detectors._depth_split import (
    split_at_depth_edges,
    stereo_sigma_mm,
)

from fieldsize import registry
from fieldsize.geometry import box_iou
from fieldsize.types import Frame

F_PX = 615.0  # colour focal length of the synth D435 at 640x480
SHAPE = (480, 640)


def _spheres(shape: tuple[int, int], spheres: list[tuple[float, float, float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """Depth (mm, 0 = background) and owner index (-1 = none) of spheres (u, v, z_centre_mm, radius_mm) seen
    through a pinhole of focal length F_PX, the nearest surface winning."""
    v, u = np.mgrid[: shape[0], : shape[1]].astype(float)
    depth = np.full(shape, np.inf)
    owner = np.full(shape, -1)
    for k, (cu, cv, zc, radius) in enumerate(spheres):
        r_mm = np.hypot(u - cu, v - cv) * zc / F_PX  # lateral distance from the centre's line of sight, at zc
        inside = r_mm < radius
        z = np.where(inside, zc - np.sqrt(np.maximum(radius**2 - r_mm**2, 0.0)), np.inf)
        nearer = z < depth
        depth[nearer], owner[nearer] = z[nearer], k
    return np.where(np.isfinite(depth), depth, 0.0), owner


def _box(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)


def _stereo_noise(depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    noisy = depth + rng.standard_normal(depth.shape) * stereo_sigma_mm(depth, 383.0, 50.0, 0.08)
    return np.where(depth > 0, np.round(noisy), 0.0)  # whole millimetres, as a D435 reports them


def test_overlapping_spheres_split_into_their_visible_regions() -> None:
    # Two 30 mm fruit, centres 60 mm apart in depth: at the front one's outline the depth steps ~30 mm.
    depth, owner = _spheres((120, 160), [(70, 60, 700.0, 30.0), (105, 55, 760.0, 30.0)])
    mask = owner >= 0
    parts = split_at_depth_edges(mask, depth, min_area_px=150, min_jump_mm=15.0, noise_sigmas=6.0)
    assert len(parts) == 2
    assert np.array_equal(np.logical_or.reduce(parts), mask)  # the parts cover the mask ...
    assert sum(int(p.sum()) for p in parts) == int(mask.sum())  # ... and do not overlap
    parts.sort(key=lambda p: _box(p)[0])
    for k, part in enumerate(parts):
        visible = owner == k
        assert box_iou(_box(part)[None], _box(visible)[None])[0, 0] > 0.95
        assert (part & visible).sum() / visible.sum() > 0.97


def test_overlapping_spheres_split_with_noise_and_holes() -> None:
    rng = np.random.default_rng(4)
    depth, owner = _spheres((120, 160), [(70, 60, 700.0, 30.0), (105, 55, 760.0, 30.0)])
    depth = _stereo_noise(depth, rng)
    depth[rng.random(depth.shape) < 0.02] = 0.0  # dropouts
    depth[50:60, 95:100] = 0.0  # a hole straddling the step: no cut by itself, no leak either
    parts = split_at_depth_edges(owner >= 0, depth, min_area_px=150, min_jump_mm=15.0, noise_sigmas=6.0)
    assert len(parts) == 2
    parts.sort(key=lambda p: _box(p)[0])
    for k, part in enumerate(parts):
        assert (part & (owner == k)).sum() / (owner == k).sum() > 0.95


def test_single_noisy_sphere_with_holes_stays_whole() -> None:
    rng = np.random.default_rng(7)
    for seed_offset in range(5):
        depth, owner = _spheres((100, 100), [(50, 50, 650.0 + 50 * seed_offset, 32.0)])
        mask = owner >= 0
        depth = _stereo_noise(depth, rng)
        depth[42:50, 44:56] = 0.0  # a specular hole
        depth[:, :34] = 0.0  # a stereo shadow over the left rim
        depth[mask & (rng.random(mask.shape) < 0.01)] = 0.0
        parts = split_at_depth_edges(mask, depth, min_area_px=150, min_jump_mm=15.0, noise_sigmas=6.0)
        assert len(parts) == 1 and parts[0] is mask


def test_rim_steps_do_not_split_a_sphere() -> None:
    # With a tiny threshold the whole steep rim is a cut; it frays the outline but encloses nothing big.
    depth, owner = _spheres((100, 100), [(50, 50, 700.0, 32.0)])
    parts = split_at_depth_edges(owner >= 0, depth, min_area_px=150, min_jump_mm=2.0, noise_sigmas=0.0)
    assert len(parts) == 1


def test_side_by_side_fruit_at_one_depth_are_not_split() -> None:
    depth, owner = _spheres((100, 160), [(52, 50, 700.0, 30.0), (104, 50, 700.0, 30.0)])
    mask = owner >= 0
    assert mask[50, 78]  # they touch
    assert split_at_depth_edges(mask, depth, min_area_px=150, min_jump_mm=15.0, noise_sigmas=6.0) == [mask]


def test_a_fruit_merged_with_sunlit_soil_far_behind_comes_out_alone() -> None:
    # Orange soil 1.5 m behind the fruit passes the colour gate in ragged patches around it: one blob. No
    # soil patch is a fruit-shaped part, but none of it lies within a fruit's depth of the fruit either.
    depth, owner = _spheres((120, 160), [(70, 60, 700.0, 30.0)])
    fruit = owner == 0
    rng = np.random.default_rng(5)
    soil = (rng.random(fruit.shape) < 0.55) & ~fruit
    soil = cv2.morphologyEx(soil.astype(np.uint8), cv2.MORPH_OPEN, np.ones((2, 2), np.uint8)) > 0
    ring = cv2.dilate(fruit.astype(np.uint8), np.ones((25, 25), np.uint8)) > 0
    mask = fruit | (soil & ring)
    depth = np.where(fruit, depth, 2200.0)
    (alone,) = split_at_depth_edges(mask, depth, min_area_px=150, min_jump_mm=15.0, noise_sigmas=6.0)
    assert (alone & fruit).sum() >= 0.97 * fruit.sum()
    rim = cv2.dilate(fruit.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))) > 0
    assert not (alone & ~rim).any()  # of the soil only a rim as wide as depth and colour edges may disagree
    assert (mask & ~rim).sum() > 0.25 * fruit.sum()  # and there was more of it


def test_a_fruit_hanging_in_front_of_a_fruit_coloured_board_is_never_joined_to_it() -> None:
    # A red fruit 0.3 m in front of an orange crate; their shared border need not show one clean step: here
    # mixed pixels ramp from the fruit's rim to the crate over 5 px, each a step, so the cut between them is
    # 5 px wide and no pixel of the fruit steps straight onto the crate. But no one fruit spans 0.3 m of depth.
    depth, owner = _spheres((120, 200), [(70, 60, 700.0, 30.0)])
    fruit = owner == 0
    board = np.zeros(fruit.shape, bool)
    board[20:110, 95:190] = True
    mask = fruit | board
    rim = float(depth[fruit].max())
    away = cv2.distanceTransform((~fruit).view(np.uint8), cv2.DIST_L2, 3)
    ramp = rim + (1000.0 - rim) * np.clip(away / 6.0, 0.0, 1.0)
    depth = np.where(fruit, depth, np.where(board, ramp, 0.0))
    parts = split_at_depth_edges(mask, depth, min_area_px=150, min_jump_mm=15.0, noise_sigmas=6.0)
    assert len(parts) == 2
    front = max(parts, key=lambda p: (p & fruit).sum())
    assert box_iou(_box(front)[None], _box(fruit)[None])[0, 0] > 0.9


def _stalk(depth: np.ndarray, mask: np.ndarray, columns: slice, z_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """A stalk 8 px wide running top to bottom in front of the blob, fruit-coloured enough to be in the mask."""
    depth, mask = depth.copy(), mask.copy()
    strip = np.zeros(mask.shape, bool)
    strip[:, columns] = True
    strip &= mask
    depth[strip], mask[strip] = z_mm, True
    return depth, mask


def test_a_stalk_across_a_fruit_whose_sides_differ_in_depth_does_not_split_it() -> None:
    # A steep rim (or the D435's smearing) seen through a stalk: the side left of the stalk is 30 mm farther,
    # so both sides step onto the stalk, and the stalk strip (8 px by 60) is thick enough to be a part.
    depth, owner = _spheres((100, 100), [(50, 50, 700.0, 32.0)])
    mask = owner >= 0
    depth[:, :40] += 30.0
    depth, mask = _stalk(depth, mask, slice(40, 48), 640.0)
    assert (depth[50, 39] - depth[50, 48]) > 15.0  # the two sides really differ by a step
    assert split_at_depth_edges(mask, depth, min_area_px=150, min_jump_mm=15.0, noise_sigmas=6.0) == [mask]


def test_fruit_hiding_fruit_with_a_stalk_over_their_border_still_split() -> None:
    depth, owner = _spheres((120, 160), [(70, 60, 700.0, 30.0), (105, 55, 760.0, 30.0)])
    mask = owner >= 0
    strip = np.zeros(mask.shape, bool)
    strip[20:30, 60:120] = True  # across the top of the two fruit's border
    strip &= mask
    depth[strip] = 650.0
    parts = split_at_depth_edges(mask, depth, min_area_px=150, min_jump_mm=15.0, noise_sigmas=6.0)
    assert len(parts) == 2
    parts.sort(key=lambda p: _box(p)[0])
    for k, part in enumerate(parts):
        assert (part & (owner == k)).sum() / (owner == k).sum() > 0.9


def test_no_depth_gives_the_mask_back() -> None:
    _, owner = _spheres((100, 160), [(70, 50, 700.0, 30.0), (105, 50, 760.0, 30.0)])
    mask = owner >= 0
    assert split_at_depth_edges(mask, np.zeros(mask.shape), 150, 15.0, 6.0) == [mask]
    assert split_at_depth_edges(mask, np.full(mask.shape, np.nan), 150, 15.0, 6.0) == [mask]


def _fruit_frame(depth_units: np.ndarray | None = None) -> tuple[Frame, np.ndarray]:
    """Two red fruit on green leaves, the right one 60 mm behind (centres) and half hidden; and the owner image."""
    depth, owner = _spheres(SHAPE, [(300, 240, 700.0, 30.0), (335, 235, 760.0, 30.0)])
    color = np.zeros((*SHAPE, 3), np.uint8)
    color[:] = (40, 110, 40)
    color[owner == 0] = (200, 30, 20)
    color[owner == 1] = (220, 60, 20)
    raw = np.round(depth).astype(np.uint16) if depth_units is None else depth_units
    raw = np.where(owner >= 0, raw, np.uint16(1400)) if depth_units is None else raw
    intr = make_intrinsics(width=SHAPE[1], height=SHAPE[0], fx=F_PX, cx=320.0, cy=240.0)
    return make_frame(color, raw.astype(np.uint16), intrinsics=intr), owner


@pytest.mark.parametrize("downscale", [1, 2])
def test_detector_splits_fruit_hiding_fruit_only_when_asked(downscale: int) -> None:
    frame, owner = _fruit_frame()
    options = {"ranges": [{"hue_deg": [330, 60]}], "downscale": downscale, "split_touching": True}
    off = registry.load("detectors", "color", options).detect(frame)
    assert len(off) == 1
    on = registry.load("detectors", "color", {**options, "split_depth_edges": True}).detect(frame)
    assert len(on) == 2
    truth = np.array([_box(owner == 0), _box(owner == 1)])
    iou = box_iou(on.xyxy, truth)
    assert sorted(iou.argmax(1)) == [0, 1]
    assert iou.max(1).min() > 0.85
    assert on.mask.sum() == off.mask.sum()  # the parts share out the blob's pixels (the wall's rim in it too)


def test_detector_with_depth_split_and_no_depth_finds_the_blob() -> None:
    frame, _ = _fruit_frame(np.zeros(SHAPE, np.uint16))
    detector = registry.load("detectors", "color", {"ranges": [{"hue_deg": [330, 60]}], "split_depth_edges": True})
    assert len(detector.detect(frame)) == 1


def test_depth_split_options_are_checked() -> None:
    from fieldsize_builtin.detectors.color import ColorDetector

    with pytest.raises(ValueError):
        ColorDetector.Config(depth_jump_mm=0.0)
    with pytest.raises(ValueError):
        ColorDetector.Config(depth_jump_sigma=3.0)  # extra keys are refused: a typo is not ignored


def _row_frame(tmp_path: Path, seed: int, frames: int, index: int) -> tuple[Frame, list[dict[str, object]]]:
    """Frame `index` of `fieldsize synth row` (seed, frames) with its truth rows, rendered alone.

    Generating the whole recording takes half a minute; this renders only the one frame, with the same
    scene, pose and noise draws as `generate`, and plays it back through the .db3 writer and reader.
    """
    from fieldsize.sources import open_source
    from fieldsize.sources.rs_writer import RealSenseWriter
    from fieldsize.synth import depth_model as dm
    from fieldsize.synth.generate import DEPTH_SCALE_M, _render_geometry, _sensor_image
    from fieldsize.synth.raycast import bounding_spheres
    from fieldsize.synth.rig import Rays, d435_rig
    from fieldsize.synth.scenarios import FPS, SCENARIOS

    rig = d435_rig(640, 480)
    scene = SCENARIOS["row"].build(np.random.default_rng([seed, 0]), frames, rig)
    model = dm.DepthModel()
    geometry = _render_geometry(scene, bounding_spheres(scene.objects), scene.poses[index], rig,
                                (Rays.of(rig.color), Rays.of(rig.depth)), model)
    rng = np.random.default_rng([seed, 1, index])
    colour = _sensor_image(geometry.colour, geometry.colour_noise_sigma, rng)
    depth = dm.measure(model, geometry.depth, rig.depth.fx, DEPTH_SCALE_M, rng)
    path = tmp_path / "row-frame.db3"
    with RealSenseWriter(path, rig.color, rig.depth, rig.depth_to_color, DEPTH_SCALE_M, FPS) as writer:
        writer.write(colour, depth, 0.0)
    with open_source(str(path)) as source:
        frame = next(iter(source))
    return frame, geometry.truth


def test_three_fruit_of_a_synth_truss_become_their_own_detections(tmp_path: Path) -> None:
    # Seed 1's row, frame 75: a half-ripe fruit in front of two others, one colour blob about (349, 181, 454, 245).
    from fieldsize import profile as profiles

    frame, truth = _row_frame(tmp_path, seed=1, frames=300, index=75)
    truth_xyxy = np.array([[r["x1"], r["y1"], r["x2"], r["y2"]] for r in truth], float)
    prof, _ = profiles.load("tomato-d435")
    options = dict(prof.detector.options)
    blob = np.array([[349, 181, 454, 245]], float)

    def near_blob(options: dict) -> np.ndarray:
        xyxy = registry.load("detectors", "color", options).detect(frame).xyxy
        return xyxy[box_iou(xyxy, blob)[:, 0] > 0.1]

    before = near_blob({**options, "split_depth_edges": False})
    assert len(before) == 1 and box_iou(before, blob)[0, 0] > 0.9
    after = near_blob({**options, "split_depth_edges": True})
    assert len(after) >= 2
    iou = box_iou(after, truth_xyxy)
    assert iou.max(1).min() >= 0.5
    assert len(set(iou.argmax(1))) == len(after)  # each part is a different fruit
