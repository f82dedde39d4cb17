"""Regions that stand out in depth are offered as fruit whatever their colour (the colour detector's
depth_proposals): a pale breaker in front of leaves is found, a tilted plane, a dent, a hole, green foliage
and a region cut by the frame's edge are not, and what is offered still has to pass the depth check."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import make_frame, make_intrinsics, sphere_depth_mm, sphere_on_wall_mm
from fieldsize import registry
from fieldsize.depth_check import DepthCheck
from fieldsize.depth_check_options import DepthCheckOptions
from fieldsize.types import Flag
from fieldsize_builtin.detectors._depth_bumps import standing_out
from test_depth_grow import RED_RANGE, noisy, truth_box

INTR = make_intrinsics()
CENTRE = np.array([0.0, 0.0, 800.0])
RADIUS = 30.0
SIZES = (18.0, 120.0)
BREAKER_RGB = (180, 150, 120)  # a breaker the light greyed: hue 30, saturation 0.33, below the colour range's 0.4
LEAF_RGB = (60, 110, 50)  # hue 108
OPTIONS = {"ranges": RED_RANGE, "depth_proposals": True}


def bumps(depth_mm: np.ndarray) -> np.ndarray:
    return standing_out(depth_mm.astype(np.float32), INTR.fx, INTR.fx, SIZES) > 0


@pytest.mark.parametrize("sigma_mm", [0.0, 2.0])
def test_a_sphere_in_front_of_a_wall_stands_out(sigma_mm):
    depth, silhouette = sphere_on_wall_mm(INTR, CENTRE, RADIUS, 1100.0)
    found = bumps(noisy(depth, sigma_mm))
    assert (found & silhouette).sum() > 0.8 * silhouette.sum()
    assert (found & ~silhouette).sum() < 0.05 * silhouette.sum()


def test_a_tilted_plane_and_a_dent_stand_out_nowhere():
    v, u = np.mgrid[0 : INTR.height, 0 : INTR.width].astype(np.float32)
    plane = 700.0 + 0.8 * u + 0.3 * v  # steeply tilted: 510 mm from left to right
    z, hit = sphere_depth_mm(INTR, np.array([0.0, 0.0, 900.0]), RADIUS)
    dented = plane.copy()
    dented[hit] += (z[hit] - 900.0 + RADIUS)  # a fruit-sized hollow pressed into the plane
    assert bumps(noisy(plane, 2.0)).sum() == 0
    assert bumps(noisy(dented, 2.0)).sum() == 0


def test_pixels_without_depth_are_neither_fruit_nor_surroundings():
    depth = np.full((INTR.height, INTR.width), 900.0, np.float32)
    depth[200:260, 300:360] = 0.0  # a hole the size of a fruit: no step into it, no rim around it
    depth[:, :40] = 0.0
    assert bumps(depth).sum() == 0
    sphere, silhouette = sphere_on_wall_mm(INTR, CENTRE, RADIUS, 1100.0)
    sphere[silhouette.any(axis=0)[None, :] & ~silhouette & (np.arange(INTR.height)[:, None] < 150)] = 0.0
    found = bumps(sphere.astype(np.float32))  # the wall above the fruit lost: the fruit still stands out
    assert (found & silhouette).sum() > 0.8 * silhouette.sum()


def scene(rgb_fruit=BREAKER_RGB, centre=CENTRE):
    depth, silhouette = sphere_on_wall_mm(INTR, centre, RADIUS, 1100.0)
    rgb = np.zeros((INTR.height, INTR.width, 3), np.uint8)
    rgb[:] = LEAF_RGB
    rgb[silhouette] = rgb_fruit
    return make_frame(color=rgb, depth_mm=noisy(depth, 1.5), intrinsics=INTR), silhouette


def test_a_pale_fruit_no_colour_range_holds_is_offered_as_weak_evidence():
    frame, silhouette = scene()
    found = registry.load("detectors", "color", OPTIONS).detect(frame)
    assert len(found) == 1
    assert found.flags[0] & int(Flag.WEAK_EVIDENCE)
    assert np.abs(found.xyxy[0] - truth_box(silhouette)).max() <= 4
    assert len(registry.load("detectors", "color", {**OPTIONS, "depth_proposals": False}).detect(frame)) == 0
    check = DepthCheck(DepthCheckOptions(enabled=True, size_mm=SIZES, distance_mm=(150, 2500)))
    assert check.confirmed(frame, found).all()


def test_foliage_green_and_a_fruit_cut_by_the_frame_edge_are_not_offered():
    for foliage in (LEAF_RGB, (150, 170, 60)):  # a leaf, and a yellowing one (hue 71)
        leaf, _ = scene(rgb_fruit=foliage)
        assert len(registry.load("detectors", "color", OPTIONS).detect(leaf)) == 0
    x_edge = (0 - INTR.cx) * 800.0 / INTR.fx  # the fruit's centre on the left edge of the frame
    cut, _ = scene(centre=np.array([x_edge, 0.0, 800.0]))
    assert len(registry.load("detectors", "color", OPTIONS).detect(cut)) == 0


def test_a_fruit_its_colour_finds_is_not_offered_again():
    frame, silhouette = scene(rgb_fruit=(200, 40, 30))
    found = registry.load("detectors", "color", OPTIONS).detect(frame)
    assert len(found) == 1 and not found.flags[0] & int(Flag.WEAK_EVIDENCE)


def test_a_board_standing_out_is_offered_and_the_depth_check_refuses_it():
    depth = np.full((INTR.height, INTR.width), 1100.0, np.float32)
    depth[200:260, 290:350] = 800.0  # a flat board 78 mm square, 300 mm in front of the leaves
    rgb = np.zeros((INTR.height, INTR.width, 3), np.uint8)
    rgb[:] = LEAF_RGB
    rgb[200:260, 290:350] = BREAKER_RGB
    frame = make_frame(color=rgb, depth_mm=noisy(depth, 1.5), intrinsics=INTR)
    found = registry.load("detectors", "color", OPTIONS).detect(frame)
    assert len(found) == 1
    check = DepthCheck(DepthCheckOptions(enabled=True, size_mm=SIZES, distance_mm=(150, 2500)))
    assert not check.confirmed(frame, found).any()


def test_the_rest_of_a_fruit_whose_blush_the_colour_found_is_not_offered_again():
    frame, silhouette = scene()
    rgb = frame.color.copy()
    ys, xs = np.nonzero(silhouette)
    blush = silhouette & (np.arange(INTR.width)[None, :] < xs.min() + (xs.max() - xs.min()) // 3)
    rgb[blush] = (200, 40, 30)  # a red blush on the fruit's left third
    frame = make_frame(color=rgb, depth_mm=frame.depth.astype(np.float32), intrinsics=INTR)
    found = registry.load("detectors", "color", {**OPTIONS, "min_area_px": 100}).detect(frame)
    assert len(found) == 1 and not found.flags[0] & int(Flag.WEAK_EVIDENCE)


def two_touching(left_rgb, right_rgb):
    """A fruit of `left_rgb` and one of `right_rgb` side by side, touching, in front of leaves: their regions
    standing out in depth meet."""
    depth = np.full((INTR.height, INTR.width), 1100.0, np.float32)
    rgb = np.zeros((INTR.height, INTR.width, 3), np.uint8)
    rgb[:] = LEAF_RGB
    silhouettes = []
    for dx, colour in ((-RADIUS, left_rgb), (RADIUS, right_rgb)):
        z, hit = sphere_depth_mm(INTR, CENTRE + np.array([dx, 0.0, 0.0]), RADIUS)
        nearer = hit & (z < depth)
        depth[nearer] = z[nearer]
        rgb[nearer] = colour
        silhouettes.append(nearer)
    return make_frame(color=rgb, depth_mm=noisy(depth, 1.5), intrinsics=INTR), silhouettes


def test_a_pale_fruit_touching_one_its_colour_finds_is_still_offered():
    # The two fruit stand out as one region, which holds the red fruit's colour blob: judged as one region,
    # the pale fruit would pass for the red one's shaded side and be lost.
    frame, (red, pale) = two_touching((200, 40, 30), BREAKER_RGB)
    options = {**OPTIONS, "split_touching": True, "split_depth_edges": True}
    found = registry.load("detectors", "color", options).detect(frame)
    assert len(found) == 2
    weak = (found.flags & int(Flag.WEAK_EVIDENCE)) > 0
    assert weak.sum() == 1
    assert np.abs(found.xyxy[~weak][0] - truth_box(red)).max() <= 4
    assert np.abs(found.xyxy[weak][0] - truth_box(pale)).max() <= 6


def test_a_weak_colour_blob_on_a_pale_fruit_gives_way_to_the_fruit_depth_outlines():
    # Reddish brown on a third of the fruit passes only the weak colour tier (a dead leaf, a pale blush):
    # alone it is offered as a third of a fruit; the region standing out in depth around it is the fruit.
    frame, silhouette = scene()
    rgb = frame.color.copy()
    ys, xs = np.nonzero(silhouette)
    rgb[silhouette & (np.arange(INTR.width)[None, :] < xs.min() + (xs.max() - xs.min()) // 3)] = (150, 95, 75)
    frame = make_frame(color=rgb, depth_mm=frame.depth.astype(np.float32), intrinsics=INTR)
    tiers = {**OPTIONS, "min_chroma": 20, "min_chroma_ratio": 0.55, "weak_chroma_ratio": 0.35, "min_area_px": 100}
    blob_only = registry.load("detectors", "color", {**tiers, "depth_proposals": False}).detect(frame)
    assert len(blob_only) == 1 and blob_only.xyxy[0, 2] < truth_box(silhouette)[2] - 20
    found = registry.load("detectors", "color", tiers).detect(frame)
    assert len(found) == 1 and found.flags[0] & int(Flag.WEAK_EVIDENCE)
    assert np.abs(found.xyxy[0] - truth_box(silhouette)).max() <= 4
