"""The accuracy and counting benchmarks on N randomised scenes (`fieldsize synth random`, seeds 0..N-1).

Each scene is scored on its own; the report gives every figure's mean, standard deviation and range over
the scenes, so that one kind scene cannot flatter a method. Detections and fused fruit on no truth fruit
are split by what lies under them: a painted fruit-coloured plate or a wooden post (a distractor, from
the scene JSON), a truth fruit they matched too loosely (a merged cluster or a fragment), or the
background (soil, bark, dead leaves, sand).
"""

from __future__ import annotations

import json
import math
import os
import platform
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fieldsize.bench.accuracy import (
    MIN_IOU,
    MIN_VISIBLE,
    MethodResult,
    ScenarioResult,
    evaluate_recording,
    load_methods,
    synth_recording,
)
from fieldsize.evaluate import match, read_truth

SCENARIO = "random"
ACCURACY_FRAMES = 3  # static camera: more frames only redraw the sensor noise
COUNTING_FRAMES = 10


@dataclass(frozen=True)
class Spread:
    """Mean, sample standard deviation (n - 1; 0 for one value) and range of a figure over scenes; NaN skipped."""

    n: int
    mean: float
    std: float
    min: float
    max: float

    def text(self, digits: int = 1, unit: str = "") -> str:
        if self.n == 0:
            return "-"
        f = f"{{:.{digits}f}}"
        return (f"{f.format(self.mean)}{unit} ± {f.format(self.std)} ({f.format(self.min)} to "
                f"{f.format(self.max)})")


def spread(values: Iterable[float]) -> Spread:
    v = np.array([float(x) for x in values], dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return Spread(0, math.nan, math.nan, math.nan, math.nan)
    std = float(np.std(v, ddof=1)) if v.size > 1 else 0.0
    return Spread(int(v.size), float(v.mean()), std, float(v.min()), float(v.max()))


# --- what the scene JSON says about a random scene ---------------------------------------------------------


@dataclass(frozen=True)
class SceneFacts:
    seed: int
    width: int
    height: int
    background: str
    light: str
    fruit: int
    in_clusters: int
    distractor_boxes: list[list[float]]

    @property
    def size(self) -> str:
        return f"{self.width}x{self.height}"


def _seed_range(facts: list[SceneFacts]) -> str:
    return f"{facts[0].seed}-{facts[-1].seed}" if facts else "none"


def scene_facts(recording: Path, seed: int) -> SceneFacts:
    doc = json.loads(recording.with_suffix(".scene.json").read_text(encoding="utf-8"))
    info = doc.get("scene", {})
    c = doc["color_intrinsics"]
    return SceneFacts(seed, int(c["width"]), int(c["height"]), info.get("background", "?"), info.get("light", "?"),
                      len(doc.get("fruit", [])), int(info.get("fruit_in_clusters", 0)),
                      [list(d["box"]) for d in info.get("distractors", [])])


def _inside(point: np.ndarray, boxes: np.ndarray) -> bool:
    if len(boxes) == 0:
        return False
    x, y = point
    return bool(np.any((boxes[:, 0] <= x) & (x <= boxes[:, 2]) & (boxes[:, 1] <= y) & (y <= boxes[:, 3])))


def classify_stray(box: np.ndarray, truth_xyxy: np.ndarray, distractors: np.ndarray) -> str:
    """What lies under a detection that matched no truth fruit: 'fruit' (its centre is on a truth fruit's box:
    a merged cluster or a fragment), 'distractor' (on a painted plate or a post) or 'background'."""
    centre = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])
    if _inside(centre, truth_xyxy):
        return "fruit"
    if _inside(centre, distractors):
        return "distractor"
    return "background"


def stray_detections(seen: list[tuple[int, np.ndarray]], truth: dict[int, dict[str, np.ndarray]],
                     distractors: list[list[float]]) -> Counter:
    """Detections matched (IoU >= MIN_IOU, one to one) to no truth fruit, by `classify_stray`; and 'all'."""
    d = np.array(distractors, float).reshape(-1, 4)
    out: Counter = Counter()
    for frame, boxes in seen:
        out["all"] += len(boxes)
        t = truth.get(frame)
        t_xyxy = t["xyxy"] if t is not None else np.zeros((0, 4))
        matched = {p for p, _ in match(boxes, t_xyxy, MIN_IOU)}
        for i, box in enumerate(boxes):
            if i not in matched:
                out[classify_stray(box, t_xyxy, d)] += 1
    return out


# --- accuracy ----------------------------------------------------------------------------------------------


@dataclass
class RandomAccuracy:
    scenes: list[tuple[SceneFacts, ScenarioResult, Counter]] = field(default_factory=list)
    frames: int = ACCURACY_FRAMES
    skipped: dict[str, str] = field(default_factory=dict)
    render_s: list[float] = field(default_factory=list)  # per scene, where it was rendered now (not cached)


