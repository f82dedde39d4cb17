"""Where survey results go: detections.csv, fruits.csv, recording.rrd, manifest.json. Each sink is a context manager
with `write(result: FrameResult)`, writes as frames arrive, and raises SinkError when it cannot."""

from fieldsize.sinks.csv_sink import CsvSink, read_detections_csv
from fieldsize.sinks.fruits_csv import FruitsSink
from fieldsize.sinks.manifest import ManifestWriter
from fieldsize.sinks.rerun_sink import RerunSink
from fieldsize.sinks.rrd_read import RecordedFrame, read_frame, read_rrd_summary

__all__ = [
    "CsvSink",
    "FruitsSink",
    "ManifestWriter",
    "RecordedFrame",
    "RerunSink",
    "read_detections_csv",
    "read_frame",
    "read_rrd_summary",
]
