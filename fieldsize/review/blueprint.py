"""The viewer layout for reviewing a survey: colour with boxes (labels carry track id and size) and depth
side by side, the 3D view of the camera and fruit, and the size and count plots."""

from __future__ import annotations

from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

from fieldsize.errors import SinkError
from fieldsize.sinks.rerun_sink import (
    CAMERA,
    COLOR,
    COUNT_SERIES,
    DEPTH,
    DETECTIONS,
    HEIGHT_SERIES,
    WIDTH_SERIES,
)

IMAGE = CAMERA + "/image"


def review_blueprint() -> rrb.Blueprint:
    colour = rrb.Spatial2DView(name="colour, boxes, track ids", origin=IMAGE, contents=[f"/{COLOR}", f"/{DETECTIONS}"])
    depth = rrb.Spatial2DView(name="depth", origin=IMAGE, contents=[f"/{DEPTH}"])
    world = rrb.Spatial3DView(name="3D: camera and fruit", origin="/world")
    row = rrb.Spatial3DView(name="row map: one point per fruit", origin="/row")
    sizes = rrb.TimeSeriesView(
        name="mean size per frame (mm)", origin="/sizes", contents=[f"/{HEIGHT_SERIES}", f"/{WIDTH_SERIES}"]
    )
    counts = rrb.TimeSeriesView(name="detections per frame", origin="/stats", contents=[f"/{COUNT_SERIES}"])
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(colour, depth, column_shares=[3, 2]),
            rrb.Horizontal(world, row, rrb.Vertical(sizes, counts), column_shares=[2, 2, 2]),
            row_shares=[3, 2],
        ),
        rrb.TimePanel(expanded=True),
        collapse_panels=False,
    )


def application_id(recording: Path) -> str:
    """The recording's application id, which a blueprint must carry to apply to it ("fieldsize" if unknown)."""
    try:
        recordings = rr.chunk.RrdReader(recording).recordings()
    except (RuntimeError, ValueError, OSError):
        return "fieldsize"
    return recordings[0].application_id if recordings else "fieldsize"


def save_review_blueprint(path: Path, application_id: str) -> Path:
    """Write the layout as an .rbl the viewer applies to recordings with `application_id`."""
    try:
        review_blueprint().save(application_id, path)
    except (RuntimeError, OSError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise SinkError(f"cannot write {path}: {reason}") from None
    return path
