"""Accuracy benchmark: every sampler x sizer on the same synthetic recordings, against the truth.

Frames are decoded once and detected once per recording; each sampler then runs once per frame and
every sizer sizes its samples, so differences between rows come from the methods alone. Timing is
per fruit: the sampler's time plus the sizer's.
"""

from __future__ import annotations

import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fieldsize import profile as profiles
from fieldsize import registry
from fieldsize.evaluate import QUANTITIES, Score, read_truth, score_frame
from fieldsize.sample import cache_dir
from fieldsize.sources import open_source

MIN_VISIBLE = 0.25  # truth fruit less visible than this are not expected to be located
MIN_IOU = 0.3
# Plugins that cannot run on a default configuration (they need a model file) are left out and listed.
DEFAULT_SCENARIOS = {"lab": (30, (0, 1, 2)), "field": (30, (0, 1, 2)), "row": (100, (0, 1))}
OURS = ("spheroid-cap", "surface-corrected")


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

    @property
    def ours(self) -> bool:
        return self.sampler in OURS or self.sizer in OURS


@dataclass
class ScenarioResult:
    scenario: str
    seeds: list[int]
    frames: int
    truth_fruit: int
    methods: list[MethodResult]


def synth_recording(scenario: str, seed: int, frames: int | None) -> Path:
    from fieldsize.synth.scenarios import RANDOM_SCENES_VERSION

    version = f"-v{RANDOM_SCENES_VERSION}" if scenario == "random" else ""  # it still changes; never reuse an old one
    path = cache_dir() / "bench" / f"{scenario}-s{seed}-n{frames or 'default'}{version}.db3"
    if not (path.is_file() and path.with_suffix(".truth.csv").is_file()):
        from fieldsize.synth import generate

        generate(scenario, path, frames=frames, seed=seed)
    return path


def default_plugins(kind: str) -> tuple[dict[str, Any], dict[str, str]]:
    """Every installed plugin of a kind that runs with its default options, and why the others do not."""
    ready: dict[str, Any] = {}
    skipped: dict[str, str] = {}
    for name in registry.names(kind):
        try:
            ready[name] = registry.load(kind, name, {})
        except Exception as exc:  # a plugin that needs options (a model file) or is broken
            skipped[name] = str(exc).splitlines()[0]
    return ready, skipped


def _values(meas: Any) -> dict[str, np.ndarray]:
    return {
        "x_mm": meas.center_mm[:, 0],
        "y_mm": meas.center_mm[:, 1],
        "z_mm": meas.center_mm[:, 2],
        "height_mm": meas.height_mm,
        "width_mm": meas.width_mm,
        "z_front_mm": meas.center_mm[:, 2],
    }


def evaluate_recording(
    recording: Path,
    detector: Any,
    samplers: dict[str, Any],
    sizers: dict[str, Any],
    results: dict[tuple[str, str], MethodResult],
    seen: list[tuple[int, np.ndarray]] | None = None,
) -> tuple[int, int]:
    """Add one recording's errors to each (sampler, sizer) in `results`. Returns (frames, truth fruit).

    `seen`, when given, gets (frame index, detection boxes xyxy) of every frame."""
    truth = read_truth(recording.with_suffix(".truth.csv"))
    by_sampler: dict[str, list[str]] = {}
    for sampler_name, sizer_name in results:
        by_sampler.setdefault(sampler_name, []).append(sizer_name)
    frames = truth_fruit = 0
    with open_source(str(recording)) as source:
        for frame in source:
            frames += 1
            detections = detector.detect(frame)
            n = len(detections)
            if seen is not None:
                seen.append((frame.index, np.asarray(detections.xyxy, float).reshape(-1, 4)))
            t = truth.get(frame.index)
            if t is not None:
                keep = t["visible_fraction"] >= MIN_VISIBLE
                t = {k: v[keep] for k, v in t.items()}
                # Seed 000's truth Z is the fruit's front surface; on a spheroid seen side-on that is
                # about half the width nearer than the centre.
                t["z_front_mm"] = t["z_mm"] - t["width_mm"] / 2
                truth_fruit += int(keep.sum())
            for sampler_name, sizer_names in by_sampler.items():
                t0 = time.perf_counter()
                samples = samplers[sampler_name].sample(frame, detections)
                sample_ms = (time.perf_counter() - t0) * 1e3
                for sizer_name in sizer_names:
                    t1 = time.perf_counter()
                    meas = sizers[sizer_name].size(frame, detections, samples)
                    result = results[(sampler_name, sizer_name)]
                    result.ms += sample_ms + (time.perf_counter() - t1) * 1e3
                    result.fruit += n
                    if t is None:
                        result.score.false_positives += n
                        continue
                    score_frame(result.score, detections.xyxy, _values(meas), t["xyxy"], t, MIN_IOU)
    return frames, truth_fruit


def load_methods(
    methods: list[tuple[str, str]] | None, profile_name: str
) -> tuple[Any, dict[str, Any], dict[str, Any], list[tuple[str, str]], dict[str, str]]:
    """(detector of `profile_name`, samplers, sizers, (sampler, sizer) pairs, skipped plugins and why);
    the pairs default to every runnable sampler x sizer."""
    prof, _ = profiles.load(profile_name)
    detector = profiles.build_detector(prof)
    samplers, skipped = default_plugins("samplers")
    sizers, skipped_sizers = default_plugins("sizers")
    skipped.update(skipped_sizers)
    if methods is None:
        methods = [(s, z) for s in samplers for z in sizers]
    for s, z in methods:  # a method named explicitly must load; its error says why not
        samplers.setdefault(s, registry.load("samplers", s))
        sizers.setdefault(z, registry.load("sizers", z))
    skipped = {k: v for k, v in skipped.items() if not any(k in m for m in methods)}
    return detector, samplers, sizers, methods, skipped


