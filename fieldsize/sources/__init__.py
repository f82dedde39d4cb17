"""Inputs: RealSense recordings and live cameras, folders of frames from other cameras, and whatever
source plugins are installed (entry-point group `fieldsize.sources`).

`open_source(spec)` opens what the user typed with the first installed source that accepts it (see
`fieldsize.sources.resolve`). Importing this package imports no source module: the names below are
loaded when first used, so neither pyrealsense2 nor OpenCV is imported until an input is.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fieldsize.lazy import lazy_names

if TYPE_CHECKING:
    from fieldsize.sources.base import Source, SourcePlugin
    from fieldsize.sources.folder import FolderSource
    from fieldsize.sources.realsense import LiveSource, RecordingSource, record_live
    from fieldsize.sources.resolve import find_source, open_source, resolve_source

_MODULE_OF = {
    "Source": "fieldsize.sources.base",
    "SourcePlugin": "fieldsize.sources.base",
    "FolderSource": "fieldsize.sources.folder",
    "LiveSource": "fieldsize.sources.realsense",
    "RecordingSource": "fieldsize.sources.realsense",
    "record_live": "fieldsize.sources.realsense",
    "find_source": "fieldsize.sources.resolve",
    "open_source": "fieldsize.sources.resolve",
    "resolve_source": "fieldsize.sources.resolve",
}

__all__ = sorted(_MODULE_OF)
__getattr__, __dir__ = lazy_names(__name__, _MODULE_OF)