def run_random_accuracy(n: int, frames: int = ACCURACY_FRAMES, methods: list[tuple[str, str]] | None = None,
                        profile_name: str = "tomato-d435",
                        progress: Callable[[str], None] | None = None, first_seed: int = 0) -> RandomAccuracy:
    detector, samplers, sizers, pairs, skipped = load_methods(methods, profile_name)
    out = RandomAccuracy(frames=frames, skipped=skipped)
    for seed in range(first_seed, first_seed + n):
        if progress is not None:
            progress(f"random seed {seed}")
        t0 = time.perf_counter()
        rec = synth_recording(SCENARIO, seed, frames)
        if time.perf_counter() - t0 > 0.05:  # rendered now, not found in the cache
            out.render_s.append(time.perf_counter() - t0)
        results = {(s, z): MethodResult(s, z) for s, z in pairs}
        seen: list[tuple[int, np.ndarray]] = []
        f, t = evaluate_recording(rec, detector, samplers, sizers, results, seen)
        facts = scene_facts(rec, seed)
        strays = stray_detections(seen, read_truth(rec.with_suffix(".truth.csv")), facts.distractor_boxes)
        out.scenes.append((facts, ScenarioResult(SCENARIO, [seed], f, t, list(results.values())), strays))
    return out


ACCURACY_FIGURES: tuple[tuple[str, str, Callable[[MethodResult], float]], ...] = (
    ("RMSE X", "mm", lambda m: m.score.rmse("x_mm")),
    ("RMSE Y", "mm", lambda m: m.score.rmse("y_mm")),
    ("RMSE Z", "mm", lambda m: m.score.rmse("z_mm")),
    ("RMSE h", "mm", lambda m: m.score.rmse("height_mm")),
    ("RMSE w", "mm", lambda m: m.score.rmse("width_mm")),
    ("bias Z", "mm", lambda m: m.score.bias("z_mm")),
    ("bias w", "mm", lambda m: m.score.bias("width_mm")),
    ("located", "%", lambda m: 100.0 * m.score.location_rate),
)


def method_spreads(scenes: list[ScenarioResult]) -> dict[str, dict[str, Spread]]:
    """Per method name, each figure of ACCURACY_FIGURES as a Spread over the scenes."""
    names = [m.name for m in scenes[0].methods] if scenes else []
    out: dict[str, dict[str, Spread]] = {}
    for name in names:
        per_scene = [next(m for m in r.methods if m.name == name) for r in scenes]
        out[name] = {label: spread(get(m) for m in per_scene) for label, _unit, get in ACCURACY_FIGURES}
    return out


def _pooled(fixed: list[ScenarioResult], name: str, q: str) -> float:
    errors: list[float] = []
    for r in fixed:
        for m in r.methods:
            if m.name == name:
                errors += m.score.errors.get(q, [])
    return float(np.sqrt(np.mean(np.square(errors)))) if errors else math.nan


def _fmt(v: float) -> str:
    return "-" if not np.isfinite(v) else f"{v:.1f}"


