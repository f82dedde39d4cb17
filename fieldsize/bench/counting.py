"""Counting benchmark: fruits.csv against the synth truth on `row` recordings (issue 5).

Detectable truth fruit: a fruit at least `MIN_VISIBLE` visible in at least `MIN_FRAMES` frames that shows
the camera, in those frames, at least the detector's smallest blob area (`min_area_px`, scaled to the
recording's focal length as the detector scales it) of a surface colour in one of the profile detector's
HSV ranges: its skin, its blush or both (the truth's `skin_px` and `blush_px`; a breaker whose blush faces
away shows only its yellow-green skin). The colour is the surface's, not the image's: a fruit the light
or the camera's exposure makes hard to see is still detectable. Truth files without those columns fall
back to the stage's colours alone. Each fused fruit belongs to the truth fruit that most of its detections matched
(per frame, one-to-one box matching at IoU >= 0.3), over every track fragment it joined.
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from fieldsize import profile as profiles
from fieldsize.bench.accuracy import synth_recording
from fieldsize.evaluate import fruit_owner, match, read_truth, track_votes
from fieldsize.sinks import read_detections_csv
from fieldsize.sinks.fruits_csv import FruitRow, read_fruits_csv
from fieldsize.pipeline import SurveyStats
from fieldsize.survey import survey

MIN_VISIBLE, MIN_FRAMES, MIN_IOU = 0.5, 3, 0.3


@dataclass
class CountResult:
    seed: int
    truth_fruit: int
    detectable: int
    counted: int
    sized: int
    found: int
    duplicates: int
    unmatched: int
    track_ms: float
    detection_size_rmse: float  # height and width of every sized detection on a truth fruit
    fused_size_rmse: float  # of every sized fruit on a truth fruit
    sized_on_truth: int
    ci95_coverage: float  # share of those sizes (h and w) within their 95% interval of the truth
    # ripeness stage -> (found, detectable): which stages the detector misses
    by_stage: dict[str, tuple[int, int]] = field(default_factory=dict)

    @property
    def error_pct(self) -> float:
        return 100.0 * (self.counted - self.detectable) / max(self.detectable, 1)


def seeable_colours(profile_name: str) -> dict[str, tuple[bool, bool]]:
    """Per ripeness stage of the synth: whether the profile's colour detector accepts its skin colour and
    its blush colour."""
    from fieldsize.synth.plants import STAGES

    prof, _ = profiles.load(profile_name)
    detector, _, _ = profiles.build_plugins(prof)
    cfg = detector.config
    ranges = [*cfg.ranges, *([cfg.green_range] if getattr(cfg, "green_range", None) else [])]
    bounds = [b for r in ranges for b in r.bounds()]

    def accepted(rgb: tuple[float, float, float]) -> bool:
        hsv = cv2.cvtColor(np.uint8(np.round(np.array(rgb) * 255)).reshape(1, 1, 3), cv2.COLOR_RGB2HSV_FULL)
        return any(cv2.inRange(hsv, lo, hi)[0, 0] for lo, hi in bounds)

    return {stage: (accepted(skin), accepted(blush) and amount > 0) for stage, (skin, blush, amount) in STAGES.items()}


def shows_fruit_colour(accepted: tuple[bool, bool], skin_px: float, blush_px: float, least_px: float) -> bool:
    """Whether a fruit shows the camera at least `least_px` pixels of a surface colour the detector accepts
    (`accepted`: its skin colour, its blush colour). Without pixel counts (-1: an older truth file) the
    stage's colours alone decide."""
    skin_ok, blush_ok = accepted
    if skin_px < 0 or blush_px < 0:
        return skin_ok or blush_ok
    return skin_px * skin_ok + blush_px * blush_ok >= max(least_px, 1.0)


def smallest_blob_px(profile_name: str, fx: float) -> float:
    """The colour detector's smallest blob area at focal length `fx`, in pixels (0 for another detector)."""
    prof, _ = profiles.load(profile_name)
    detector, _, _ = profiles.build_plugins(prof)
    cfg = detector.config
    area = float(getattr(cfg, "min_area_px", 0) or 0)
    reference = getattr(cfg, "areas_at_fx", None)
    return area * (fx / reference) ** 2 if reference else area


