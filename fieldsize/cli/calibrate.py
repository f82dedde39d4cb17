"""`fieldsize calibrate ...`: camera checks a survey can depend on. One command per check; each prints a
pass / warn / fail table, writes `--report PATH` (JSON) and can log its target and fit to `--rrd PATH`."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.table import Table

from fieldsize.calibrate.stereo import D435_BASELINE_MM
from fieldsize.cli.edge import console, handle_errors
from fieldsize.errors import ConfigError, SourceError

if TYPE_CHECKING:  # the checks import NumPy, OpenCV and Rerun: only a command that runs one loads them
    import numpy as np

    from fieldsize.calibrate.board import BoardSpec
    from fieldsize.calibrate.report import CheckReport
    from fieldsize.types import CameraIntrinsics

app = typer.Typer(help="Calibration checks: depth quality, intrinsics, registration, distance, mount, on-chip.",
                  no_args_is_help=True)

_STYLE = {"pass": "green", "warn": "yellow", "fail": "bold red", "info": ""}


def print_report(report: CheckReport) -> None:
    """The check's table, then its overall status as the last line."""
    table = Table(title=f"{report.check}: {report.input}", show_header=True, header_style="bold")
    for column in ("metric", "value", "unit", "status", "limit", "note"):
        table.add_column(column)
    for m in report.metrics:
        value = f"{m.value:.4g}" if isinstance(m.value, float) else str(m.value)
        style = _STYLE[m.status]
        status = f"[{style}]{m.status}[/]" if style else m.status
        table.add_row(m.name, value, m.unit, status, m.limit, m.note)
    console.print(table)
    style = _STYLE[report.status]
    console.print(f"status: [{style}]{report.status}[/]")


# --- intrinsics, registration, on-chip, tare ---------------------------------------------------------------

_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def _board_options(board: str, squares: str, square_mm: float, marker_mm: float, dictionary: str) -> BoardSpec:
    from fieldsize.calibrate.board import BoardSpec, parse_squares

    return BoardSpec(board, parse_squares(squares), square_mm, marker_mm, dictionary)  # type: ignore[arg-type]


def _read_image(path: Path) -> np.ndarray:
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise SourceError(f"cannot read image {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _colour_images(inputs: list[str]) -> tuple[list[tuple[str, np.ndarray]], CameraIntrinsics | None]:
    """Named RGB images from whatever an installed source opens (recordings, camera folders: these also
    give the stored colour intrinsics), and from image files (board photos, read as they are even where the
    folder source would open one) and folders of images, which no source takes."""
    from fieldsize.sources import find_source, open_source

    images: list[tuple[str, np.ndarray]] = []
    stored: CameraIntrinsics | None = None
    for spec in inputs:
        path = Path(spec).expanduser()
        is_image = path.is_file() and path.suffix.lower() in _IMAGE_SUFFIXES
        if is_image or (path.is_dir() and find_source(spec) is None):
            images.extend(_plain_images(path))
            continue
        with open_source(spec) as source:
            for frame in source.frames():
                images.append((f"{path.name}#{frame.index}", frame.color))
                stored = frame.intrinsics
    return images, stored


def _plain_images(path: Path) -> list[tuple[str, np.ndarray]]:
    """An image file, or a folder's images in name order."""
    if path.is_file():
        return [(path.name, _read_image(path))]
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES)
    if not files:
        raise SourceError(f"no images ({', '.join(_IMAGE_SUFFIXES)}) in {path}")
    return [(p.name, _read_image(p)) for p in files]


def _load_expected(path: Path) -> CameraIntrinsics:
    """The colour intrinsics of a camera.yaml (the folder-input format)."""
    from pydantic import ValidationError

    from fieldsize.errors import format_validation_error
    from fieldsize.sources.folder import CameraConfig
    from fieldsize.yaml_load import load_file

    data = load_file(path, SourceError, "--expected")
    if not isinstance(data, dict) or "color" not in data:
        raise SourceError(f"{path}: not a camera.yaml (no 'color' section with the colour camera's intrinsics)")
    try:
        return CameraConfig.model_validate(data).color.to_intrinsics()
    except ValidationError as exc:
        raise SourceError(f"{path}: not a valid camera.yaml ({format_validation_error('', exc)})") from None


def _finish(
    report: CheckReport, report_path: Path | None, rrd_path: Path | None = None, inputs: list[str] | None = None
) -> None:
    from fieldsize.calibrate.recording import log_check

    print_report(report)
    if report_path is not None:
        report.write(report_path)
    if rrd_path is not None:
        log_check(rrd_path, report, inputs or [])
        console.print(f"recording: {rrd_path}")
    if report.status == "fail":
        raise typer.Exit(2)


