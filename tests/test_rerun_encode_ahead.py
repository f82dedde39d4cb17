"""The recording's images encoded ahead (`RerunSink.prepare`, on a helper thread) are the very images it
encodes itself; a frame written without being prepared, or after another was prepared, is still whole."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from fieldsize.bench.memory import _synthetic_results
from fieldsize.errors import SinkError
from fieldsize.sinks import RerunSink
from fieldsize.sinks import rerun_sink as rs

FRAMES = 20


def _results(n: int = FRAMES):
    base = _synthetic_results(width=160, height=120)
    for i in range(n):
        r = base[i % len(base)]
        yield dataclasses.replace(r, frame=dataclasses.replace(r.frame, index=i, timestamp_s=i / 30.0))


def _images(path: Path) -> dict[tuple[str, int], bytes]:
    store = rr.chunk.RrdReader(path).stream().collect()
    images = {}
    for entity, component in ((rs.COLOR, "EncodedImage:blob"), (rs.DEPTH, "EncodedDepthImage:blob")):
        rows = store.reader(index="frame", contents=[f"/{entity}"]).to_arrow_table().to_pylist()
        for row in rows:
            value = row.get(f"/{entity}:{component}")
            if value is not None:
                images[entity, int(row["frame"])] = np.asarray(value[0], np.uint8).tobytes()
    return images


def test_images_encoded_ahead_are_those_encoded_in_write(tmp_path: Path) -> None:
    with RerunSink(tmp_path / "plain.rrd", depth_every=3) as sink:
        for result in _results():
            sink.write(result)
    with RerunSink(tmp_path / "ahead.rrd", depth_every=3) as sink:
        for k, result in enumerate(_results()):
            if k % 5 != 4:  # now and then a frame comes unprepared
                sink.prepare(result.frame)
            sink.write(result)
    plain, ahead = _images(tmp_path / "plain.rrd"), _images(tmp_path / "ahead.rrd")
    assert len(plain) == len(range(0, FRAMES, rs.COLOR_EVERY)) + len(range(0, FRAMES, 3))
    assert ahead == plain


def test_a_frame_prepared_but_never_written_leaves_the_next_one_whole(tmp_path: Path) -> None:
    results = list(_results(4))
    with RerunSink(tmp_path / "r.rrd", color_every=1, depth_every=1) as sink:
        sink.write(results[0])
        sink.prepare(results[1].frame)  # the survey was interrupted while measuring it...
        sink.prepare(results[2].frame)  # ...or, after an error in another sink, it moved on
        sink.write(results[2])
        sink.write(results[3])
    with RerunSink(tmp_path / "plain.rrd", color_every=1, depth_every=1) as sink:
        for result in (results[0], results[2], results[3]):
            sink.write(result)
    assert _images(tmp_path / "r.rrd") == _images(tmp_path / "plain.rrd")


def test_an_encoding_error_ahead_is_raised_by_the_write_of_that_frame(tmp_path: Path, monkeypatch) -> None:
    result = next(_results(1))
    sink = RerunSink(tmp_path / "r.rrd")
    monkeypatch.setattr(rs.cv2, "imencode", lambda *args, **kwargs: (False, None))
    sink.prepare(result.frame)
    with pytest.raises(SinkError, match="JPEG encoding"):
        sink.write(result)
    monkeypatch.undo()
    sink.close()


def test_frames_prepared_several_ahead_are_written_with_their_own_images(tmp_path: Path) -> None:
    # With several measuring workers the frames arrive (and are prepared) a few ahead of being written.
    with RerunSink(tmp_path / "plain.rrd", depth_every=3) as sink:
        for result in _results():
            sink.write(result)
    results = list(_results())
    with RerunSink(tmp_path / "ahead.rrd", depth_every=3) as sink:
        encoded = []
        jpeg = sink._jpeg
        sink._jpeg = lambda color: encoded.append(1) or jpeg(color)  # type: ignore[method-assign]
        for k in range(3):
            sink.prepare(results[k].frame)
        for k, result in enumerate(results):
            if k + 3 < len(results):
                sink.prepare(results[k + 3].frame)
            sink.write(result)
        assert len(encoded) == len(range(0, FRAMES, rs.COLOR_EVERY))  # each once, ahead: none again in write
    assert _images(tmp_path / "ahead.rrd") == _images(tmp_path / "plain.rrd")
