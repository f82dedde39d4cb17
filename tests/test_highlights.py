"""Clipped highlights inside a fruit join its mask; clipped background beside it does not."""

from __future__ import annotations

import cv2
import numpy as np

from fieldsize_builtin.detectors._highlights import clipped, fill_clipped_highlights

RED, WHITE, LEAF = (200, 30, 20), (255, 255, 255), (40, 110, 40)


def scene() -> np.ndarray:
    rgb = np.zeros((200, 300, 3), np.uint8)
    rgb[:] = LEAF
    cv2.circle(rgb, (80, 100), 40, RED, -1)
    cv2.circle(rgb, (95, 85), 25, WHITE, -1)  # a flash's blow-out reaching the fruit's rim: an open ring is left
    cv2.rectangle(rgb, (200, 0), (300, 60), WHITE, -1)  # white sky in a corner
    cv2.circle(rgb, (200, 150), 30, RED, -1)
    cv2.rectangle(rgb, (225, 120), (280, 180), WHITE, -1)  # a white plate behind the second fruit, mostly on leaves
    return rgb


def fruit_colour(rgb: np.ndarray) -> np.ndarray:
    return np.where((rgb == RED).all(axis=-1), 255, 0).astype(np.uint8)


def test_the_highlight_at_a_fruit_rim_is_filled_and_the_fruit_is_whole_again():
    rgb = scene()
    mask = fill_clipped_highlights(fruit_colour(rgb), rgb)
    disc = np.zeros(mask.shape, np.uint8)
    cv2.circle(disc, (80, 100), 40, 255, -1)
    inside = disc > 0
    assert (mask[inside] > 0).mean() > 0.99
    before = fruit_colour(rgb)
    assert (before[inside] > 0).mean() < 0.8  # without the fill, a crescent


def test_clipped_background_is_not_fruit():
    rgb = scene()
    mask = fill_clipped_highlights(fruit_colour(rgb), rgb)
    assert not mask[0:60, 200:300].any()  # the sky
    assert not mask[125:175, 235:280].any()  # the plate: most of its border is leaf


def test_nothing_clipped_or_no_fruit_colour_leaves_the_mask_as_it_was():
    rgb = scene()
    rgb[(rgb == WHITE).all(axis=-1)] = (120, 120, 120)
    mask = fruit_colour(rgb)
    assert np.array_equal(fill_clipped_highlights(mask, rgb), mask)
    empty = np.zeros(mask.shape, np.uint8)
    assert not fill_clipped_highlights(empty, scene()).any()


def test_a_channel_at_the_sensor_limit_is_clipped():
    rgb = np.array([[[255, 0, 0], [249, 249, 249], [250, 10, 10]]], np.uint8)
    assert clipped(rgb).tolist() == [[255, 0, 255]]


def test_the_colour_detector_finds_the_whole_fruit_through_its_highlight_only_when_asked():
    from conftest import make_frame, make_intrinsics
    from fieldsize import registry

    rgb = scene()
    frame = make_frame(color=rgb, intrinsics=make_intrinsics(300, 200))
    options = {"ranges": [{"hue_deg": [330, 60], "saturation": [0.4, 1.0], "value": [0.15, 1.0]}],
               "min_area_px": 800}
    plain = registry.load("detectors", "color", options).detect(frame)
    filled = registry.load("detectors", "color", {**options, "fill_clipped": True}).detect(frame)

    def first_fruit(detections):
        return next(i for i, box in enumerate(detections.xyxy) if box[0] < 150)

    whole = filled.mask[first_fruit(filled)].sum()
    assert whole > 0.97 * np.pi * 40**2
    assert plain.mask[first_fruit(plain)].sum() < 0.8 * whole
    assert len(filled) == len(plain)  # the sky and the plate add nothing
