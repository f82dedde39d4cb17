"""Score measurements against ground truth: match boxes, then RMSE and bias of X, Y, Z, height, width.

Matching is one-to-one per frame by box IoU (Hungarian assignment, IoU >= `min_iou`). Errors are
estimate - truth, so a positive bias means the method overestimates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from fieldsize.geometry import box_iou

QUANTITIES = ("x_mm", "y_mm", "z_mm", "height_mm", "width_mm")


def match(pred_xyxy: np.ndarray, true_xyxy: np.ndarray, min_iou: float = 0.5) -> list[tuple[int, int]]:
    """Pairs (pred index, truth index) of a one-to-one assignment maximising IoU."""
    if len(pred_xyxy) == 0 or len(true_xyxy) == 0:
        return []
    iou = box_iou(pred_xyxy, true_xyxy)
    rows, cols = linear_sum_assignment(-iou)
    return [(int(r), int(c)) for r, c in zip(rows, cols) if iou[r, c] >= min_iou]


@dataclass
class Score:
    """Accumulated errors of one method over many frames."""

    errors: dict[str, list[float]] = field(default_factory=lambda: {q: [] for q in QUANTITIES})  # and extras
    truths: int = 0  # truth fruit the method should locate
    matched: int = 0  # of which a detection was matched
    located: int = 0  # of which the method gave a finite position and size
    false_positives: int = 0

    def add(self, estimate: dict[str, float], truth: dict[str, float]) -> None:
        for q, value in estimate.items():
            if q in truth:
                self.errors.setdefault(q, []).append(float(value) - float(truth[q]))

    def rmse(self, q: str) -> float:
        e = np.asarray(self.errors.get(q, []))
        return float(np.sqrt(np.mean(e**2))) if e.size else float("nan")

    def bias(self, q: str) -> float:
        e = np.asarray(self.errors.get(q, []))
        return float(np.mean(e)) if e.size else float("nan")

    @property
    def location_rate(self) -> float:
        return self.located / self.truths if self.truths else float("nan")

    def to_dict(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for q in QUANTITIES:
            out[f"rmse_{q}"] = self.rmse(q)
            out[f"bias_{q}"] = self.bias(q)
        out.update(
            truths=self.truths,
            matched=self.matched,
            located=self.located,
            false_positives=self.false_positives,
            location_rate=self.location_rate,
        )
        return out


def score_frame(
    score: Score,
    pred_xyxy: np.ndarray,
    pred_values: dict[str, np.ndarray],
    truth_xyxy: np.ndarray,
    truth_values: dict[str, np.ndarray],
    min_iou: float = 0.5,
) -> list[tuple[int, int]]:
    """Add one frame's matched errors to `score`; returns the pairs it matched.

    `pred_values` holds at least QUANTITIES; any further key that `truth_values` also has is scored too.
    """
    pairs = match(pred_xyxy, truth_xyxy, min_iou)
    score.truths += len(truth_xyxy)
    score.matched += len(pairs)
    score.false_positives += len(pred_xyxy) - len(pairs)
    for p, t in pairs:
        estimate = {q: pred_values[q][p] for q in pred_values}
        if all(np.isfinite(estimate[q]) for q in QUANTITIES):
            score.located += 1
            score.add(estimate, {q: truth_values[q][t] for q in pred_values if q in truth_values})
    return pairs


TRUTH_COLUMNS = ("frame", "fruit_id", "x_mm", "y_mm", "z_mm", "height_mm", "width_mm", "x1", "y1", "x2", "y2")


def read_truth(path: str | Path) -> dict[int, dict[str, np.ndarray]]:
    """A ground-truth CSV (the synth's, or one a user measured by hand) as per-frame columns.

    Required columns: TRUTH_COLUMNS; `visible_fraction` defaults to 1. Extra columns are kept as strings.
    """
    import csv

    rows_by_frame: dict[int, list[dict[str, str]]] = {}
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        missing = [c for c in TRUTH_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: ground truth lacks columns {', '.join(missing)}")
        for row in reader:
            rows_by_frame.setdefault(int(row["frame"]), []).append(row)
    out: dict[int, dict[str, np.ndarray]] = {}
    for frame, rows in rows_by_frame.items():
        cols: dict[str, np.ndarray] = {}
        for key in rows[0]:
            values = [r[key] for r in rows]
            try:
                cols[key] = np.asarray(values, dtype=np.float64)
            except ValueError:
                cols[key] = np.asarray(values, dtype=object)
        cols.setdefault("visible_fraction", np.ones(len(rows)))
        cols["xyxy"] = np.stack([cols["x1"], cols["y1"], cols["x2"], cols["y2"]], axis=1)
        out[frame] = cols
    return out


def track_votes(
    truth: dict[int, dict[str, np.ndarray]], detections: list[dict], min_iou: float = 0.3
) -> dict[int, dict[int, int]]:
    """For each track id of `detections` (detections.csv rows), how many of its boxes matched each truth
    fruit (one-to-one per frame, IoU >= min_iou)."""
    from collections import Counter, defaultdict

    by_frame: dict[int, list[dict]] = defaultdict(list)
    for row in detections:
        by_frame[row["frame"]].append(row)
    votes: dict[int, Counter] = defaultdict(Counter)
    for frame, rows in by_frame.items():
        cols = truth.get(frame)
        if cols is None:
            continue
        boxes = np.array([[r["x1"], r["y1"], r["x2"], r["y2"]] for r in rows], float)
        for p, t in match(boxes, cols["xyxy"], min_iou):
            if rows[p]["track_id"] >= 0:
                votes[int(rows[p]["track_id"])][int(cols["fruit_id"][t])] += 1
    return dict(votes)


def fruit_owner(track_ids: list[int], votes: dict[int, dict[int, int]]) -> int | None:
    """The truth fruit most boxes of a fused fruit's tracks matched, or None."""
    from collections import Counter

    total: Counter = Counter()
    for i in track_ids:
        total.update(votes.get(i, {}))
    return total.most_common(1)[0][0] if total else None
