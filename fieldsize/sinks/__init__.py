"""Where survey results go: detections.csv, fruits.csv, recording.rrd, manifest.json.

Each sink follows fieldsize.protocols.Sink: `write(result)` as frames arrive, `finish(end)` once at the
survey's end; it writes and never computes, and raises SinkError when it cannot. The readers of what
they wrote sit beside their writers. Names are imported on first use, so that reading a CSV does not
load Rerun.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fieldsize.lazy import lazy_names

if TYPE_CHECKING:
    from fieldsize.sinks.csv_sink import CsvSink, read_detections_csv
    from fieldsize.sinks.fruits_csv import FruitRow, FruitsSink, read_fruits_csv
    from fieldsize.sinks.manifest import ManifestWriter
    from fieldsize.sinks.rerun_sink import RerunSink
    from fieldsize.sinks.rrd_read import RecordedFrame, read_frame, read_rrd_summary

_HOMES = {
    "CsvSink": "fieldsize.sinks.csv_sink",
    "read_detections_csv": "fieldsize.sinks.csv_sink",
    "FruitsSink": "fieldsize.sinks.fruits_csv",
    "FruitRow": "fieldsize.sinks.fruits_csv",
    "read_fruits_csv": "fieldsize.sinks.fruits_csv",
    "ManifestWriter": "fieldsize.sinks.manifest",
    "RerunSink": "fieldsize.sinks.rerun_sink",
    "RecordedFrame": "fieldsize.sinks.rrd_read",
    "read_frame": "fieldsize.sinks.rrd_read",
    "read_rrd_summary": "fieldsize.sinks.rrd_read",
}

__all__ = sorted(_HOMES)
__getattr__, __dir__ = lazy_names(__name__, _HOMES)
