"""Accuracy benchmark: sampler x sizer combinations on the same synthetic recordings, against truth.

Frames are decoded once and detected once per recording; every method then samples and sizes the
same detections, so differences between rows come from the methods alone.
"""

from __future__ import annotations

import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fieldsize import registry
from fieldsize.evaluate import QUANTITIES, Score, read_truth, score_frame
from fieldsize.sample import cache_dir
from fieldsize.sources import open_source

DEFAULT_METHODS = (
    ("kmeans-planar", "depth-contour"),
    ("kmeans-planar", "bbox-thin-lens"),
    ("bbox-median", "bbox-thin-lens"),
    ("center-point", "bbox-thin-lens"),
)
MIN_VISIBLE = 0.25  # truth fruit less visible than this are not expected to be located
MIN_IOU = 0.3


@dataclass
class MethodResult:
    sampler: str
    sizer: str
    score: Score = field(default_factory=Score)
    ms: float = 0.0  # sampling + sizing time
    fruit: int = 0  # detections sampled and sized

    @property
    def name(self) -> str:
        return f"{self.sampler} + {self.sizer}"

    @property
    def ms_per_fruit(self) -> float:
        return self.ms / self.fruit if self.fruit else float("nan")


@dataclass
class ScenarioResult:
    scenario: str
    seeds: list[int]
    frames: int
    truth_fruit: int
    methods: list[MethodResult]


def synth_recording(scenario: str, seed: int, frames: int | None) -> Path:
    path = cache_dir() / "bench" / f"{scenario}-s{seed}-n{frames or 'default'}.db3"
    if not (path.is_file() and path.with_suffix(".truth.csv").is_file()):
        from fieldsize.synth import generate

        generate(scenario, path, frames=frames, seed=seed)
    return path


def evaluate_recording(
    recording: Path,
    truth_path: Path,
    detector: Any,
    methods: list[MethodResult],
    plugins: list[tuple[Any, Any]],
) -> tuple[int, int]:
    """Add one recording's errors to each method's score. Returns (frames, truth fruit)."""
    truth = read_truth(truth_path)
    frames = 0
    truth_fruit = 0
    with open_source(str(recording)) as source:
        for frame in source:
            frames += 1
            detections = detector.detect(frame)
            t = truth.get(frame.index)
            if t is not None:
                keep = t["visible_fraction"] >= MIN_VISIBLE
                t = {k: v[keep] for k, v in t.items()}
                # Seed 000's truth Z is the fruit's front surface; on a spheroid seen side-on that is
                # about half the width nearer than the centre.
                t["z_front_mm"] = t["z_mm"] - t["width_mm"] / 2
                truth_fruit += int(keep.sum())
            for result, (sampler, sizer) in zip(methods, plugins):
                t0 = time.perf_counter()
                samples = sampler.sample(frame, detections)
                meas = sizer.size(frame, detections, samples)
                result.ms += (time.perf_counter() - t0) * 1e3
                result.fruit += len(detections)
                if t is None:
                    result.score.false_positives += len(detections)
                    continue
                values = {
                    "x_mm": meas.center_mm[:, 0],
                    "y_mm": meas.center_mm[:, 1],
                    "z_mm": meas.center_mm[:, 2],
                    "height_mm": meas.height_mm,
                    "width_mm": meas.width_mm,
                    "z_front_mm": meas.center_mm[:, 2],
                }
                score_frame(result.score, detections.xyxy, values, t["xyxy"], t, MIN_IOU)
    return frames, truth_fruit


def run_accuracy(
    scenarios: list[str],
    seeds: list[int],
    frames: int | None,
    methods: list[tuple[str, str]],
    detector_name: str = "color",
    detector_options: dict[str, Any] | None = None,
) -> list[ScenarioResult]:
    detector = registry.load("detectors", detector_name, detector_options or {})
    out = []
    for scenario in scenarios:
        results = [MethodResult(s, z) for s, z in methods]
        plugins = [(registry.load("samplers", s), registry.load("sizers", z)) for s, z in methods]
        n_frames = n_truth = 0
        for seed in seeds:
            rec = synth_recording(scenario, seed, frames)
            f, t = evaluate_recording(rec, rec.with_suffix(".truth.csv"), detector, results, plugins)
            n_frames += f
            n_truth += t
        out.append(ScenarioResult(scenario, list(seeds), n_frames, n_truth, results))
    return out


def _fmt(v: float) -> str:
    return "-" if not np.isfinite(v) else f"{v:.1f}"


def markdown(results: list[ScenarioResult], command: str) -> str:
    lines = [
        "# Accuracy of the location and sizing methods",
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPU cores, {time.strftime('%Y-%m-%d')}. Synthetic "
        "RealSense D435-like recordings (`fieldsize synth`), colour detector for every method; errors are "
        "estimate - truth in mm, the truth being the fruit centre in the colour camera frame and its true "
        f"height and width. Location rate: truth fruit (at least {MIN_VISIBLE:.0%} visible) with a matched "
        f"detection (box IoU >= {MIN_IOU}) and a finite position and size. 'Z vs front' scores the "
        "reported Z against the fruit's front surface (centre z - width / 2), the reference seed 000 "
        "measured its Z against; the other columns use the centre.",
        "",
    ]
    for r in results:
        lines += [
            f"## `{r.scenario}` (seeds {', '.join(map(str, r.seeds))}; {r.frames} frames, {r.truth_fruit} truth fruit sightings)",
            "",
            "| method | RMSE X | RMSE Y | RMSE Z | RMSE h | RMSE w | bias X | bias Y | bias Z | bias h | bias w "
            "| RMSE / bias Z vs front | located | ms/fruit |",
            "|---|" + "---:|" * 13,
        ]
        for m in r.methods:
            s = m.score
            rmse = " | ".join(_fmt(s.rmse(q)) for q in QUANTITIES)
            bias = " | ".join(_fmt(s.bias(q)) for q in QUANTITIES)
            front = f"{_fmt(s.rmse('z_front_mm'))} / {_fmt(s.bias('z_front_mm'))}"
            lines.append(f"| {m.name} | {rmse} | {bias} | {front} | {s.location_rate:.0%} | {m.ms_per_fruit:.2f} |")
        lines.append("")
    return "\n".join(lines) + "\n"
