"""Recording benchmark: recording.rrd size per minute of video and the sink's cost per frame, per option.

The survey runs once (Rerun off) and its frame results are kept; each recording option then writes them
through the same RerunSink the survey uses, so every option sees the same frames and detections. Sizes
are exact; milliseconds are the sink's own time per frame (encoding, logging, flushing), measured
in one run, so compare them as ratios on a busy machine.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from fieldsize.bench.colour_codecs import CodecCost, compare, markdown_rows
from fieldsize.bench.report_header import report_header

from fieldsize.sinks.rerun_sink import COLOR_EVERY, DEPTH_EVERY, DEPTH_FORMAT, FLUSH_EVERY, RerunSink
from fieldsize.types import FrameResult

FPS = 30.0
LIMIT_MB_PER_MIN = 100.0  # issue 13: what a 640x480 30 fps survey may write with the default options


@dataclass(frozen=True)
class RecordingOption:
    name: str
    color_every: int = COLOR_EVERY
    depth_every: int = DEPTH_EVERY
    depth_format: str = DEPTH_FORMAT
    flush_every: int = FLUSH_EVERY
    log_depth: bool = True


OPTIONS: tuple[RecordingOption, ...] = (
    RecordingOption("before: raw depth and colour every frame, flushed every frame", 1, 1, "raw", 1),
    RecordingOption("raw depth, colour every frame", 1, 1, "raw"),
    RecordingOption("PNG depth, colour every frame", 1, 1, "png"),
    RecordingOption("PNG depth every 5th frame, colour every frame", 1, 5, "png"),
    RecordingOption(f"PNG depth every {DEPTH_EVERY}th frame, colour every frame", 1, DEPTH_EVERY, "png"),
    RecordingOption("PNG depth every 30th frame, colour every frame", 1, 30, "png"),
    RecordingOption("no depth, colour every frame", 1, 1, "png", log_depth=False),
    RecordingOption(f"PNG depth every 5th frame, colour every {COLOR_EVERY}nd", COLOR_EVERY, 5, "png"),
    RecordingOption(f"default: PNG depth every {DEPTH_EVERY}th frame, colour every {COLOR_EVERY}nd"),
)


@dataclass(frozen=True)
class OptionResult:
    option: RecordingOption
    frames: int
    size_bytes: int
    sink_ms_per_frame: float

    @property
    def mb_per_minute(self) -> float:
        return self.size_bytes / 1e6 / self.frames * FPS * 60.0


def collect_results(input_spec: str, profile: str, frames: int) -> list[FrameResult]:
    """The survey's frame results (Rerun off), kept in memory."""
    from fieldsize.survey import survey

    kept: list[FrameResult] = []
    with tempfile.TemporaryDirectory(prefix="fieldsize-bench-rec-") as tmp:
        survey(input_spec, profile, Path(tmp) / "run", max_frames=frames, rerun=False,
               on_frame=lambda result, _stats: kept.append(result))
    return kept


def write_recording(results: Sequence[FrameResult], option: RecordingOption, path: Path, jpeg_quality: int) -> OptionResult:
    start = time.perf_counter()
    with RerunSink(path, jpeg_quality=jpeg_quality, log_depth=option.log_depth, color_every=option.color_every,
                   depth_every=option.depth_every, depth_format=option.depth_format,  # type: ignore[arg-type]
                   flush_every=option.flush_every) as sink:
        for result in results:
            sink.write(result)
    elapsed = time.perf_counter() - start
    return OptionResult(option, len(results), path.stat().st_size, 1000.0 * elapsed / max(len(results), 1))


def run_recording(
    input_spec: str | None, profile: str, frames: int
) -> tuple[str, list[OptionResult], int, list[CodecCost], str | None]:
    """(the input, each option's result, the JPEG quality, the colour codecs' costs, a note on those)."""
    from fieldsize import profile as profiles
    from fieldsize.bench.speed import bench_recording

    input_spec = input_spec or str(bench_recording(frames))
    quality = profiles.load(profile, ())[0].recording.jpeg_quality
    results = collect_results(input_spec, profile, frames)
    measured = []
    with tempfile.TemporaryDirectory(prefix="fieldsize-bench-rec-") as tmp:
        for k, option in enumerate(OPTIONS):
            path = Path(tmp) / f"option{k}.rrd"
            measured.append(write_recording(results, option, path, quality))
            path.unlink()
    codecs, note = compare([r.frame.color for r in results], quality, FPS, COLOR_EVERY)
    return input_spec, measured, quality, codecs, note


def markdown(input_spec: str, profile: str, measured: Sequence[OptionResult], quality: int, command: str,
             codecs: Sequence[CodecCost] = (), codec_note: str | None = None) -> str:
    frames = measured[0].frames if measured else 0
    lines = [
        *report_header("Recording size and cost per option", command),
        f"Input: {input_spec} ({frames} frames); profile `{profile}` (JPEG quality {quality}). Size per minute "
        f"is for {FPS:.0f} frames/s. Boxes, sizes, counts and the fruit table are on every frame in every option.",
        "",
        "| option | MB for these frames | MB per minute | sink ms per frame | ms vs before |",
        "|---|---:|---:|---:|---:|",
    ]
    base_ms = measured[0].sink_ms_per_frame if measured else 1.0
    for r in measured:
        lines.append(f"| {r.option.name} | {r.size_bytes / 1e6:.1f} | {r.mb_per_minute:.0f} | "
                     f"{r.sink_ms_per_frame:.1f} | {r.sink_ms_per_frame / base_ms:.2f} |")
    default = next((r for r in measured if r.option.name.startswith("default")), None)
    if default is not None:
        verdict = "within" if default.mb_per_minute <= LIMIT_MB_PER_MIN else "OVER"
        lines += ["", f"Default options: **{default.mb_per_minute:.0f} MB per minute**, {verdict} the "
                  f"{LIMIT_MB_PER_MIN:.0f} MB per minute of issue 13 (before: {measured[0].mb_per_minute:.0f})."]
    lines += [
        "",
        "Milliseconds are the RerunSink's time per frame (JPEG and PNG encoding, logging, flushing), measured in "
        "one run on a shared machine: compare the ratios. Depth PNG is lossless (16-bit, zlib level 1, RLE "
        "strategy).",
    ]
    if codecs:
        lines += ["", "## Colour: JPEG stills or an H.264 stream", "",
                  "The same colour frames encoded both ways (encoding alone; what goes to the file is these bytes).",
                  "", *markdown_rows(codecs, FPS)]
    if codec_note:
        lines += ["", codec_note + "."]
    lines += [
        "",
        "Chosen: JPEG stays the recording's colour format. Each JPEG is a still that the viewer shows on its own; "
        "a recording cut short (kill -9) keeps every frame written; nothing beyond OpenCV is needed. An H.264 "
        "frame needs its keyframe and every frame between (a viewer seeking decodes them all), the frames the "
        "encoder still holds are lost with the process, and it would make PyAV (FFmpeg) a dependency. "
        "What H.264 would save is in the table above.",
    ]
    return "\n".join(lines) + "\n"
