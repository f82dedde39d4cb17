"""Compact recordings (issue 13): depth as 16-bit PNG, colour and depth at the profile's rates, boxes and
sizes on every frame; `review --summary` reads compact and old-style recordings alike."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest
import rerun as rr
from pydantic import ValidationError

from fieldsize.bench.memory import _synthetic_results
from fieldsize.profile import RecordingOptions
from fieldsize.sinks import RerunSink, read_rrd_summary
from fieldsize.sinks import rerun_sink as rs

FRAMES = 40


def _results(n: int = FRAMES):
    base = _synthetic_results(width=160, height=120)  # small: the layout does not depend on the size
    for i in range(n):
        r = base[i % len(base)]
        yield dataclasses.replace(r, frame=dataclasses.replace(r.frame, index=i, timestamp_s=i / 30.0))


def _write(path: Path, n: int = FRAMES, **options) -> Path:
    with RerunSink(path, **options) as sink:
        for result in _results(n):
            sink.write(result)
    return path


def _frames_with(path: Path, entity: str, component: str) -> dict[int, object]:
    """frame index -> the first value of `entity`'s `component` on that frame (frames that logged it)."""
    store = rr.chunk.RrdReader(path).stream().collect()
    rows = store.reader(index="frame", contents=[f"/{entity}"]).to_arrow_table().to_pylist()
    name = f"/{entity}:{component}"
    return {int(row["frame"]): row[name][0] for row in rows if row.get(name) is not None}


def test_sink_defaults_are_the_profile_defaults() -> None:
    options = RecordingOptions()
    assert (options.color_every, options.depth_every, options.depth_format, options.flush_every) == (
        rs.COLOR_EVERY, rs.DEPTH_EVERY, rs.DEPTH_FORMAT, rs.FLUSH_EVERY)


@pytest.mark.parametrize("field, value", [("depth_every", 0), ("color_every", 0), ("flush_every", 0),
                                          ("depth_format", "jpeg")])
def test_recording_options_refuse_impossible_values(field: str, value: object) -> None:
    with pytest.raises(ValidationError, match=field):
        RecordingOptions(**{field: value})


def test_default_recording_depth_is_lossless_png_at_its_rate(tmp_path: Path) -> None:
    path = _write(tmp_path / "r.rrd")
    blobs = _frames_with(path, rs.DEPTH, "EncodedDepthImage:blob")
    assert sorted(blobs) == list(range(0, FRAMES, rs.DEPTH_EVERY))
    media = _frames_with(path, rs.DEPTH, "EncodedDepthImage:media_type")
    assert set(media.values()) == {"image/png"}
    meter = _frames_with(path, rs.DEPTH, "EncodedDepthImage:meter")
    assert list(meter.values()) == pytest.approx([1000.0] * len(blobs))
    originals = {r.frame.index: r.frame.depth for r in _results()}
    for index, blob in blobs.items():
        decoded = cv2.imdecode(np.asarray(blob, np.uint8), cv2.IMREAD_UNCHANGED)
        assert decoded.dtype == np.uint16
        np.testing.assert_array_equal(decoded, originals[index])


def test_colour_rate_leaves_boxes_and_sizes_on_every_frame(tmp_path: Path) -> None:
    path = _write(tmp_path / "r.rrd", color_every=4, depth_every=10)
    assert sorted(_frames_with(path, rs.COLOR, "EncodedImage:blob")) == list(range(0, FRAMES, 4))
    assert sorted(_frames_with(path, rs.COLOR, "EncodedImage:media_type")) == list(range(FRAMES))  # held between
    assert sorted(_frames_with(path, rs.DEPTH, "EncodedDepthImage:media_type")) == list(range(0, FRAMES, 10))
    assert sorted(_frames_with(path, rs.DETECTIONS, "Boxes2D:half_sizes")) == list(range(FRAMES))
    assert sorted(_frames_with(path, rs.HEIGHT_SERIES, "Scalars:scalars")) == list(range(FRAMES))
    assert sorted(_frames_with(path, rs.COUNT_SERIES, "Scalars:scalars")) == list(range(FRAMES))


def test_raw_depth_format_keeps_the_old_layout(tmp_path: Path) -> None:
    path = _write(tmp_path / "r.rrd", depth_format="raw", depth_every=1)
    assert sorted(_frames_with(path, rs.DEPTH, "DepthImage:format")) == list(range(FRAMES))
    assert _frames_with(path, rs.DEPTH, "EncodedDepthImage:blob") == {}


def test_compact_recording_is_a_fraction_of_the_old_one(tmp_path: Path) -> None:
    old = _write(tmp_path / "old.rrd", depth_format="raw", depth_every=1, flush_every=1).stat().st_size
    png_every_frame = _write(tmp_path / "png.rrd", depth_every=1).stat().st_size
    compact = _write(tmp_path / "compact.rrd").stat().st_size
    assert png_every_frame < old / 2
    assert compact < old / 5


def test_summary_reads_compact_recordings_frame_for_frame(tmp_path: Path) -> None:
    """The summary counts frames by their colour row: every frame has one, image or not, so it sees every
    frame and every frame's boxes, whatever the rates."""
    path = _write(tmp_path / "r.rrd", color_every=3)
    s = read_rrd_summary(path)
    assert (s["frames"], s["detections"], s["finalized"]) == (FRAMES, 3 * FRAMES, True)


def test_from_options_takes_the_profile_section(tmp_path: Path) -> None:
    options = RecordingOptions(jpeg_quality=60, color_every=3, depth_every=7, depth_format="raw", flush_every=5)
    with RerunSink.from_options(tmp_path / "r.rrd", options) as sink:
        got = (sink.jpeg_quality, sink.color_every, sink.depth_every, sink.depth_format, sink.flush_every)
    assert got == (60, 3, 7, "raw", 5)


def test_frames_reach_the_file_at_each_flush_and_at_close(tmp_path: Path) -> None:
    path = tmp_path / "r.rrd"
    sink = RerunSink(path, flush_every=10)
    for result in _results(25):
        sink.write(result)
    assert (sink.frames_written, sink.frames_flushed) == (25, 20)
    assert read_rrd_summary(path)["frames"] == 20  # still open: what the last flush wrote
    sink.close()
    s = read_rrd_summary(path)
    assert (s["frames"], s["finalized"]) == (25, True)


@pytest.mark.slow
@pytest.mark.parametrize("style", ["compact", "old"])
def test_review_summary_agrees_on_compact_and_old_recordings(
    style: str, lab_recording: Path, tmp_path: Path
) -> None:
    from fieldsize.review import open_run, summarize
    from fieldsize.survey import survey

    # "old": as recordings were written before issue 13
    old = ["recording.depth_format=raw", "recording.depth_every=1", "recording.color_every=1", "recording.flush_every=1"]
    survey(str(lab_recording), "tomato-d435", tmp_path / "run", overrides=old if style == "old" else ())
    summary = summarize(open_run(tmp_path / "run"))
    lines = {line.name: line for line in summary.lines}
    assert summary.disagreements == [] and summary.finalized
    assert lines["frames"].recording == 6
    depth_component = "DepthImage:format" if style == "old" else "EncodedDepthImage:media_type"
    assert sorted(_frames_with(tmp_path / "run" / "recording.rrd", rs.DEPTH, depth_component)) == (
        list(range(6)) if style == "old" else [0])