_BOARD = typer.Option("charuco", "--board", help="charuco or chessboard")
_SQUARES = typer.Option("7x5", "--squares", help="squares along x and y, e.g. 7x5")
_SQUARE_MM = typer.Option(40.0, "--square-mm", help="square side (mm)")
_MARKER_MM = typer.Option(30.0, "--marker-mm", help="ChArUco marker side (mm)")
_DICTIONARY = typer.Option("DICT_5X5_100", "--dictionary", help="ChArUco ArUco dictionary")
_REPORT = typer.Option(None, "--report", help="write the report as JSON here")
_RRD = typer.Option(None, "--rrd", help="log the target frames and the report to this Rerun recording")
_VIEW_INPUTS = typer.Argument(..., metavar="INPUT", help="images, folders of images, or recordings showing the board")
_EXPECTED = typer.Option(None, "--expected", help="camera.yaml to compare with (default: the recording's stored "
                                                 "intrinsics)")


@app.command("intrinsics")
@handle_errors
def intrinsics_command(
    inputs: list[str] = _VIEW_INPUTS,
    expected: Path | None = _EXPECTED,
    max_views: int = typer.Option(40, "--max-views", min=8, help="use at most this many views, evenly spread"),
    board: str = _BOARD, squares: str = _SQUARES, square_mm: float = _SQUARE_MM, marker_mm: float = _MARKER_MM,
    dictionary: str = _DICTIONARY, report_path: Path | None = _REPORT, rrd_path: Path | None = _RRD,
) -> None:
    """Calibrate the colour camera from board views; compare with the stored intrinsics."""
    import numpy as np

    from fieldsize.calibrate.intrinsics import check_intrinsics, detect_views

    spec = _board_options(board, squares, square_mm, marker_mm, dictionary)
    images, stored = _colour_images(inputs)
    if expected is not None:
        stored = _load_expected(expected)
    views, size = detect_views(images, spec)
    if len(views) > max_views:
        views = [views[i] for i in np.linspace(0, len(views) - 1, max_views).round().astype(int)]
    _finish(check_intrinsics(views, size, stored, ", ".join(inputs), spec), report_path, rrd_path, inputs)


@app.command("registration")
@handle_errors
def registration_command(
    input: str = typer.Argument(..., metavar="INPUT", help="a recording, a camera folder or 'live' showing the board"),
    max_frames: int = typer.Option(30, "--max-frames", min=1, help="use the first N frames that show the board"),
    plate_margin_mm: float = typer.Option(0.0, "--plate-margin-mm", help="plain border of the board's plate (mm)"),
    board: str = _BOARD, squares: str = _SQUARES, square_mm: float = _SQUARE_MM, marker_mm: float = _MARKER_MM,
    dictionary: str = _DICTIONARY, report_path: Path | None = _REPORT, rrd_path: Path | None = _RRD,
) -> None:
    """Colour-to-depth registration error (px, mm) and plane agreement from a board seen in both."""
    from dataclasses import replace

    from fieldsize.calibrate.registration import check_registration
    from fieldsize.sources import open_source

    spec = replace(_board_options(board, squares, square_mm, marker_mm, dictionary), plate_margin_mm=plate_margin_mm)
    with open_source(input) as source:
        report = check_registration(source.frames(), spec, input, max_frames)
    _finish(report, report_path, rrd_path, [input])


_SERIAL = typer.Option(None, "--serial", help="the camera's serial number (default: the only one)")
_APPLY = typer.Option(False, "--apply", help="write the new calibration table to the camera")
_TIMEOUT = typer.Option(20.0, "--timeout-s", min=1.0, help="give the camera this long")


@app.command("on-chip")
@handle_errors
def on_chip_command(
    speed: int = typer.Option(3, "--speed", min=0, max=4, help="0 very fast .. 3 slow, 4 white wall"),
    serial: str | None = _SERIAL, apply: bool = _APPLY, timeout_s: float = _TIMEOUT,
    report_path: Path | None = _REPORT,
) -> None:
    """A live D4xx's on-chip calibration; its health says whether the camera needs recalibrating."""
    from fieldsize.calibrate import autocal

    device = autocal.open_device(serial)
    _finish(autocal.run_on_chip(device, speed, int(timeout_s * 1000), apply), report_path)


@app.command("tare")
@handle_errors
def tare_command(
    ground_truth_mm: float = typer.Option(..., "--ground-truth-mm", help="measured distance to the flat target"),
    accuracy: int = typer.Option(2, "--accuracy", min=0, max=3, help="0 very high .. 3 low"),
    serial: str | None = _SERIAL, apply: bool = _APPLY, timeout_s: float = _TIMEOUT,
    report_path: Path | None = _REPORT,
) -> None:
    """A live D4xx's tare calibration against a flat target at a known distance."""
    from fieldsize.calibrate import autocal

    device = autocal.open_device(serial)
    _finish(autocal.run_tare(device, ground_truth_mm, accuracy, int(timeout_s * 1000), apply), report_path)


