"""Memory benchmark: how the resident memory (RSS) of a long run grows, sampled every 100 frames.

Each run is a fresh Python process, so runs do not inherit each other's heap:
- the Rerun sink alone, writing synthetic 640x480 frames (3 boxes each), as it was (raw depth, a flush
  every frame) and with the default recording options;
- with an INPUT, a whole survey of it with Rerun on and with Rerun off.
The figure is the growth after the first 300 frames (issue 12: under 2 MB over 3000 frames).
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from fieldsize.bench.report_header import report_header

from fieldsize.sinks.rerun_sink import FLUSH_EVERY

SAMPLE_EVERY = 100
WARM_UP_FRAMES = 300
LIMIT_MB = 2.0


def release_free_heap() -> None:
    """Hand freed heap back to the system (glibc's malloc_trim), so that RSS shows memory still in use
    rather than image buffers already freed; a no-op where there is no glibc."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def rss_bytes() -> int:
    """This process's resident memory: psutil where installed, else /proc/self/status."""
    try:
        import psutil
    except ImportError:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
        raise RuntimeError("no psutil and no /proc/self/status: cannot read this process's memory") from None
    return int(psutil.Process().memory_info().rss)


@dataclass(frozen=True)
class MemoryRun:
    name: str
    samples: list[tuple[int, int]]  # (frames done, RSS bytes)
    recording_mb: float | None = None

    def rss_at(self, frames: int) -> int:
        return next(rss for done, rss in self.samples if done >= frames)

    @property
    def growth_mb(self) -> float:
        """RSS growth from the first 300 frames to the end, in MiB."""
        return (self.samples[-1][1] - self.rss_at(WARM_UP_FRAMES)) / 2**20

    @property
    def kb_per_frame(self) -> float:
        """Least-squares slope of RSS over the samples after the first 300 frames, KiB per frame."""
        pts = [(d, r) for d, r in self.samples if d >= WARM_UP_FRAMES]
        if len(pts) < 2:
            return float("nan")
        n = len(pts)
        mx = sum(d for d, _ in pts) / n
        my = sum(r for _, r in pts) / n
        sxx = sum((d - mx) ** 2 for d, _ in pts)
        return sum((d - mx) * (r - my) for d, r in pts) / sxx / 1024 if sxx else float("nan")


# --- the runs, each in a child process -------------------------------------------------------------------


def _synthetic_results(count: int = 5, width: int = 640, height: int = 480):
    """`count` frame results: a noisy colour gradient, a noisy depth ramp, 3 sized boxes each."""
    import numpy as np

    from fieldsize.types import CameraIntrinsics, DepthSamples, Detections, Extrinsics, Frame, FrameResult, Measurements

    k = CameraIntrinsics(width, height, 615.0 * width / 640, 615.0 * width / 640, width / 2, height / 2)
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:height, 0:width]
    results = []
    for i in range(count):
        color = np.dstack([(xx + 7 * i) % 256, yy % 256, np.full_like(xx, 40 * i % 256)]).astype(np.uint8)
        color = np.clip(color + rng.integers(-6, 7, color.shape), 0, 255).astype(np.uint8)
        depth = (600 + xx // 2 + yy // 3 + rng.integers(-4, 5, xx.shape)).astype(np.uint16)
        frame = Frame(i, i / 30.0, color, depth, 0.001, k, k, Extrinsics(np.eye(3), np.array([0.015, 0.0, 0.0])))
        xyxy = np.array([[100.0, 120.0, 150.0, 181.0], [300.0, 200.0, 352.0, 255.0], [500.0, 50.0, 545.0, 98.0]])
        xyxy *= width / 640
        det = Detections(xyxy, np.full(3, 0.9), np.zeros(3, np.int64), np.array(["tomato"] * 3, dtype=object),
                         track_id=np.arange(3, dtype=np.int64) + 10 * i)
        samples = DepthSamples(np.full(3, 700.0), np.full(3, 0.9), det.center, flags=np.zeros(3, np.int64))
        meas = Measurements(np.array([[-50.0, 10.0, 700.0], [0.0, 20.0, 710.0], [60.0, -30.0, 690.0]]),
                            np.array([55.0, 60.0, 52.0]), np.array([61.0, 58.0, 50.0]))
        results.append(FrameResult(frame, det, samples, meas))
    return results


def _child_sink(frames: int, options: dict, out: Path) -> list[tuple[int, int]]:
    from fieldsize.sinks.rerun_sink import RerunSink

    base = _synthetic_results()
    samples = [(0, rss_bytes())]
    with RerunSink(out, **options) as sink:
        for i in range(frames):
            r = base[i % len(base)]
            sink.write(dataclasses.replace(r, frame=dataclasses.replace(r.frame, index=i, timestamp_s=i / 30.0)))
            if (i + 1) % SAMPLE_EVERY == 0:
                release_free_heap()
                samples.append((i + 1, rss_bytes()))
    return samples


def _child_survey(input_spec: str, profile: str, frames: int, rerun: bool, out: Path) -> list[tuple[int, int]]:
    from fieldsize.survey import survey

    samples = [(0, rss_bytes())]

    def on_frame(_result: object, stats: object) -> None:
        done = getattr(stats, "frames", 0)
        if done and done % SAMPLE_EVERY == 0 and done != samples[-1][0]:
            release_free_heap()
            samples.append((done, rss_bytes()))

    survey(input_spec, profile, out, on_frame=on_frame, max_frames=frames, rerun=rerun)
    return samples


def child_main(spec_json: str) -> None:
    """Entry of a measuring process: prints one JSON line {samples, recording_mb}."""
    spec = json.loads(spec_json)
    out = Path(spec["out"])
    if spec["kind"] == "sink":
        samples = _child_sink(spec["frames"], spec["options"], out / "recording.rrd")
    else:
        samples = _child_survey(spec["input"], spec["profile"], spec["frames"], spec["rerun"], out / "run")
    rrd = next(iter(out.rglob("recording.rrd")), None)
    print(json.dumps({"samples": samples, "recording_mb": rrd.stat().st_size / 1e6 if rrd else None}))


def _run_child(spec: dict) -> dict:
    # As `fieldsize survey` does, the arenas are capped before any import starts a thread (fieldsize.heap).
    code = ("from fieldsize.heap import limit_malloc_arenas; limit_malloc_arenas(); "
            f"from fieldsize.bench.memory import child_main; child_main({json.dumps(json.dumps(spec))})")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if proc.returncode != 0:
        from fieldsize.errors import FieldsizeError

        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise FieldsizeError(f"memory run '{spec.get('kind')}' failed: {tail}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


SINK_RUNS: tuple[tuple[str, dict], ...] = (
    ("Rerun sink, before: raw depth, flushed every frame", {"depth_format": "raw", "depth_every": 1, "flush_every": 1}),
    ("Rerun sink, default recording options", {}),
)


def run_memory(
    input_spec: str | None, profile: str, frames: int, progress: Callable[[str], None] | None = None
) -> list[MemoryRun]:
    plans: list[tuple[str, dict]] = [(name, {"kind": "sink", "frames": frames, "options": opts}) for name, opts in SINK_RUNS]
    if input_spec is not None:
        for rerun in (True, False):
            plans.append((f"survey, Rerun {'on' if rerun else 'off'}",
                          {"kind": "survey", "input": input_spec, "profile": profile, "frames": frames, "rerun": rerun}))
    runs = []
    for name, spec in plans:
        if progress is not None:
            progress(name)
        with tempfile.TemporaryDirectory(prefix="fieldsize-bench-mem-") as tmp:
            got = _run_child({**spec, "out": tmp})
        runs.append(MemoryRun(name, [tuple(s) for s in got["samples"]], got["recording_mb"]))  # type: ignore[misc]
    return runs


def markdown(runs: Sequence[MemoryRun], input_spec: str | None, profile: str, frames: int, command: str) -> str:
    lines = [
        *report_header("Memory over a long run", command),
        f"{frames} frames per run, each run in a fresh process; RSS sampled every {SAMPLE_EVERY} frames, each time "
        "after glibc's malloc_trim (freed buffers handed back, so what is left is memory in use). Growth is "
        f"from frame {WARM_UP_FRAMES} to the end (the limit of issue 12: under {LIMIT_MB:.0f} MB); the slope is a "
        f"least-squares fit over the same samples. Sink runs write synthetic 640x480 frames with 3 boxes each"
        + (f"; survey runs survey {input_spec} with profile `{profile}`." if input_spec else "."),
        "",
        f"| run | RSS at frame {WARM_UP_FRAMES} (MiB) | at the end (MiB) | growth after frame {WARM_UP_FRAMES} (MiB) "
        "| KiB per frame | recording.rrd (MB) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in runs:
        rec = f"{r.recording_mb:.1f}" if r.recording_mb is not None else "-"
        lines.append(f"| {r.name} | {r.rss_at(WARM_UP_FRAMES) / 2**20:.1f} | {r.samples[-1][1] / 2**20:.1f} | "
                     f"{r.growth_mb:.2f} | {r.kb_per_frame:.2f} | {rec} |")
    lines += [
        "",
        "Where it went: rerun-sdk 0.41's file writer keeps one index row per chunk written (its RRD manifest, "
        "the file's footer) until the recording closes, one column per timeline and component, padded on every "
        "row; a flush cuts one chunk per entity. Flushed every frame, that was about 26 KB per frame (the "
        f"`before` row). The sink now flushes every `recording.flush_every` frames ({FLUSH_EVERY}) with Rerun's own "
        f"batching thresholds out of the way, so that index grows by one row per entity per {FLUSH_EVERY} frames "
        "(about 8 chunks a flush). What is left is not yet explained and varies from run to run: six 3000-frame "
        "runs of this sink flushing every 30 or 60 frames grew by -1.4 to 8.8 MiB after frame 300 (0.2 to 2.4 KiB "
        "per frame), so the 2 MB of issue 12 is not met reliably yet.",
        "",
        "Without malloc_trim, RSS moves by a few MB either way with the allocator (freed image buffers are not "
        "always returned to the system). glibc gives each thread that allocates an arena of its own, and a "
        "survey's threads (measuring workers, read-ahead, the recording's encoder, Rerun's writer) each keep "
        "freed frames scattered in theirs: `fieldsize` caps the arenas at two before any import starts a thread "
        "(fieldsize.heap), as these runs do. A survey keeps every sighting of every track for the final fruit "
        "table: that is measured data and grows with the detections, Rerun on or off. A sighting "
        "(fieldsize.tracks.Sighting) is packed into one bytes object of about 190 bytes. tracemalloc from frame "
        "600 to 2700 of the survey below (Rerun off, 3.5 tracked detections a frame) found the Python heap "
        "growing by 1.4 MiB for the sightings, 0.7 MiB for the fragment join's per-track caches "
        "(trackers/_fragments.py) and 0.4 MiB for the fusion's (fieldsize/fusion.py), about 1.2 KiB per frame in "
        "all, and nothing else above 0.1 MiB; glibc's own count of memory in use (mallinfo2) stayed within 66-75 "
        "MiB from frame 300 to 2700, Rerun on or off. So under the 2 MB of issue 12 a survey cannot keep every "
        "sighting in memory: the tracks that can no longer change (ended for longer than the fragment join "
        "looks back) would have to be fused and their sightings let go, which is not built yet.",
    ]
    return "\n".join(lines) + "\n"
