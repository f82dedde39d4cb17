"""Speed benchmark: survey a synthetic 640x480 row recording with logging on; frames/s and ms per stage."""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from fieldsize.bench.report_header import report_header
from fieldsize.pipeline import STAGES, SurveyStats
from fieldsize.sample import cache_dir
from fieldsize.survey import survey

BENCH_SCENARIO = "row"
BENCH_SEED = 11


@dataclass
class SpeedResult:
    input: str
    profile: str
    stats: SurveyStats
    recording_mb: float
    bare_s: float = float("nan")  # the bare playback + align loop over the same frames, measured beside it
    bare_frames: int = 0
    serial_s: float = float("nan")  # the same survey one thing at a time: no read-ahead, one measuring worker
    one_worker_s: float = float("nan")  # with read-ahead, one measuring worker

    @property
    def ratio(self) -> float:
        """The survey's wall time over the bare loop's: the figure that does not depend on the machine."""
        return self.stats.wall_s / self.bare_s if self.bare_s > 0 else float("nan")

    def markdown(self, command: str) -> str:
        per = self.stats.ms_per_frame()
        lines = [
            *report_header("Survey speed", command),
            f"Input: {self.input} (synthetic `{BENCH_SCENARIO}` scenario, 640x480, {self.stats.frames} frames)",
            f"Profile: `{self.profile}`; Rerun logging on ({self.recording_mb:.1f} MB recording.rrd).",
            "",
            f"**{self.stats.fps:.1f} frames/s** over {self.stats.frames} frames ({self.stats.wall_s:.2f} s wall time, "
            f"{self.stats.detections} detections).",
            "",
            f"**{self.ratio:.2f} times the wall time of the bare playback + align loop** over the same recording, "
            f"measured in the same run ({self.bare_s:.2f} s for {self.bare_frames} frames, "
            f"{self.bare_frames / self.bare_s:.1f} frames/s: a survey cannot read its input faster), with "
            f"{self.stats.workers} frames measured at once. With one measuring worker it took "
            f"{self.one_worker_s:.2f} s ({self.one_worker_s / self.bare_s:.2f} times the bare loop); one thing at a "
            f"time (one worker, each frame decoded when the loop asks for it) {self.serial_s:.2f} s "
            f"({self.serial_s / self.bare_s:.2f} times). Load average at the start: {_load()}.",
            "",
            "| stage | ms per frame | share |",
            "|---|---:|---:|",
        ]
        total = sum(per.values()) or 1.0
        for stage in STAGES:
            lines.append(f"| {stage} | {per[stage]:.2f} | {100 * per[stage] / total:.0f}% |")
        lines.append(f"| all stages | {total:.2f} | 100% |")
        lines.append("")
        lines.append("decode and align are pyrealsense2 playback and `rs.align`; track is the fruit stage (the tracker, "
                     "and the periodic fruit tables); log is the CSV, fruits, Rerun and manifest sinks. With several "
                     "measuring workers, detect, sample and size are each worker's own time, side by side: their "
                     "sum is more than the wall time.")
        if self.stats.fruit_tables:
            s = self.stats
            lines.append("")
            lines.append(f"Fruit tables: {s.fruit_tables} ({s.fruits} fruit in the last), {s.camera_paths} camera paths "
                         f"estimated for them, {s.fruit_table_ms / s.fruit_tables:.1f} ms per table.")
        return "\n".join(lines) + "\n"


def bench_recording(frames: int = 300) -> Path:
    """A cached synthetic row recording for the benchmark (generated on first use)."""
    path = cache_dir() / "bench" / f"{BENCH_SCENARIO}-s{BENCH_SEED}-n{frames}.db3"
    if not path.is_file():
        from fieldsize.synth import generate

        generate(BENCH_SCENARIO, path, frames=frames, seed=BENCH_SEED)
    return path


def _load() -> str:
    try:
        return ", ".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:
        return "unknown"


def bare_loop(input_spec: str, frames: int) -> tuple[float, int]:
    """Seconds to play `frames` frames of the input through its source (decode and align) and nothing else."""
    from fieldsize.sources import open_source

    count = 0
    started = time.perf_counter()
    with open_source(input_spec) as source:
        for _frame in source.frames():
            count += 1
            if count >= frames:
                break
    return time.perf_counter() - started, count


def run_speed(input_spec: str | None, profile: str, frames: int = 300) -> SpeedResult:
    """The bare loop, the survey as it runs by default, with one measuring worker, and one thing at a time,
    one after the other (so that the machine's load is as alike as it can be); the ratios are the figures."""
    input_spec = input_spec or str(bench_recording(frames))
    bare_s, bare_frames = bare_loop(input_spec, frames)
    with tempfile.TemporaryDirectory(prefix="fieldsize-bench-") as tmp:
        stats, outputs = survey(input_spec, profile, Path(tmp) / "ahead", max_frames=frames)
        size = outputs.recording.stat().st_size / 1e6 if outputs.recording and outputs.recording.exists() else 0.0
        one, _ = survey(input_spec, profile, Path(tmp) / "one", max_frames=frames, workers=1)
        serial, _ = survey(input_spec, profile, Path(tmp) / "serial", max_frames=frames, read_ahead=0, workers=1)
    return SpeedResult(input_spec, profile, stats, size, bare_s, bare_frames, serial.wall_s, one.wall_s)
