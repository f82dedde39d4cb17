"""Flat memory with Rerun on (issue 12). rerun-sdk 0.41's file writer keeps one index row per chunk it has
written until the recording closes; the sink bounds that by cutting chunks only every `flush_every` frames.
These tests count the chunks (the cause) rather than time or RSS (`fieldsize bench memory` measures RSS)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import rerun as rr

from fieldsize.sinks import RerunSink
from fieldsize.sinks import rerun_sink as rs
from test_rerun_compact import _write

PER_FRAME_ENTITIES = (rs.COLOR, rs.DEPTH, rs.DETECTIONS, rs.FRUIT, rs.HEIGHT_SERIES, rs.WIDTH_SERIES, rs.COUNT_SERIES)
# Chunks one flush may cut: one per entity, and a second for colour's rows that hold the media type alone.
CHUNKS_PER_FLUSH = len(PER_FRAME_ENTITIES) + 1


def _temporal_chunks(path: Path) -> int:
    return sum(1 for chunk in rr.chunk.RrdReader(path).stream() if not chunk.is_static)


def test_chunks_are_cut_once_per_flush_not_once_per_frame(tmp_path: Path) -> None:
    frames = 90
    compact = _temporal_chunks(_write(tmp_path / "compact.rrd", frames))
    per_frame = _temporal_chunks(_write(tmp_path / "per_frame.rrd", frames, flush_every=1))
    assert compact <= CHUNKS_PER_FLUSH * math.ceil(frames / rs.FLUSH_EVERY)
    assert per_frame >= (len(PER_FRAME_ENTITIES) - 1) * frames  # what made memory grow by ~26 KB a frame


def test_chunk_count_grows_with_flushes_only(tmp_path: Path) -> None:
    short = _temporal_chunks(_write(tmp_path / "short.rrd", 60, flush_every=60))
    long = _temporal_chunks(_write(tmp_path / "long.rrd", 120, flush_every=60))
    assert long <= 2 * short


def test_batcher_cuts_no_chunk_between_flushes(tmp_path: Path) -> None:
    """Rerun's own thresholds (a 200 ms tick, 1 MiB) would cut chunks behind the sink's back."""
    path = tmp_path / "r.rrd"
    sink = RerunSink(path, flush_every=1000, depth_every=1, depth_format="raw")
    for result in _results_for(40):
        sink.write(result)
    sink.close()
    assert _temporal_chunks(path) <= CHUNKS_PER_FLUSH


def _results_for(n: int):
    from test_rerun_compact import _results

    return _results(n)


@pytest.mark.parametrize("flush_every", [0, -1])
def test_flush_every_must_be_positive(tmp_path: Path, flush_every: int) -> None:
    with pytest.raises(ValueError, match="flush_every"):
        RerunSink(tmp_path / "r.rrd", flush_every=flush_every)
