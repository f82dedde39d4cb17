"""ONNX detector speed on the CPU: each model at its own input size (320, 416, 640 ...), on a 640x480 and
a 1920x1080 frame, run whole and in tiles.

Each model is built by the first ONNX detector plugin that accepts its output layout (YOLOX, Ultralytics
YOLO, Ultralytics YOLO-seg), so any exported model can be timed without a profile. The frames are real
photos (the first photos of a folder, letterboxed side by side) or, without a folder, a fixed random
texture; the time of detect() does not depend much on what the photo shows, the number of tiles does.
Times are medians over repeats after one warm-up call, measured in one run: compare the ratios.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fieldsize import registry
from fieldsize.bench.report_header import report_header
from fieldsize.errors import FieldsizeError
from fieldsize.types import CameraIntrinsics, Frame

ONNX_PLUGINS = ("onnx-yolox", "onnx-yolo", "onnx-yolo-seg")
FRAME_SIZES = ((640, 480), (1920, 1080))
TILINGS = ("off", "auto")


@dataclass(frozen=True)
class OnnxTiming:
    model: str
    plugin: str
    input_hw: tuple[int, int] | None
    frame_wh: tuple[int, int]
    tiles: str
    passes: int | None  # network runs per frame: 1 whole, or the tiles (and the whole-frame pass)
    ms: float  # median detect() time per frame
    detections: int


def model_files(paths: list[Path]) -> list[Path]:
    """The .onnx files named, folders searched one level deep; a path that is neither is an error."""
    found: list[Path] = []
    for path in paths:
        if path.is_dir():
            found += sorted(path.glob("*.onnx")) + sorted(path.glob("*/*.onnx"))
        elif path.is_file():
            found.append(path)
        else:
            raise FieldsizeError(f"model not found: {path}")
    if not found:
        raise FieldsizeError(f"no .onnx file in {', '.join(map(str, paths))}")
    return found


def model_plugin(model: Path) -> str:
    """The first ONNX detector plugin whose layout check accepts `model` (run whole)."""
    problems = []
    for plugin in ONNX_PLUGINS:
        try:
            registry.load("detectors", plugin, {"model": str(model), "tiles": "off"})
            return plugin
        except FieldsizeError as exc:
            problems.append(f"{plugin}: {exc}")
    raise FieldsizeError(f"no ONNX detector reads {model}: " + "; ".join(problems))


def bench_frame(width: int, height: int, photos: list[Path]) -> Frame:
    """A colour frame of `width` x `height`: the photos scaled into equal cells side by side, or a fixed
    random texture without photos. No depth (the ONNX detectors do not use it)."""
    import cv2

    rgb = np.random.default_rng(0).integers(0, 256, (height, width, 3), dtype=np.uint8)
    cells = [cv2.imread(str(p), cv2.IMREAD_COLOR) for p in photos]
    cells = [c for c in cells if c is not None]
    if cells:
        columns = max(1, int(np.ceil(np.sqrt(len(cells) * width / height))))
        rows = int(np.ceil(len(cells) / columns))
        cw, ch = width // columns, height // rows
        for k, bgr in enumerate(cells):
            r, c = divmod(k, columns)
            rgb[r * ch:(r + 1) * ch, c * cw:(c + 1) * cw] = cv2.cvtColor(cv2.resize(bgr, (cw, ch)), cv2.COLOR_BGR2RGB)
    fx = 0.9 * width
    intrinsics = CameraIntrinsics(width, height, fx, fx, width / 2, height / 2)
    return Frame(0, 0.0, rgb, np.zeros((height, width), np.uint16), 0.001, intrinsics)


def network_passes(detector: object, frame: Frame) -> int | None:
    """How many times one detect(frame) runs the network (1 whole; the tiles and the whole-frame pass),
    counted on the onnxruntime session the detector holds (None where it holds none we can see)."""
    session = getattr(getattr(detector, "model", None), "session", None)
    if session is None:
        return None
    calls = 0
    run = session.run

    def counted(*args: object, **kwargs: object) -> object:
        nonlocal calls
        calls += 1
        return run(*args, **kwargs)

    session.run = counted
    try:
        detector.detect(frame)  # type: ignore[attr-defined]
    finally:
        del session.run  # the class's own method again
    return calls


def _input_hw(detector: object) -> tuple[int, int] | None:
    size = getattr(getattr(detector, "model", None), "input_hw", None)
    return None if size is None else (int(size[0]), int(size[1]))


def time_detector(detector: object, frame: Frame, repeats: int) -> tuple[float, int]:
    """(median ms of detect(frame) over `repeats` after a warm-up call, detections of the last call)."""
    detections = detector.detect(frame)  # type: ignore[attr-defined]
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        detections = detector.detect(frame)  # type: ignore[attr-defined]
        times.append(1000.0 * (time.perf_counter() - start))
    return statistics.median(times), len(detections)


def run_onnx_speed(models: list[Path], photos: list[Path], repeats: int = 5) -> tuple[list[OnnxTiming], list[str]]:
    """(the timings, notes on what could not be timed)."""
    out, notes = [], []
    for model in models:
        plugin = model_plugin(model)
        for tiles in TILINGS:
            try:
                detector = registry.load("detectors", plugin, {"model": str(model), "tiles": tiles})
            except FieldsizeError as exc:  # a plugin without tiles
                notes.append(f"{model.name} with tiles {tiles}: {exc}")
                continue
            for width, height in FRAME_SIZES:
                frame = bench_frame(width, height, photos)
                ms, found = time_detector(detector, frame, repeats)
                out.append(OnnxTiming(model.name, plugin, _input_hw(detector), (width, height), tiles,  # type: ignore[attr-defined]
                                      network_passes(detector, frame), ms, found))
    return out, notes


def markdown(timings: list[OnnxTiming], notes: list[str], photos: list[Path], repeats: int, command: str) -> str:
    lines = report_header("ONNX detectors on the CPU", command)
    what = f"{len(photos)} photos side by side" if photos else "a fixed random texture"
    lines += [
        f"Frames: {what}, scaled to each size. detect() alone (letterbox, network, decoding, NMS, tile merge), "
        f"median of {repeats} calls after a warm-up, onnxruntime on the CPU with its own thread count. "
        "'auto' tiles only a frame more than 1.5 times the network input along a side. Times from one run on a "
        "shared machine: compare the ratios.",
        "",
        "| model | plugin | input (h x w) | frame | tiles | network passes | ms per frame | vs whole frame |",
        "|---|---|---|---|---|---:|---:|---:|",
    ]
    whole = {(t.model, t.frame_wh): t.ms for t in timings if t.tiles == "off"}
    for t in timings:
        ratio = t.ms / whole[(t.model, t.frame_wh)] if whole.get((t.model, t.frame_wh)) else float("nan")
        lines.append(
            f"| {t.model} | {t.plugin} | {'?' if t.input_hw is None else f'{t.input_hw[0]} x {t.input_hw[1]}'} | {t.frame_wh[0]}x{t.frame_wh[1]} | "
            f"{t.tiles} | {'?' if t.passes is None else t.passes} | {t.ms:.1f} | {ratio:.2f} |"
        )
    if notes:
        lines += ["", "Not timed: " + "; ".join(notes) + "."]
    return "\n".join(lines) + "\n"