def recording_fx(recording: Path) -> float | None:
    """The colour focal length the synth recorded beside a recording (its scene JSON), if any."""
    import json

    try:
        return float(json.loads(recording.with_suffix(".scene.json").read_text())["color_intrinsics"]["fx"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


@dataclass
class SurveyedRow:
    """A synth row surveyed with a profile, its fused fruit tied to the truth fruit they are."""

    truth: dict[int, dict[str, np.ndarray]]
    fruits: list[FruitRow]  # fruits.csv rows
    owners: list[int | None]  # per fruit: the truth fruit most of its detections matched (None: no truth fruit)
    true_size: dict[int, tuple[float, float]]  # truth fruit -> (height, width) mm
    detection_errors: list[float]  # height and width of every sized detection on a truth fruit, estimate - truth
    stats: SurveyStats
    detections: list[dict] = field(default_factory=list)  # detections.csv rows


def survey_row(recording: Path, profile_name: str, out_dir: Path) -> SurveyedRow:
    truth = read_truth(recording.with_suffix(".truth.csv"))
    stats, outputs = survey(str(recording), profile_name, out_dir, rerun=False)
    if outputs.fruits_csv is None:
        raise ValueError(f"profile {profile_name} has no tracker: nothing to count")
    detections = read_detections_csv(outputs.detections_csv)
    fruits = read_fruits_csv(outputs.fruits_csv)
    true_size: dict[int, tuple[float, float]] = {}
    for cols in truth.values():
        for fid, h, w in zip(cols["fruit_id"], cols["height_mm"], cols["width_mm"]):
            true_size[int(fid)] = (float(h), float(w))
    detection_errors = []
    by_frame = defaultdict(list)
    for r in detections:
        by_frame[r["frame"]].append(r)
    for frame, rows in by_frame.items():
        cols = truth.get(frame)
        if cols is None:
            continue
        boxes = np.array([[r["x1"], r["y1"], r["x2"], r["y2"]] for r in rows], float)
        for p, t in match(boxes, cols["xyxy"], MIN_IOU):
            h, w = rows[p]["height_mm"], rows[p]["width_mm"]
            if np.isfinite([h, w]).all():
                detection_errors += [h - cols["height_mm"][t], w - cols["width_mm"][t]]
    votes = track_votes(truth, detections, MIN_IOU)
    owners = [fruit_owner(list(f.track_ids) or [f.fruit_id], votes) for f in fruits]
    return SurveyedRow(truth, fruits, owners, true_size, detection_errors, stats, detections)


def count_row(seed: int, frames: int, profile_name: str) -> CountResult:
    recording = synth_recording("row", seed, frames)
    with tempfile.TemporaryDirectory(prefix="fieldsize-count-") as tmp:
        return count_recording(recording, seed, profile_name, Path(tmp))[0]


def count_recording(recording: Path, seed: int, profile_name: str, out_dir: Path,
                    keep_detections: bool = False) -> tuple[CountResult, SurveyedRow, list[dict]]:
    """Survey a synth recording into `out_dir` and count its fused fruit against the truth:
    (the count, the surveyed row, its detections.csv rows if `keep_detections` else [])."""
    row = survey_row(recording, profile_name, out_dir)
    truth, fruits, owners, true_size, stats = row.truth, row.fruits, row.owners, row.true_size, row.stats
    colours = seeable_colours(profile_name)
    fx = recording_fx(recording)
    least_px = smallest_blob_px(profile_name, fx) if fx else 0.0
    seen: Counter = Counter()
    all_fruit = set()
    stage_of: dict[int, str] = {}
    for cols in truth.values():
        n = len(cols["fruit_id"])
        skin_px = cols.get("skin_px", np.full(n, -1.0))
        blush_px = cols.get("blush_px", np.full(n, -1.0))
        for fid, ripe, vis, skin, blush in zip(cols["fruit_id"], cols["ripeness"], cols["visible_fraction"],
                                              skin_px, blush_px):
            all_fruit.add(int(fid))
            stage_of[int(fid)] = str(ripe)
            if vis >= MIN_VISIBLE and shows_fruit_colour(colours.get(str(ripe), (False, False)), skin, blush, least_px):
                seen[int(fid)] += 1
    detectable = {fid for fid, n in seen.items() if n >= MIN_FRAMES}
    per_truth = Counter(o for o in owners if o in detectable)
    fused_errors, covered = [], []
    for f, owner in zip(fruits, owners):
        if owner is None or not f.sized:
            continue
        for (value, ci95), truth_value in zip(((f.height_mm, f.height_ci95_mm), (f.width_mm, f.width_ci95_mm)),
                                              true_size[owner]):
            error = value - truth_value
            fused_errors.append(error)
            covered.append(abs(error) <= ci95)
    result = CountResult(
        seed=seed, truth_fruit=len(all_fruit), detectable=len(detectable), counted=len(fruits),
        sized=sum(f.sized for f in fruits), found=len(per_truth),
        duplicates=sum(n - 1 for n in per_truth.values()), unmatched=sum(o is None for o in owners),
        track_ms=stats.ms_per_frame().get("track", float("nan")),
        detection_size_rmse=_rms(row.detection_errors), fused_size_rmse=_rms(fused_errors),
        sized_on_truth=len(fused_errors) // 2, ci95_coverage=float(np.mean(covered)) if covered else float("nan"),
        by_stage={stage: (sum(1 for f in per_truth if stage_of[f] == stage),
                          sum(1 for f in detectable if stage_of[f] == stage))
                  for stage in sorted({stage_of[f] for f in detectable})},
    )
    return result, row, row.detections if keep_detections else []


def _rms(errors: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(errors)))) if errors else float("nan")