def accuracy_markdown(random: RandomAccuracy, fixed: list[ScenarioResult], command: str, profile_name: str) -> str:
    from fieldsize.bench.accuracy import OURS

    scenes = [r for _, r, _ in random.scenes]
    spreads = method_spreads(scenes)
    lines = [
        "# Accuracy on randomised scenes",
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPU cores, {time.strftime('%Y-%m-%d')}. "
        f"{len(scenes)} scenes of `fieldsize synth random` (seeds {_seed_range([f for f, _, _ in random.scenes])}, {random.frames} frames each, "
        "static camera; see docs/synth.md), every sampler x sizer on the detections of profile "
        f"`{profile_name}`'s detector. Each figure is computed per scene, then given as mean ± standard "
        "deviation (min to max) over the scenes. Errors are estimate - truth in mm over located fruit (truth "
        f"fruit at least {MIN_VISIBLE:.0%} visible with a detection at box IoU >= {MIN_IOU} and a finite "
        "position and size); 'located' is the share of truth fruit located: it counts green and partly hidden "
        "fruit too, which the colour detector is not meant to see. 'Fixed' is the same method pooled over the "
        "fixed scenes of this command. Rows marked * are fieldsize's own methods.",
        "",
    ]
    if random.skipped:
        lines += ["Not run: " + "; ".join(f"`{k}` ({v})" for k, v in sorted(random.skipped.items())) + ".", ""]
    lines += [
        "## The scenes", "",
        "| seed | size | background | light | fruit | in clusters | distractors | frames | truth sightings "
        "| detections | on no truth fruit: distractor / background / on a fruit (merged or fragment) |",
        "|---:|---|---|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for facts, r, strays in random.scenes:
        lines.append(f"| {facts.seed} | {facts.size} | {facts.background} | {facts.light} | {facts.fruit} | "
                     f"{facts.in_clusters} | {len(facts.distractor_boxes)} | {r.frames} | {r.truth_fruit} | "
                     f"{strays['all']} | {strays['distractor']} / {strays['background']} / {strays['fruit']} |")
    total = Counter()
    for _, _, s in random.scenes:
        total.update(s)
    lines += [
        "",
        f"Detector output over all scenes (before the survey's depth check): {total['all']} detections, of which "
        f"{total['distractor']} on a distractor, {total['background']} on the background and {total['fruit']} on "
        "a fruit without matching it (per frame; a static scene shows the same ones every frame).",
        "",
    ]
    if spreads:
        most = max((s["located"].mean for s in spreads.values() if s["located"].n), default=math.nan)

        def best(label: str, among: dict[str, dict[str, Spread]]) -> str:
            ranked = sorted((s[label].mean, name) for name, s in among.items() if s[label].n)
            if not ranked:
                return "-"
            mean, name = ranked[0]
            return f"`{name}` ({mean:.1f} mm, locating {among[name]['located'].mean:.0f}%)"

        full = {n: s for n, s in spreads.items() if s["located"].n and s["located"].mean >= most - 2.0}
        lines += [
            f"Lowest mean RMSE over the scenes: Z {best('RMSE Z', spreads)}, width {best('RMSE w', spreads)}, "
            f"height {best('RMSE h', spreads)}. A method that gives up on hard fruit (no finite position or "
            f"size) is scored on fewer, easier fruit; among the methods locating the most ({most:.0f}% of truth "
            f"fruit, within 2 points): Z {best('RMSE Z', full)}, width {best('RMSE w', full)}, "
            f"height {best('RMSE h', full)}.", ""]
    lines += [
        "## Per method (mean ± sd (min to max) over the scenes)", "",
        "| method | " + " | ".join(f"{label} ({unit})" for label, unit, _ in ACCURACY_FIGURES)
        + " | fixed: RMSE Z / w |",
        "|---|" + "---:|" * (len(ACCURACY_FIGURES) + 1),
    ]
    ordered = sorted(spreads.items(), key=lambda kv: np.nan_to_num(kv[1]["RMSE Z"].mean, nan=1e9))
    for name, s in ordered:
        star = "*" if any(part.strip() in OURS for part in name.split("+")) else ""
        cells = " | ".join(s[label].text(0 if unit == "%" else 1) for label, unit, _ in ACCURACY_FIGURES)
        fixed_cell = (f"{_fmt(_pooled(fixed, name, 'z_mm'))} / {_fmt(_pooled(fixed, name, 'width_mm'))}"
                      if fixed else "-")
        lines.append(f"| {name}{star} | {cells} | {fixed_cell} |")
    if random.render_s:
        lines += ["", f"Rendering and writing a scene ({random.frames} frames; {len(random.render_s)} not found in the "
                  f"cache): {spread(random.render_s).text(1, ' s')}."]
    return "\n".join(lines) + "\n"


# --- counting ----------------------------------------------------------------------------------------------


@dataclass
class RandomCount:
    facts: SceneFacts
    result: Any  # counting.CountResult
    strays: Counter  # unmatched fused fruit by what lies under their detections


def fused_strays(row: Any, distractors: list[list[float]], detections: list[dict]) -> Counter:
    """Fused fruit on no truth fruit, by what lies under most of their detections (`classify_stray`)."""
    d = np.array(distractors, float).reshape(-1, 4)
    by_track: dict[int, list[dict]] = {}
    for r in detections:
        by_track.setdefault(int(r["track_id"]), []).append(r)
    out: Counter = Counter()
    for f, owner in zip(row.fruits, row.owners):
        if owner is not None:
            continue
        votes: Counter = Counter()
        for track in list(f.track_ids) or [f.fruit_id]:
            for r in by_track.get(track, []):
                t = row.truth.get(r["frame"])
                t_xyxy = t["xyxy"] if t is not None else np.zeros((0, 4))
                votes[classify_stray(np.array([r["x1"], r["y1"], r["x2"], r["y2"]], float), t_xyxy, d)] += 1
        out[votes.most_common(1)[0][0] if votes else "background"] += 1
    return out


def run_random_counting(n: int, frames: int = COUNTING_FRAMES, profile_name: str = "tomato-d435",
                        progress: Callable[[str], None] | None = None, first_seed: int = 0) -> list[RandomCount]:
    from fieldsize.bench.counting import count_recording

    out = []
    for seed in range(first_seed, first_seed + n):
        if progress is not None:
            progress(f"random seed {seed}")
        rec = synth_recording(SCENARIO, seed, frames)
        facts = scene_facts(rec, seed)
        with tempfile.TemporaryDirectory(prefix="fieldsize-count-") as tmp:
            result, row, detections = count_recording(rec, seed, profile_name, Path(tmp), keep_detections=True)
        out.append(RandomCount(facts, result, fused_strays(row, facts.distractor_boxes, detections)))
    return out


def counting_markdown(scenes: list[RandomCount], fixed: list[Any], frames: int, profile_name: str,
                      command: str) -> str:
    from fieldsize.bench.counting import MIN_FRAMES
    from fieldsize.bench.counting import MIN_VISIBLE as COUNT_VISIBLE

    lines = [
        "# Counting fruit on randomised scenes", "", f"Command: `{command}`", "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPU cores, {time.strftime('%Y-%m-%d')}. {len(scenes)} "
        f"scenes of `fieldsize synth random` (seeds {_seed_range([s.facts for s in scenes])}, {frames} frames each, static camera; see "
        f"docs/synth.md) surveyed with profile `{profile_name}` (its depth check on), fruits.csv against the truth "
        f"as in counting.md: detectable = a truth fruit at least {COUNT_VISIBLE:.0%} visible, showing at "
        f"least the detector's smallest blob of a surface colour it accepts (skin or blush, whatever the light), "
        f"in at least {MIN_FRAMES} frames. Unmatched fused fruit (on no truth fruit) "
        "are split by what lies under most of their detections: a distractor (a fruit-coloured painted plate "
        "or a wooden post: 'background counted'), the brown or sky background, or a truth fruit's box without "
        "a match (merged touching fruit, fragments).", "",
        "| seed | size | background | light | truth fruit | detectable | counted | found | missed | duplicates "
        "| unmatched | on distractor | on background | on a fruit | count error | size RMSE fused |",
        "|---:|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for s in scenes:
        r, f = s.result, s.facts
        lines.append(f"| {f.seed} | {f.size} | {f.background} | {f.light} | {r.truth_fruit} | {r.detectable} | "
                     f"{r.counted} | {r.found} | {r.detectable - r.found} | {r.duplicates} | {r.unmatched} | "
                     f"{s.strays['distractor']} | {s.strays['background']} | {s.strays['fruit']} | "
                     f"{r.error_pct:+.1f}% | {_fmt(r.fused_size_rmse)} |")
    figures = {
        "count error (%)": [s.result.error_pct for s in scenes],
        "found (% of detectable)": [100.0 * s.result.found / s.result.detectable if s.result.detectable else math.nan
                                    for s in scenes],
        "missed": [s.result.detectable - s.result.found for s in scenes],
        "duplicates": [s.result.duplicates for s in scenes],
        "unmatched (counted on no truth fruit)": [s.result.unmatched for s in scenes],
        "background counted (on a distractor)": [s.strays["distractor"] for s in scenes],
        "counted on the background": [s.strays["background"] for s in scenes],
        "size RMSE fused (mm)": [s.result.fused_size_rmse for s in scenes],
        "95% interval coverage (%)": [100.0 * s.result.ci95_coverage for s in scenes],
    }
    fixed_figures = {
        "count error (%)": [r.error_pct for r in fixed],
        "found (% of detectable)": [100.0 * r.found / r.detectable if r.detectable else math.nan for r in fixed],
        "missed": [r.detectable - r.found for r in fixed],
        "duplicates": [r.duplicates for r in fixed],
        "unmatched (counted on no truth fruit)": [r.unmatched for r in fixed],
        "size RMSE fused (mm)": [r.fused_size_rmse for r in fixed],
        "95% interval coverage (%)": [100.0 * r.ci95_coverage for r in fixed],
    }
    lines += ["", "| figure, per scene | random: mean ± sd (min to max) "
              "| fixed `row` seeds: mean ± sd (min to max) |",
              "|---|---:|---:|"]
    for name, values in figures.items():
        fixed_text = spread(fixed_figures[name]).text() if fixed and name in fixed_figures else "-"
        lines.append(f"| {name} | {spread(values).text()} | {fixed_text} |")
    stages: dict[str, list[int]] = {}
    for s in scenes:
        for stage, (found, detectable) in s.result.by_stage.items():
            total = stages.setdefault(stage, [0, 0])
            total[0] += found
            total[1] += detectable
    if stages:
        lines += ["", "Found by ripeness stage, all scenes together:", "",
                  "| stage | found | detectable | found (%) |", "|---|---:|---:|---:|"]
        lines += [f"| {stage} | {found} | {detectable} | {100.0 * found / detectable:.0f} |"
                  for stage, (found, detectable) in sorted(stages.items())]
    return "\n".join(lines) + "\n"
