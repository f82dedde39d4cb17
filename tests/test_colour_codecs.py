"""The colour codec comparison of `bench recording`: what is encoded and counted, never how fast."""

from __future__ import annotations

import numpy as np
import pytest

from fieldsize.bench.colour_codecs import compare, h264_available, h264_cost, jpeg_cost, markdown_rows


def moving_frames(n: int = 12, h: int = 120, w: int = 160) -> list[np.ndarray]:
    """A red disc sliding over a smooth gradient: what a video codec compresses well."""
    yy, xx = np.mgrid[0:h, 0:w]
    frames = []
    for k in range(n):
        rgb = np.stack([xx * 255 // w, yy * 255 // h, np.full_like(xx, 90)], axis=-1).astype(np.uint8)
        rgb[(xx - 30 - 5 * k) ** 2 + (yy - 60) ** 2 < 400] = (200, 30, 20)
        frames.append(rgb)
    return frames


def test_jpeg_every_second_frame_encodes_half_and_stands_for_all():
    frames = moving_frames()
    every, second = jpeg_cost(frames, 85), jpeg_cost(frames, 85, every=2)
    assert (every.frames, every.of_frames, second.frames, second.of_frames) == (12, 12, 6, 12)
    assert 0 < second.size_bytes < every.size_bytes
    assert second.bytes_per_recorded_frame == pytest.approx(second.size_bytes / 12)


def test_h264_is_measured_where_pyav_is_installed_and_said_where_not():
    frames = moving_frames()
    costs, note = compare(frames, 85, 30.0, 2)
    if not h264_available():
        assert len(costs) == 2 and "PyAV" in note
        return
    assert note is None and [c.name.split()[0] for c in costs] == ["JPEG", "JPEG", "H.264", "H.264"]
    stream = h264_cost(frames, 30.0)
    assert stream.frames == 12 and stream.size_bytes < jpeg_cost(frames, 85).size_bytes


def test_the_rows_are_relative_to_jpeg_every_frame():
    rows = markdown_rows([jpeg_cost(moving_frames(), 85), jpeg_cost(moving_frames(), 85, every=2)], 30.0)
    assert rows[2].endswith("| 1.00 |") and len(rows) == 4