def markdown(results: list[CountResult], frames: int, profile_name: str, command: str) -> str:
    lines = [
        "# Counting fruit on a row", "", f"Command: `{command}`", "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPU cores, {time.strftime('%Y-%m-%d')}. Synthetic `row` "
        f"recordings of {frames} frames (640x480), profile `{profile_name}`. Detectable: truth fruit at least "
        f"{MIN_VISIBLE:.0%} visible, showing at least the detector's smallest blob of a surface colour it accepts "
        f"(skin or blush), in at least {MIN_FRAMES} frames. Found: detectable fruit with a fused fruit of their own; missed: detectable fruit without; "
        "duplicates: extra fused fruit on one truth fruit; unmatched: fused fruit on no truth fruit. The rest of "
        "the count are fused fruit on truth fruit seen too little to be called detectable (real fruit, partly "
        "hidden or at the start or end of the row).", "",
        "| seed | truth fruit | detectable | counted | sized | found | missed | duplicates | unmatched | count error | "
        "size RMSE per detection | size RMSE fused | 95% interval coverage | fruit stage ms/frame |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        lines.append(f"| {r.seed} | {r.truth_fruit} | {r.detectable} | {r.counted} | {r.sized} | {r.found} | "
                     f"{r.detectable - r.found} | {r.duplicates} | {r.unmatched} | {r.error_pct:+.1f}% | {r.detection_size_rmse:.1f} | "
                     f"{r.fused_size_rmse:.1f} | {r.ci95_coverage:.0%} | {r.track_ms:.2f} |")
    detectable, counted = sum(r.detectable for r in results), sum(r.counted for r in results)
    lines += [
        "", f"All seeds: {counted} counted of {detectable} detectable ({100 * (counted - detectable) / max(detectable, 1):+.1f}%), "
        f"{sum(r.found for r in results)} found, {sum(r.detectable - r.found for r in results)} missed, "
        f"{sum(r.duplicates for r in results)} duplicates, "
        f"{sum(r.unmatched for r in results)} on no truth fruit.", "",
        "Sizes (mm, height and width pooled): per detection, every sized detection matched to a truth fruit "
        "(IoU >= 0.3); fused, every sized fruit of fruits.csv on its truth fruit; coverage, the share of "
        "fused sizes whose 95% interval holds the truth.",
    ]
    return "\n".join(lines) + "\n"
