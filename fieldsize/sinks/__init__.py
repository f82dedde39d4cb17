"""Where survey results go: detections.csv, fruits.csv, recording.rrd, manifest.json.

Each sink follows fieldsize.protocols.Sink: `write(result)` as frames arrive, `finish(end)` once at the
survey's end; it writes and never computes, and raises SinkError when it cannot. The readers of what
they wrote sit beside their writers. Names are imported on first use, so that reading a CSV does not
load Rerun.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_HOMES = {
    "CsvSink": "csv_sink",
    "read_detections_csv": "csv_sink",
    "FruitsSink": "fruits_csv",
    "FruitRow": "fruits_csv",
    "read_fruits_csv": "fruits_csv",
    "ManifestWriter": "manifest",
    "RerunSink": "rerun_sink",
    "RecordedFrame": "rrd_read",
    "read_frame": "rrd_read",
    "read_rrd_summary": "rrd_read",
}

__all__ = sorted(_HOMES)


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module 'fieldsize.sinks' has no attribute '{name}'")
    return getattr(import_module(f"fieldsize.sinks.{_HOMES[name]}"), name)
