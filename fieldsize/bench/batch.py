"""Batch throughput: the same synthetic recordings surveyed as one batch with 1, 2, ... jobs on this
machine; frames per second over the whole batch (start to last run's end, worker start-up included) and
its ratio to one job. Each job count's runs are checked byte for byte against the one-job runs."""

from __future__ import annotations

import os
import platform
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from fieldsize.batch.resources import available_memory_bytes, cores
from fieldsize.errors import FieldsizeError
from fieldsize.sample import cache_dir

BENCH_SCENARIO = "row"
RESULT_FILES = ("detections.csv", "fruits.csv")


@dataclass
class JobsResult:
    jobs: int
    wall_s: float
    frames: int
    runs_ok: int
    load_before: float | None = None  # the machine's 1-minute load average as the batch started
    same_as_one_job: bool | None = None  # None for the one-job batch itself

    @property
    def fps(self) -> float:
        return self.frames / self.wall_s if self.wall_s > 0 else float("nan")


@dataclass
class BatchBench:
    profile: str
    recordings: list[Path]
    frames: int
    rerun: bool
    results: list[JobsResult] = field(default_factory=list)

    def markdown(self, command: str) -> str:
        memory = available_memory_bytes()
        machine = f"Machine: {platform.machine()}, {cores()} CPU cores usable ({os.cpu_count()} in all)"
        if memory:
            machine += f", {memory / 2**30:.1f} GiB memory available"
        base = next((r for r in self.results if r.jobs == 1), None)
        lines = [
            "# Batch throughput",
            "",
            f"Command: `{command}`",
            "",
            f"{machine}, Python {platform.python_version()}, {time.strftime('%Y-%m-%d')}",
            "",
            f"Input: {len(self.recordings)} synthetic `{BENCH_SCENARIO}` recordings (640x480, {self.frames} frames "
            f"each, seeds 0-{len(self.recordings) - 1}); profile `{self.profile}`; Rerun logging "
            f"{'on' if self.rerun else 'off'}. Wall time is the whole `fieldsize survey` batch: worker start-up, "
            "profile loading and every survey.",
            "",
            "| jobs | wall time s | frames | frames/s | ratio to 1 job | runs complete | same results as 1 job "
            "| load average before |",
            "|---:|---:|---:|---:|---:|---:|---|---:|",
        ]
        for r in self.results:
            ratio = f"{r.fps / base.fps:.2f}" if base is not None and base.fps > 0 else "-"
            same = "-" if r.same_as_one_job is None else ("yes" if r.same_as_one_job else "**no**")
            load = "-" if r.load_before is None else f"{r.load_before:.1f}"
            lines.append(f"| {r.jobs} | {r.wall_s:.1f} | {r.frames} | {r.fps:.2f} | {ratio} | "
                         f"{r.runs_ok}/{len(self.recordings)} | {same} | {load} |")
        lines += [
            "",
            "The ratio is the figure: how much more a batch gets through with more jobs on this machine. It stays "
            "below the number of jobs when the cores are shared with other work, when a survey already uses more "
            "than one core (OpenCV, onnxruntime and pyrealsense2 have threads of their own), and because each "
            "worker pays its start-up once. The load average (runnable processes, 1 minute) says how busy the "
            f"machine was: above {cores()} the cores were already full, and more jobs cannot help. See "
            "docs/cluster.md for the scaling to many machines.",
        ]
        return "\n".join(lines) + "\n"


def bench_recordings(count: int, frames: int) -> list[Path]:
    """Cached synthetic row recordings (generated on first use)."""
    from fieldsize.synth import generate

    paths = []
    for seed in range(count):
        path = cache_dir() / "bench" / f"batch-{BENCH_SCENARIO}-s{seed}-n{frames}.db3"
        if not path.is_file():
            generate(BENCH_SCENARIO, path, frames=frames, seed=seed)
        paths.append(path)
    return paths


def _same(a: Path, b: Path) -> bool:
    return all(
        (a / name).is_file() == (b / name).is_file()
        and (not (a / name).is_file() or (a / name).read_bytes() == (b / name).read_bytes())
        for name in RESULT_FILES
    )


def run_batch_bench(
    profile: str, count: int = 4, frames: int = 60, jobs: tuple[int, ...] = (1, 2), rerun: bool = False,
    progress: Callable[[str], None] | None = None,
) -> BatchBench:
    from fieldsize.batch.runner import run_batch

    jobs = tuple(sorted(set(jobs) | {1}))  # one job is what the others are compared with
    recordings = bench_recordings(count, frames)
    bench = BatchBench(profile, recordings, frames, rerun)
    with tempfile.TemporaryDirectory(prefix="fieldsize-bench-batch-") as tmp:
        outs = {}
        for n in jobs:
            if progress is not None:
                progress(f"{count} recordings with {n} job{'s' if n > 1 else ''}")
            out = Path(tmp) / f"jobs-{n}"
            load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
            start = time.perf_counter()
            outcome = run_batch([str(p) for p in recordings], profile, out, jobs=n, rerun=rerun)
            wall = time.perf_counter() - start
            if outcome.interrupted:
                raise KeyboardInterrupt
            failed = [f"{r.name}: {r.error}" for r in outcome.runs if not r.ok]
            if failed:
                raise FieldsizeError(f"the benchmark's batch with {n} jobs failed: {'; '.join(failed)}")
            outs[n] = out
            frames_done = sum(r.frames or 0 for r in outcome.runs)
            result = JobsResult(n, wall, frames_done, sum(r.ok for r in outcome.runs), load)
            if n != jobs[0]:
                result.same_as_one_job = all(_same(outs[jobs[0]] / r.name, out / r.name) for r in outcome.runs)
            bench.results.append(result)
    return bench