def run_accuracy(
    scenarios: dict[str, tuple[int | None, tuple[int, ...]]],
    methods: list[tuple[str, str]] | None = None,
    profile_name: str = "tomato-d435",
    progress: Any = None,
) -> tuple[list[ScenarioResult], dict[str, str]]:
    """Score methods (default: every runnable sampler x sizer) on each scenario's recordings, with the
    detector of `profile_name`, so that every method sees the same detections a survey would."""
    detector, samplers, sizers, methods, skipped = load_methods(methods, profile_name)
    out = []
    for scenario, (frames, seeds) in scenarios.items():
        results = {(s, z): MethodResult(s, z) for s, z in methods}
        n_frames = n_truth = 0
        for seed in seeds:
            if progress is not None:
                progress(f"{scenario} seed {seed}")
            rec = synth_recording(scenario, seed, frames)
            f, t = evaluate_recording(rec, detector, samplers, sizers, results)
            n_frames += f
            n_truth += t
        out.append(ScenarioResult(scenario, list(seeds), n_frames, n_truth, list(results.values())))
    return out, skipped


def _fmt(v: float) -> str:
    return "-" if not np.isfinite(v) else f"{v:.1f}"


def _size_rmse(s: Score) -> float:
    return float(np.sqrt((s.rmse("height_mm") ** 2 + s.rmse("width_mm") ** 2) / 2))


def comparison(result: ScenarioResult) -> list[str]:
    """Our best method against the best seed method, in Z and size RMSE (lower is better)."""
    ours = [m for m in result.methods if m.ours and m.score.located]
    seeds = [m for m in result.methods if not m.ours and m.score.located]
    if not ours or not seeds:
        return []
    best = min(ours, key=lambda m: m.score.rmse("z_mm") + _size_rmse(m.score))
    best_z = min(seeds, key=lambda m: m.score.rmse("z_mm"))
    best_size = min(seeds, key=lambda m: _size_rmse(m.score))
    return [
        f"Ours, `{best.name}`: RMSE Z {best.score.rmse('z_mm'):.1f} mm, size (RMS of height and width) "
        f"{_size_rmse(best.score):.1f} mm. Best seed method in Z: `{best_z.name}`, "
        f"{best_z.score.rmse('z_mm'):.1f} mm ({best_z.score.rmse('z_mm') / best.score.rmse('z_mm'):.1f}x ours); "
        f"in size: `{best_size.name}`, {_size_rmse(best_size.score):.1f} mm "
        f"({_size_rmse(best_size.score) / _size_rmse(best.score):.1f}x ours).",
        "",
    ]


def markdown(results: list[ScenarioResult], skipped: dict[str, str], command: str, profile_name: str) -> str:
    lines = [
        "# Accuracy of the location and sizing methods",
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPU cores, {time.strftime('%Y-%m-%d')}. Synthetic "
        "RealSense D435-like recordings (`fieldsize synth`, see docs/synth.md); for every method the detector of "
        f"profile `{profile_name}`, every sampler and sizer with its default options. Errors are estimate - truth in mm, the truth being the "
        "fruit's centre in the colour camera frame and its true height and width. 'Z vs front' scores the "
        "reported Z against the fruit's front surface (centre z - width / 2), the reference seed 000 measured "
        f"against. Located: truth fruit (at least {MIN_VISIBLE:.0%} visible) with a matched detection (box IoU "
        f">= {MIN_IOU}) and a finite position and size; errors are over located fruit only. ms/fruit: sampling "
        "plus sizing, on this machine. Rows marked * are fieldsize's own methods.",
        "",
    ]
    if skipped:
        lines.append("Not run (they need options a default profile cannot give): "
                     + "; ".join(f"`{k}` ({v})" for k, v in sorted(skipped.items())) + ".")
        lines.append("")
    for r in results:
        lines += [
            f"## `{r.scenario}` (seeds {', '.join(map(str, r.seeds))}; {r.frames} frames, "
            f"{r.truth_fruit} truth fruit sightings)",
            "",
            *comparison(r),
            "| method | RMSE X | RMSE Y | RMSE Z | RMSE h | RMSE w | bias X | bias Y | bias Z | bias h | bias w "
            "| RMSE / bias Z vs front | located | ms/fruit |",
            "|---|" + "---:|" * 13,
        ]
        ordered = sorted(r.methods, key=lambda m: (np.nan_to_num(m.score.rmse("z_mm"), nan=1e9)))
        for m in ordered:
            s = m.score
            rmse = " | ".join(_fmt(s.rmse(q)) for q in QUANTITIES)
            bias = " | ".join(_fmt(s.bias(q)) for q in QUANTITIES)
            front = f"{_fmt(s.rmse('z_front_mm'))} / {_fmt(s.bias('z_front_mm'))}"
            rate = "-" if not np.isfinite(s.location_rate) else f"{s.location_rate:.0%}"
            star = "*" if m.ours else ""
            lines.append(f"| {m.name}{star} | {rmse} | {bias} | {front} | {rate} | {m.ms_per_fruit:.2f} |")
        lines.append("")
    return "\n".join(lines) + "\n"
