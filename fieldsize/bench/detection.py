"""Detection benchmark: a profile's detector against labelled photos (precision, recall, F1 at an IoU).

The photos are read as colour only (no depth: this scores the detector alone, not the depth check) with
a generic pinhole camera. The labels are read by the `labels` detector, so every format it reads (YOLO,
COCO, VOC, CSV) can be the truth. Each detection is matched one-to-one to a label by IoU (Hungarian
assignment); a match needs at least `min_iou`. Several profiles are scored in one run, on the same photos.
"""

from __future__ import annotations

import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from fieldsize import profile as profiles
from fieldsize import registry
from fieldsize.errors import SourceError
from fieldsize.evaluate import match
from fieldsize.types import CameraIntrinsics, Detections, Frame

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


@dataclass
class DetectionScore:
    """One profile's counts over the photos."""

    profile: str
    detector: str
    true_positives: int = 0
    false_positives: int = 0
    false_negatives: int = 0
    seconds: float = 0.0
    images: int = 0
    per_image: list[tuple[str, int, int, int]] = field(default_factory=list)  # name, tp, fp, fn

    @property
    def precision(self) -> float:
        found = self.true_positives + self.false_positives
        return self.true_positives / found if found else float("nan")

    @property
    def recall(self) -> float:
        truth = self.true_positives + self.false_negatives
        return self.true_positives / truth if truth else float("nan")

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r > 0 else float("nan")

    def add(self, name: str, found: int, truth: int, matched: int, seconds: float) -> None:
        self.true_positives += matched
        self.false_positives += found - matched
        self.false_negatives += truth - matched
        self.seconds += seconds
        self.images += 1
        self.per_image.append((name, matched, found - matched, truth - matched))


def photo_frames(folder: Path) -> list[Frame]:
    """Every photo in `folder`, colour only, named by its stem (so labels match it)."""
    paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not paths:
        raise SourceError(f"no photos ({', '.join(IMAGE_SUFFIXES)}) in {folder}")
    frames = []
    for i, path in enumerate(paths):
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise SourceError(f"cannot read {path} as an image")
        h, w = bgr.shape[:2]
        # A generic camera: focal length = image width (a 53 degree field of view). No depth.
        intrinsics = CameraIntrinsics(w, h, float(w), float(w), (w - 1) / 2, (h - 1) / 2)
        frames.append(Frame(i, 0.0, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), np.zeros((h, w), np.uint16), 0.001,
                            intrinsics, name=path.stem))
    return frames


def mosaic(frames: list[Frame], truths: list[Detections], size: tuple[int, int]) -> tuple[Frame, Detections]:
    """The photos that fit side by side at native resolution in one grey frame of `size` (width, height), and
    their labels moved with them: small fruit in a large frame, as a 1920x1080 camera sees a tree."""
    w, h = size
    canvas = np.full((h, w, 3), 114, np.uint8)
    boxes, x, y, row = [], 0, 0, 0
    for frame, truth in sorted(zip(frames, truths), key=lambda p: -p[0].shape[0]):
        ph, pw = frame.shape
        if pw > w or ph > h / 2:
            continue  # a large photo would leave no room: the point is many small fruit
        if x + pw > w:
            x, y, row = 0, y + row, 0
        if y + ph > h:
            continue
        canvas[y : y + ph, x : x + pw] = frame.color
        boxes.append(truth.xyxy + [x, y, x, y])
        x, row = x + pw, max(row, ph)
    if not boxes:
        raise SourceError(f"no photo is small enough to tile a {w}x{h} mosaic")
    xyxy = np.concatenate(boxes)
    n = len(xyxy)
    truth = Detections(xyxy, np.ones(n), np.zeros(n, np.int64), np.full(n, "fruit", dtype=object))
    intrinsics = CameraIntrinsics(w, h, float(w), float(w), (w - 1) / 2, (h - 1) / 2)
    return Frame(0, 0.0, canvas, np.zeros((h, w), np.uint16), 0.001, intrinsics, name=f"mosaic {w}x{h}"), truth


def score_profiles(
    images: Path, labels: Path, profile_names: list[str], classes: list[str], min_iou: float,
    mosaic_size: tuple[int, int] | None = None,
) -> list[DetectionScore]:
    """Each profile's detector on every photo (or on one mosaic of them), against the labels (only
    `classes` of them, if given)."""
    frames = photo_frames(images)
    truth = registry.load("detectors", "labels", {"path": str(labels), "classes": classes}, "--labels")
    expected = [truth.detect(frame) for frame in frames]
    if mosaic_size is not None:
        tiled, tiled_truth = mosaic(frames, expected, mosaic_size)
        frames, expected = [tiled], [tiled_truth]
    scores = []
    for name in profile_names:
        prof, _ = profiles.load(name)
        detector = profiles.build_detector(prof)
        score = DetectionScore(prof.name, prof.detector.name)
        for frame, labelled in zip(frames, expected):
            start = time.perf_counter()
            found = detector.detect(frame)
            seconds = time.perf_counter() - start
            pairs = match(found.xyxy, labelled.xyxy, min_iou)
            score.add(frame.name or str(frame.index), len(found), len(labelled), len(pairs), seconds)
        scores.append(score)
    return scores


def _fmt(v: float) -> str:
    return "-" if not np.isfinite(v) else f"{v:.3f}"


def markdown(scores: list[DetectionScore], images: Path, min_iou: float, command: str, title: str = "Detection benchmark") -> str:
    labelled = scores[0].true_positives + scores[0].false_negatives if scores else 0
    lines = [
        f"# {title}",
        "",
        f"`{command}`",
        "",
        f"{scores[0].images if scores else 0} image(s) from `{images.name}`, {labelled} labelled fruit; a detection "
        f"counts when it matches a label one-to-one at IoU >= {min_iou}. Colour only: no depth, so no depth "
        f"check. Machine: {platform.machine()}, {os.cpu_count()} cores; time is of detect() alone.",
        "",
        "| profile | detector | found | true | false | missed | precision | recall | F1 | ms/photo |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in scores:
        found = s.true_positives + s.false_positives
        ms = 1000.0 * s.seconds / s.images if s.images else float("nan")
        lines.append(
            f"| {s.profile} | {s.detector} | {found} | {s.true_positives} | {s.false_positives} | "
            f"{s.false_negatives} | {_fmt(s.precision)} | {_fmt(s.recall)} | {_fmt(s.f1)} | {ms:.0f} |"
        )
    lines += ["", "Per photo (true / false / missed):", "",
              "| photo | " + " | ".join(s.profile for s in scores) + " |",
              "|---|" + "---|" * len(scores)]
    for k, (name, *_rest) in enumerate(scores[0].per_image if scores else []):
        cells = [f"{s.per_image[k][1]} / {s.per_image[k][2]} / {s.per_image[k][3]}" for s in scores]
        lines.append(f"| {name[:40]} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