# --- depth-quality, distance, mount ---------------------------------------------------------------------

_MAX_FRAMES = typer.Option(30, "--max-frames", min=1, help="use at most this many frames per input")
_SAVE = typer.Option(None, "--save", help="merge the result into this calibration file (YAML, or .json)")


def _camera(info: dict) -> dict:
    return {"name": info.get("device"), "serial": info.get("serial")}


@app.command("depth-quality")
@handle_errors
def depth_quality_command(
    input_spec: str = typer.Argument(..., metavar="INPUT", help="recording, folder or 'live'"),
    distance_mm: float | None = typer.Option(
        None, "--distance-mm", help="true distance to the target (mm, 100-20000); the input holds that one distance"),
    roi: str = typer.Option("0.3,0.3,0.7,0.7", "--roi", help="x0,y0,x1,y1 as fractions of the image"),
    baseline_mm: float = typer.Option(D435_BASELINE_MM, "--baseline-mm", help="stereo baseline"),
    max_frames: int = _MAX_FRAMES, report_path: Path | None = _REPORT, rrd_path: Path | None = _RRD,
) -> None:
    """Fill rate, plane RMS, sub-pixel RMS, Z accuracy and tilt on a flat target (Intel's Depth Quality Tool)."""
    from fieldsize.calibrate.depth_quality import check_depth_quality
    from fieldsize.calibrate.plane import check_known_distance, parse_roi
    from fieldsize.sources import open_source

    region = parse_roi(roi)
    if distance_mm is not None:
        check_known_distance(distance_mm)
    if not 1.0 <= baseline_mm <= 1000.0:
        raise ConfigError(f"--baseline-mm: the stereo baseline must be 1-1000 mm, got {baseline_mm:g}")
    with open_source(input_spec) as source:
        report = check_depth_quality(source, distance_mm, input_spec, region, baseline_mm, max_frames)
    _finish(report, report_path, rrd_path, [input_spec])


_DISTANCE_INPUTS = typer.Argument(..., metavar="INPUT[:MM]...",
                                  help="flat-target recordings, each with its distance or a .scene.json beside it")


@app.command("distance")
@handle_errors
def distance_command(
    inputs: list[str] = _DISTANCE_INPUTS,
    roi: str = typer.Option("0.3,0.3,0.7,0.7", "--roi", help="x0,y0,x1,y1 as fractions of the image"),
    max_frames: int = typer.Option(100, "--max-frames", min=1, help="use at most this many frames per input"),
    save: Path | None = _SAVE, report_path: Path | None = _REPORT, rrd_path: Path | None = _RRD,
) -> None:
    """Slope, bias, R2 and bias-corrected RMSE over known distances; --save stores the depth correction."""
    from fieldsize.calibrate import distance
    from fieldsize.calibrate.calibration_file import update_calibration
    from fieldsize.calibrate.plane import parse_roi
    from fieldsize.sources import open_source

    region = parse_roi(roi)
    samples, camera = [], {}
    for spec in inputs:
        path, known = distance.parse_input(spec)
        with open_source(path) as source:
            camera = _camera(source.info)
            planes = None if known is not None else distance.scene_planes(path)
            samples += distance.measure_samples(source, path, known, planes, region, max_frames)
    report = distance.check_distance(samples, ", ".join(inputs))
    if save is not None:
        update_calibration(save, "distance", report.status, camera,
                           depth_correction=report.details["depth_correction"])
    _finish(report, report_path, rrd_path, [distance.parse_input(spec)[0] for spec in inputs])


@app.command("mount")
@handle_errors
def mount_command(
    input_spec: str = typer.Argument(..., metavar="INPUT", help="recording, folder or 'live' seeing the ground"),
    roi: str = typer.Option("0,0.5,1,1", "--roi", help="x0,y0,x1,y1 where the ground is (fractions)"),
    max_frames: int = typer.Option(10, "--max-frames", min=1, help="use at most this many frames"),
    save: Path | None = _SAVE, report_path: Path | None = _REPORT, rrd_path: Path | None = _RRD,
) -> None:
    """Camera height, pitch and roll from the ground plane; --save stores the camera-to-world transform.

    When the --save file already holds a depth correction (from `distance`), depth is corrected first."""
    from fieldsize.calibrate.mount import check_mount
    from fieldsize.calibrate.calibration_file import load_calibration, update_calibration
    from fieldsize.calibrate.plane import parse_roi
    from fieldsize.sources import open_source

    region = parse_roi(roi)
    correction = load_calibration(save).depth_correction if save is not None and save.exists() else None
    with open_source(input_spec) as source:
        camera = _camera(source.info)
        report, mount = check_mount(source, input_spec, region, max_frames, correction=correction)
    if save is not None and mount is not None:
        update_calibration(save, "mount", report.status, camera, mount=mount.model_dump())
    _finish(report, report_path, rrd_path, [input_spec])
