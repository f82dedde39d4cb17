"""Inputs: RealSense recordings and live cameras, and folders of frames from other cameras.

`open_source(spec)` picks the source from what the user typed: "live", a folder, or a recording file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fieldsize.errors import SourceError
from fieldsize.sources.base import Source
from fieldsize.sources.folder import FolderSource
from fieldsize.sources.realsense import RECORDING_SUFFIXES, LiveSource, RecordingSource, record_live

ACCEPTED_INPUTS = "a RealSense recording (.db3 or .bag), a folder of frames with camera.yaml, or 'live'"

__all__ = [
    "ACCEPTED_INPUTS",
    "FolderSource",
    "LiveSource",
    "RecordingSource",
    "Source",
    "open_source",
    "record_live",
]


def open_source(spec: str, **options: Any) -> Source:
    """The source for `spec`; `options` go to its constructor (e.g. serial=..., fps=... for 'live')."""
    if spec == "live":
        return LiveSource(**options)
    path = Path(spec).expanduser()
    if not path.exists():
        raise SourceError(f"input not found: {spec} (expected {ACCEPTED_INPUTS})")
    if path.is_dir():
        return FolderSource(path, **options)
    if path.suffix.lower() in RECORDING_SUFFIXES:
        return RecordingSource(path, **options)
    raise SourceError(f"unsupported input '{path.suffix or path.name}': {spec} (expected {ACCEPTED_INPUTS})")
