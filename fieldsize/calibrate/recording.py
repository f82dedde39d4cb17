"""A check's Rerun recording: the frames it looked at (colour, depth, camera), the target and the fit,
and its report.

Frames go through the survey's own RerunSink, so a check's recording opens in the same viewer layout
as a survey's. Plane checks (their report names an `roi`) add the ROI and its points coloured by their
distance from the plane fitted to them; board checks add the board corners found in each image. The
report is a static Markdown table at `calibration/report` and JSON at `calibration/report.json`.
"""

from __future__ import annotations

import json
from pathlib import Path

from fieldsize.calibrate.board import BoardDetector, BoardError, BoardSpec
from fieldsize.calibrate.plane import fit_robust, roi_points, roi_slices
from fieldsize.calibrate.report import CheckReport
from fieldsize.errors import SourceError
from fieldsize.sinks import RerunSink
from fieldsize.sources import find_source, open_source
from fieldsize.types import DepthSamples, Detections, Frame, FrameResult, Measurements

MAX_FRAMES_PER_INPUT = 30


def report_markdown(report: CheckReport) -> str:
    lines = [f"# {report.check}: {report.status}", "", f"input: {report.input}", "",
             "| metric | value | unit | status | limit |", "|---|---:|---|---|---|"]
    for m in report.metrics:
        value = f"{m.value:.4g}" if isinstance(m.value, float) else str(m.value)
        lines.append(f"| {m.name} | {value} | {m.unit} | {m.status} | {m.limit} |")
    return "\n".join(lines) + "\n"


def _replayable_inputs(inputs: list[str]) -> list[str]:
    """Inputs whose source can play them again (a recording, a folder; not a live camera). Loose images
    (board photos; the folder source would open one only with a camera.yaml beside it) are left out too."""
    out = []
    for spec in inputs:
        if Path(spec).expanduser().is_file() and Path(spec).suffix.lower() in (".png", ".jpg", ".jpeg"):
            continue
        source = find_source(spec)
        if source is not None and source.replayable:
            out.append(spec)
    return out


def log_check(path: Path, report: CheckReport, inputs: list[str], max_frames: int = MAX_FRAMES_PER_INPUT) -> None:
    """Write `path`: the first frames of each replayable input, then the report."""
    board = _board_detector(report)
    with RerunSink(path, application_id="fieldsize-calibrate") as sink:
        for spec in _replayable_inputs(inputs):
            try:
                with open_source(spec) as source:
                    for n, frame in enumerate(source):
                        if n >= max_frames:
                            break
                        sink.write(FrameResult(frame, Detections.empty(), DepthSamples.empty(), Measurements.empty()))
                        _log_target(sink, frame, report, board)
            except SourceError:
                continue  # the check itself already reported what was wrong with this input
        sink.log_static_text("calibration/report", report_markdown(report), media_type="text/markdown")
        sink.log_static_text("calibration/report.json", json.dumps(report.to_dict(), indent=2),
                             media_type="text/plain")


def _board_detector(report: CheckReport) -> BoardDetector | None:
    spec = report.details.get("board_spec")
    if not isinstance(spec, dict):
        return None
    try:
        return BoardDetector(BoardSpec.from_dict(spec))
    except (BoardError, KeyError, TypeError, ValueError):
        return None


def _log_target(sink: RerunSink, frame: Frame, report: CheckReport, board: BoardDetector | None) -> None:
    roi = report.details.get("roi")
    if roi is not None and len(roi) == 4:
        points, _, _ = roi_points(frame, tuple(roi))
        residual = None
        if len(points) >= 3:
            plane, _ = fit_robust(points)
            residual = plane.residuals(points)
        rows, cols = roi_slices(tuple(roi), frame.shape)
        sink.log_target(points_mm=points[::4], residual_mm=None if residual is None else residual[::4],
                        roi_xyxy=(cols.start, rows.start, cols.stop, rows.stop))
    if board is not None:
        view = board.detect(frame.color)
        if view is not None:
            sink.log_target(image_points_px=view.image_px)
